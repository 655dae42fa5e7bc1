"""empbench's pytest plugin (entry point ``pytest11: empbench``): fixtures for plugin authors, and a built-in
conformance and scoring suite for any installed estimator.

Fixtures (every one is a function you call; results are cached for the whole pytest session)::

    def test_my_estimator(score, empbench_env):
        assert score("my_estimator", empbench_env).spearman > 0.7      # runs `empbench run` once, then cached

* ``score(estimator, env=None, *, preset=None, seed=None)`` -> :class:`empbench.testing.Score` (alias
  ``empbench_score``): the shared metrics as attributes;
* ``empbench_run(...)`` -> :class:`empbench.running.runner.RunResult` of the same run (estimate, reference, run folder);
* ``empbench_check(estimator, env=None, *, preset=None, **kw)`` -> :class:`empbench.testing.ConformanceReport`,
  raising :class:`empbench.testing.ConformanceError` when a rule breaks;
* ``empbench_scene(env=None)`` -> :class:`empbench.contract.scene.Scene`; ``empbench_reference(env=None,
  preset="default")`` -> the reference landscape over the env's grid;
* ``empbench_env``: the env named by ``--empbench-env`` (default ``pendulum``), the default ``env`` of the above.

Command line: ``pytest --empbench-estimator NAME [--empbench-env ENV] [--empbench-preset P]`` adds, for every
estimator and env given (both repeatable), one test per conformance rule (:data:`empbench.testing.RULES`) and
one scoring test (``--empbench-min-spearman X`` makes it assert a floor). With no test paths on the command line
only this suite runs; with paths it runs beside their tests. Every run scored in the session is listed in a table
at the end of the pytest output. Without these options the plugin adds nothing but the fixtures, and it imports
nothing heavy until a fixture or the suite is used.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

import pytest

DEFAULT_ENV = "pendulum"


# --------------------------------------------------------------------------------------------- options
def pytest_addoption(parser: pytest.Parser) -> None:
    """The ``--empbench-*`` options (see module docstring)."""
    group = parser.getgroup("empbench", "empbench: estimator conformance and scoring")
    group.addoption("--empbench-estimator", action="append", default=[], metavar="NAME", dest="empbench_estimators",
                    help="run empbench's conformance and scoring suite on this installed estimator (repeatable)")
    group.addoption("--empbench-env", action="append", default=[], metavar="ENV", dest="empbench_envs",
                    help=f"env name or MJCF path for the suite and the fixtures' default (repeatable; default "
                         f"{DEFAULT_ENV})")
    group.addoption("--empbench-preset", default=None, metavar="PRESET", dest="empbench_preset",
                    help="estimator preset for the suite (default: each estimator's own default)")
    group.addoption("--empbench-seed", type=int, default=0, metavar="N", dest="empbench_seed",
                    help="seed for the suite and the fixtures' default (default 0)")
    group.addoption("--empbench-min-spearman", type=float, default=None, metavar="X", dest="empbench_min_spearman",
                    help="make the suite's scoring test fail when Spearman with the reference is below X")
    group.addoption("--empbench-states", type=int, default=6, metavar="N", dest="empbench_states",
                    help="grid states the conformance check evaluates (default 6)")


def _store(config: pytest.Config) -> _Store:
    return config.stash[_STORE_KEY]


def pytest_configure(config: pytest.Config) -> None:
    """Create the session store and check the option values."""
    opts = config.option
    if getattr(opts, "empbench_states", 6) < 2:
        raise pytest.UsageError(f"--empbench-states must be >= 2, got {opts.empbench_states}")
    if getattr(opts, "empbench_seed", 0) < 0:
        raise pytest.UsageError(f"--empbench-seed must be >= 0, got {opts.empbench_seed}")
    config.stash[_STORE_KEY] = _Store(config)


def _suite_only(config: pytest.Config) -> bool:
    return bool(config.option.empbench_estimators) and config.args_source != pytest.Config.ArgsSource.ARGS


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """With ``--empbench-estimator`` and no test paths given, collect nothing from disk: only the suite runs."""
    return True if _suite_only(config) else None


@pytest.hookimpl(tryfirst=True)  # before -k / -m deselection, so they apply to the suite too
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    """Add the suite's tests when ``--empbench-estimator`` is given."""
    if not config.option.empbench_estimators:
        return
    suite = EmpbenchSuite.from_parent(session, name="empbench", nodeid="empbench")
    session.ihook.pytest_collectstart(collector=suite)
    report = session.ihook.pytest_make_collect_report(collector=suite)
    session.ihook.pytest_collectreport(report=report)
    for node in report.result:
        if isinstance(node, pytest.Item):
            items.append(node)
        else:
            sub = session.ihook.pytest_make_collect_report(collector=node)
            session.ihook.pytest_collectreport(report=sub)
            items.extend(i for i in sub.result if isinstance(i, pytest.Item))


# ----------------------------------------------------------------------------------------- session store
@dataclasses.dataclass
class _Row:
    """One estimator x env x preset x seed in the summary table."""

    estimator: str
    env: str
    preset: str
    seed: int
    conformance: str = ""
    score: Any = None
    error: str = ""


class _Store:
    """Per-session caches (scenes, references, runs, checks) and the summary table's rows."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.scenes: dict[str, Any] = {}
        self.references: dict[tuple[str, str], Any] = {}
        self.runs: dict[tuple[str, str, str | None, int], Any] = {}
        self.checks: dict[tuple[str, str, str | None, int], Any] = {}
        self.rows: dict[tuple[str, str, str, int], _Row] = {}
        self._tmp: Path | None = None

    @property
    def env(self) -> str:
        envs = self.config.option.empbench_envs
        return envs[0] if envs else DEFAULT_ENV

    @property
    def seed(self) -> int:
        return int(self.config.option.empbench_seed)

    def tmp(self, name: str) -> Path:
        factory = getattr(self.config, "_tmp_path_factory", None)  # pytest's tmp_path_factory, when present
        if factory is not None:
            return factory.mktemp(name)
        if self._tmp is None:
            self._tmp = Path(tempfile.mkdtemp(prefix="empbench-pytest-"))
        return Path(tempfile.mkdtemp(prefix=name, dir=self._tmp))

    def row(self, estimator: str, env: str, preset: str, seed: int) -> _Row:
        key = (estimator, env, preset, seed)
        if key not in self.rows:
            self.rows[key] = _Row(estimator, env, preset, seed)
        return self.rows[key]

    def scene(self, env: str | None) -> Any:
        env = env or self.env
        if env not in self.scenes:
            from empbench.sim.scenes import load_scene

            self.scenes[env] = load_scene(env)
        return self.scenes[env]

    def reference(self, env: str | None, preset: str) -> Any:
        env = env or self.env
        if (env, preset) not in self.references:
            from empbench.running.runner import reference_for

            scene = self.scene(env)
            self.references[(env, preset)] = reference_for(scene, scene.grid(), preset=preset)[1]
        return self.references[(env, preset)]

    def run(self, estimator: str, env: str | None, preset: str | None, seed: int | None) -> Any:
        from empbench.contract.registry import get_plugins
        from empbench.testing import Score, run_estimator

        env = str(env or self.env)
        seed = self.seed if seed is None else seed
        resolved = get_plugins().estimator(estimator).resolve_preset(preset)
        key = (estimator, env, resolved, seed)
        if key not in self.runs:
            row = self.row(estimator, env, resolved, seed)
            try:
                self.runs[key] = run_estimator(estimator, env, preset=resolved, seed=seed, out=self.tmp("runs"))
            except Exception as exc:
                row.error = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
                raise
            row.score = Score.from_result(self.runs[key], env)
        return self.runs[key]

    def score(self, estimator: str, env: str | None, preset: str | None, seed: int | None) -> Any:
        from empbench.testing import Score

        return Score.from_result(self.run(estimator, env, preset, seed), str(env or self.env))

    def check(self, estimator: str, env: str | None, preset: str | None, seed: int | None, *,
              raise_on_failure: bool = True, **kwargs: Any) -> Any:
        from empbench.contract.registry import get_plugins
        from empbench.testing import check_estimator

        env = str(env or self.env)
        seed = self.seed if seed is None else seed
        resolved = get_plugins().estimator(estimator).resolve_preset(preset)
        key = (estimator, env, resolved, seed)
        if key not in self.checks or kwargs:
            kwargs.setdefault("n_states", int(self.config.option.empbench_states))
            report = check_estimator(estimator, env, preset=resolved, seed=seed, work_dir=self.tmp("check"),
                                     raise_on_failure=False, **kwargs)
            self.checks[key] = report
            passed = sum(r.passed for r in report.results)
            self.row(estimator, env, resolved, seed).conformance = f"{passed}/{len(report.results)}" + (
                " ok" if report.ok else " broke: " + ",".join(r.rule for r in report.failures))
        report = self.checks[key]
        return report.raise_for_failures() if raise_on_failure else report


_STORE_KEY = pytest.StashKey[_Store]()


# ---------------------------------------------------------------------------------------------- fixtures
@pytest.fixture
def empbench_env(pytestconfig: pytest.Config) -> str:
    """The env named by ``--empbench-env`` (the first one), default ``pendulum``."""
    return _store(pytestconfig).env


@pytest.fixture
def empbench_scene(pytestconfig: pytest.Config):
    """``empbench_scene(env=None)`` -> the :class:`empbench.contract.scene.Scene` of an env name or MJCF path
    (cached)."""
    store = _store(pytestconfig)
    return lambda env=None: store.scene(env)


@pytest.fixture
def empbench_reference(pytestconfig: pytest.Config):
    """``empbench_reference(env=None, preset="default")`` -> the reference landscape over the env's grid
    (:class:`empbench.contract.estimator.GridLandscape`: ``value``, ``lower``, ``upper`` in nats)."""
    store = _store(pytestconfig)
    return lambda env=None, preset="default": store.reference(env, preset)


@pytest.fixture
def empbench_run(pytestconfig: pytest.Config):
    """``empbench_run(estimator, env=None, *, preset=None, seed=None)`` -> the
    :class:`empbench.running.runner.RunResult` of ``empbench run`` (run folder under pytest's tmp path; cached)."""
    store = _store(pytestconfig)

    def run(estimator: str, env: str | None = None, *, preset: str | None = None, seed: int | None = None):
        return store.run(estimator, env, preset, seed)

    return run


@pytest.fixture
def score(pytestconfig: pytest.Config):
    """``score(estimator, env=None, *, preset=None, seed=None)`` -> :class:`empbench.testing.Score` of that run:
    ``score("mine", "pendulum").spearman``. Each distinct call runs once per session and joins the summary table."""
    store = _store(pytestconfig)

    def _score(estimator: str, env: str | None = None, *, preset: str | None = None, seed: int | None = None):
        return store.score(estimator, env, preset, seed)

    return _score


@pytest.fixture
def empbench_score(score):
    """The ``score`` fixture under a name that cannot clash with a project's own fixtures."""
    return score


@pytest.fixture
def empbench_check(pytestconfig: pytest.Config):
    """``empbench_check(estimator, env=None, *, preset=None, seed=None, **check_estimator_kwargs)`` ->
    :class:`empbench.testing.ConformanceReport`; raises :class:`empbench.testing.ConformanceError` listing every
    broken rule with its fix."""
    store = _store(pytestconfig)

    def check(estimator: str, env: str | None = None, *, preset: str | None = None, seed: int | None = None,
              **kwargs: Any):
        return store.check(estimator, env, preset, seed, **kwargs)

    return check


# ------------------------------------------------------------------------------------------ the suite
class RuleBroken(AssertionError):
    """A conformance rule failed in the suite (reported as its message, without a traceback)."""


class EmpbenchSuite(pytest.Collector):
    """One child per ``--empbench-estimator`` x ``--empbench-env``."""

    def collect(self) -> list[pytest.Collector]:
        from empbench.base.errors import EmpbenchError
        from empbench.contract.registry import get_plugins
        from empbench.running.names import env_slug

        store = _store(self.config)
        envs = self.config.option.empbench_envs or [DEFAULT_ENV]
        children: list[pytest.Collector] = []
        for name in self.config.option.empbench_estimators:
            try:
                info = get_plugins().estimator(name)
                preset = info.resolve_preset(self.config.option.empbench_preset)
            except EmpbenchError as exc:
                raise self.CollectError(f"--empbench-estimator {name}: {exc}") from exc
            for env in envs:
                children.append(EstimatorSuite.from_parent(self, name=f"{name}[{env_slug(env)}]", estimator=name,
                                                           env=env, preset=preset, seed=store.seed))
        return children

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.config.rootpath / "empbench", None, "empbench suite"


class EstimatorSuite(pytest.Collector):
    """The conformance rules and the scoring test of one estimator on one env."""

    def __init__(self, *, estimator: str, env: str, preset: str, seed: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.estimator, self.env, self.preset, self.seed = estimator, env, preset, seed

    def collect(self) -> list[pytest.Item]:
        from empbench.testing import RULES

        items: list[pytest.Item] = [RuleItem.from_parent(self, name=f"conformance[{rule}]", rule=rule)
                                    for rule in RULES]
        items.append(ScoreItem.from_parent(self, name="score"))
        return items

    def report(self) -> Any:
        return _store(self.config).check(self.estimator, self.env, self.preset, self.seed, raise_on_failure=False)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.config.rootpath / "empbench", None, self.name


class _SuiteItem(pytest.Item):
    parent: EstimatorSuite

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.config.rootpath / "empbench", None, f"{self.parent.name}::{self.name}"

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> Any:
        from empbench.base.errors import EmpbenchError

        if isinstance(excinfo.value, (RuleBroken, EmpbenchError)):
            return str(excinfo.value)
        return super().repr_failure(excinfo)


class RuleItem(_SuiteItem):
    """Passes when the estimator keeps one conformance rule; a failure prints the rule's message and fix."""

    def __init__(self, *, rule: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.rule = rule

    def runtest(self) -> None:
        result = self.parent.report().result(self.rule)
        if result.status == "skipped":
            pytest.skip(f"{self.rule}: {result.message}")
        if result.status == "failed":
            raise RuleBroken(str(result))


class ScoreItem(_SuiteItem):
    """Runs the estimator as ``empbench run`` does; fails on non-finite metrics or Spearman below the floor."""

    def runtest(self) -> None:
        from empbench.maths.metrics import UNDEFINED, metric_values

        p = self.parent
        got = _store(self.config).score(p.estimator, p.env, p.preset, p.seed)
        values = metric_values(got.metrics)
        bad = [k for k, v in values.items() if v is not None and not math.isfinite(v)]
        if bad:
            raise RuleBroken(f"non-finite metrics {bad} for {p.estimator!r} on {p.env!r}")
        floor = self.config.option.empbench_min_spearman
        if floor is not None and got.spearman is None:
            why = got.metrics.get(UNDEFINED, {}).get("spearman", "undefined")
            raise RuleBroken(f"{p.estimator!r} on {p.env!r}: Spearman with the reference is undefined ({why}), so "
                             f"--empbench-min-spearman {floor} cannot be met; the landscape is in "
                             f"{got.run_dir}/landscape.png")
        if floor is not None and got.spearman < floor:
            raise RuleBroken(f"{p.estimator!r} on {p.env!r}: Spearman {got.spearman:.3f} with the reference is below "
                             f"--empbench-min-spearman {floor}; the landscape is in {got.run_dir}/landscape.png")


# ------------------------------------------------------------------------------------------- the table
def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1000 else f"{value:.3g}"
    return str(value)


def summary_lines(rows: list[_Row]) -> list[str]:
    """The summary table as text lines: one row per estimator x env x preset x seed seen in the session."""
    from empbench.contract.registry import get_plugins
    from empbench.maths.metrics import UNDEFINED

    shown = [m.name for m in get_plugins().headline(directed=True)]
    head = ["estimator", "env", "preset", "seed", "conformance", *shown, "fit_s", "wall_s"]
    table = [head]
    for r in rows:
        s = r.score
        cells = [r.estimator, r.env, r.preset, str(r.seed), r.conformance or "-"]
        if s is not None:
            why = s.metrics.get(UNDEFINED, {})
            cells += ["undefined" if m in why else _fmt(s.metrics.get(m)) for m in shown]
            cells += [_fmt(s.cost.get("fit_seconds")), _fmt(s.cost.get("wall_seconds"))]
        else:
            cells += ["-"] * (len(shown) + 2)
        table.append(cells)
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for r in rows:
        if r.error:
            lines.append(f"{r.estimator} on {r.env}: run failed: {r.error}")
    return lines


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    """Print the table of every estimator checked or scored in this session (nothing when there was none)."""
    store = config.stash.get(_STORE_KEY, None)
    if store is None or not store.rows:
        return
    terminalreporter.write_sep("=", "empbench: conformance and scores against the reference (nats)")
    for line in summary_lines(list(store.rows.values())):
        terminalreporter.write_line(line)
