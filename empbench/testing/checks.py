"""Keep an estimator honest: a conformance checker and a one-call scorer for plugin authors.

``check_estimator(name, env)`` (in the spirit of gymnasium's ``check_env``) builds, fits and evaluates an
estimator on a few of the env's grid states and checks every rule of the contract in
:mod:`empbench.contract.estimator`; it raises :class:`ConformanceError` naming each rule that broke and how to fix it,
or returns a :class:`ConformanceReport`. ``score_estimator(name, env)`` runs the estimator exactly as ``empbench run``
does and returns a :class:`Score` whose attributes are the shared metrics (``score_estimator("mine",
"pendulum").spearman``). The pytest plugin (:mod:`empbench.testing.pytest_plugin`) wraps both as fixtures.

The rules (ids as they appear in reports and in the pytest suite) are listed in :data:`RULES`.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import Estimator, EstimatorInfo, FitContext, StateBatch

#: rule id -> what the rule asks of an estimator (the order in which they are checked)
RULES: dict[str, str] = {
    "build": "factory(scene, *, preset, seed, device) returns an object with fit(context) and evaluate(batch)",
    "fit": "fit(FitContext) completes without raising",
    "observation": "evaluate reads only the observation it declared (batch.pixels or batch.states)",
    "simulator": "an estimator with needs_simulator=False does not roll the simulator out in evaluate",
    "output-shape": "evaluate(batch of n states) returns one value per state, shape (n,)",
    "output-dtype": "the values are real numbers (float or int dtype)",
    "finite": "every value is finite",
    "non-negative": "every value is >= 0 (channel capacity, nats)",
    "batch-agreement": "a state's value does not depend on the batch it is in (alone, in a batch, reordered)",
    "repeatable": "evaluating the same batch twice gives the same values",
    "determinism": "building and fitting again with the same seed gives the same values",
    "rejects-bad-input": "a malformed batch (wrong state width / image size) raises instead of returning numbers",
    "report": "the optional `report` attribute is a dict of named numbers",
}

PASSED, FAILED, SKIPPED = "passed", "failed", "skipped"
NEGATIVE_TOLERANCE = 1e-9  # the runner clips round-off this small (empbench.running.runner.check_output)


class ConformanceError(EmpbenchError, AssertionError):
    """An estimator broke one or more rules of the contract; the message names each rule and its fix."""

    def __init__(self, report: ConformanceReport) -> None:
        self.report = report
        super().__init__(report.failure_text())


@dataclasses.dataclass(frozen=True)
class RuleResult:
    """The outcome of one rule: ``status`` is ``"passed"``, ``"failed"`` or ``"skipped"``; a failure says what
    happened (``message``) and how to fix it (``fix``)."""

    rule: str
    status: str
    message: str = ""
    fix: str = ""

    @property
    def passed(self) -> bool:
        """True when the rule passed."""
        return self.status == PASSED

    def __str__(self) -> str:
        if self.status == FAILED:
            return f"rule {self.rule!r} broke: {self.message} Fix: {self.fix}"
        if self.status == SKIPPED:
            return f"rule {self.rule!r} skipped: {self.message}"
        return f"rule {self.rule!r} passed" + (f" ({self.message})" if self.message else "")


@dataclasses.dataclass(frozen=True)
class ConformanceReport:
    """Every rule's result for one estimator, preset, seed and env."""

    estimator: str
    env: str
    preset: str
    seed: int
    observation: str
    needs_simulator: bool
    results: tuple[RuleResult, ...]
    seconds: float

    @property
    def ok(self) -> bool:
        """True when no rule failed (skipped rules do not count against the estimator)."""
        return not self.failures

    @property
    def failures(self) -> tuple[RuleResult, ...]:
        """The rules that broke."""
        return tuple(r for r in self.results if r.status == FAILED)

    def result(self, rule: str) -> RuleResult:
        """The result of one rule by id (see :data:`RULES`)."""
        for r in self.results:
            if r.rule == rule:
                return r
        raise KeyError(f"no rule {rule!r}; rules: {', '.join(RULES)}")

    def summary(self) -> str:
        """``'13/13 rules passed'`` or ``'11/13 rules passed; broke: determinism, finite'``."""
        passed = sum(r.passed for r in self.results)
        text = f"{passed}/{len(self.results)} rules passed"
        if self.failures:
            text += "; broke: " + ", ".join(r.rule for r in self.failures)
        return text

    def failure_text(self) -> str:
        """A readable account of every broken rule with its fix."""
        head = (f"estimator {self.estimator!r} (preset {self.preset!r}, seed {self.seed}) on {self.env!r} broke "
                f"{len(self.failures)} of {len(self.results)} conformance rules:")
        return "\n".join([head] + [f"  - {r}" for r in self.failures])

    def raise_for_failures(self) -> ConformanceReport:
        """Raise :class:`ConformanceError` if any rule broke; else return the report."""
        if self.failures:
            raise ConformanceError(self)
        return self


# ------------------------------------------------------------------------------------------------- helpers
class _SpyBatch(StateBatch):
    """A StateBatch that records which observation the estimator touched (and still refuses the other)."""

    reads: set[str]

    @property
    def states(self) -> np.ndarray:
        self.reads.add("states")
        return StateBatch.states.fget(self)  # type: ignore[attr-defined]

    @property
    def pixels(self) -> np.ndarray:
        self.reads.add("pixels")
        return StateBatch.pixels.fget(self)  # type: ignore[attr-defined]


def _batch(scene: Any, observation: str, states: np.ndarray, pixels: np.ndarray | None) -> _SpyBatch:
    if observation == "pixels":
        batch = _SpyBatch.from_pixels(scene, np.ascontiguousarray(pixels))
    else:
        batch = _SpyBatch.from_states(scene, np.array(states, dtype=np.float64))
    batch.reads = set()
    return batch


class _SimulatorSpy:
    """Counts calls of the scene's exact-state methods (rollout, write_state) while active."""

    METHODS = ("rollout", "write_state")

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.calls: dict[str, int] = {}

    def __enter__(self) -> _SimulatorSpy:
        for name in self.METHODS:
            original = getattr(self.scene, name)

            def spy(*args: Any, _name: str = name, _original: Callable[..., Any] = original, **kwargs: Any) -> Any:
                self.calls[_name] = self.calls.get(_name, 0) + 1
                return _original(*args, **kwargs)

            setattr(self.scene, name, spy)
        return self

    def __exit__(self, *exc: Any) -> None:
        for name in self.METHODS:
            self.scene.__dict__.pop(name, None)


def _exc_text(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _resolve_info(estimator: str | EstimatorInfo) -> EstimatorInfo:
    if isinstance(estimator, EstimatorInfo):
        return estimator
    if isinstance(estimator, str):
        from empbench.contract.registry import get_plugins

        return get_plugins().estimator(estimator)
    raise EmpbenchError(f"check_estimator needs an estimator name (see `empbench estimators`) or an "
                        f"empbench.contract.estimator.EstimatorInfo, got {type(estimator).__name__}")


def _load_env(env: Any) -> tuple[Any, str]:
    from empbench.contract.scene import Scene
    from empbench.sim.scenes import load_scene

    if isinstance(env, Scene):
        return env, env.name
    if isinstance(env, (str, Path)):
        return load_scene(env), str(env)
    raise EmpbenchError(f"env must be an env name (see `empbench envs`), an MJCF path or a Scene, got "
                        f"{type(env).__name__}")


def sample_grid_states(scene: Any, n: int, seed: int) -> np.ndarray:
    """``n`` distinct states of the scene's landscape grid (inside its mask), chosen by ``seed``: the states
    ``empbench run`` evaluates, so a check exercises what a run will."""
    grid = scene.grid()
    points = grid.points[grid.mask.ravel()]
    if len(points) < n:
        raise EmpbenchError(f"scene {scene.name!r} has only {len(points)} grid states; pass n_states <= {len(points)}")
    rng = np.random.default_rng(seed)
    return points[np.sort(rng.choice(len(points), size=n, replace=False))]


def _seed_globals(seed: int) -> None:
    from empbench.running.runs import seed_everything  # every run seeds numpy's and torch's globals this way

    seed_everything(seed)


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b))) if a.size else 0.0


# ------------------------------------------------------------------------------------------------- checker
def check_estimator(estimator: str | EstimatorInfo, env: Any = "pendulum", *, preset: str | None = None,
                    seed: int = 0, n_states: int = 6, device: str = "cpu", rtol: float = 1e-4, atol: float = 1e-6,
                    work_dir: str | Path | None = None, raise_on_failure: bool = True) -> ConformanceReport:
    """Check an estimator against every rule in :data:`RULES` on ``n_states`` grid states of ``env``.

    ``estimator`` is a registered name or an :class:`~empbench.contract.estimator.EstimatorInfo` (to check a factory
    before it is registered); ``env`` an env name, an MJCF path or a :class:`~empbench.contract.scene.Scene`. The
    estimator is built and fitted twice (the second time for the determinism rule), so choose a fast preset
    for learned estimators. Values are compared with ``numpy.allclose(rtol=rtol, atol=atol)``. ``fit`` gets a
    work folder under ``work_dir`` (default: a temporary folder, removed afterwards).

    Returns the :class:`ConformanceReport`; raises :class:`ConformanceError` (an ``AssertionError`` and an
    :class:`~empbench.base.errors.EmpbenchError`) listing each broken rule with its fix, unless
    ``raise_on_failure=False``. Wrong arguments (unknown name, env or preset) raise
    :class:`~empbench.base.errors.EmpbenchError` before anything runs.
    """
    if not isinstance(n_states, int) or isinstance(n_states, bool) or n_states < 2:
        raise EmpbenchError(f"n_states must be a whole number >= 2 (batch agreement needs a batch), got {n_states!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise EmpbenchError(f"seed must be a whole number >= 0, got {seed!r}")
    info = _resolve_info(estimator)
    preset = info.resolve_preset(preset)
    scene, env_label = _load_env(env)
    states = sample_grid_states(scene, n_states, seed)
    pixels = None
    if info.observation == "pixels":
        from empbench.sim.envs import PixelRenderer

        with PixelRenderer(scene) as renderer:
            pixels = renderer.render(states)
    started = time.perf_counter()
    own_dir = work_dir is None
    root = Path(tempfile.mkdtemp(prefix="empbench-check-") if work_dir is None else work_dir)
    try:
        results = _Checker(info, preset, seed, device, scene, states, pixels, rtol, atol, root).run()
    finally:
        if own_dir:
            shutil.rmtree(root, ignore_errors=True)
    report = ConformanceReport(info.name, env_label, preset, seed, info.observation, info.needs_simulator,
                               tuple(results[r] for r in RULES), time.perf_counter() - started)
    return report.raise_for_failures() if raise_on_failure else report


class _Checker:
    """Runs the rules in order; a rule whose prerequisite broke is skipped with the reason."""

    def __init__(self, info: EstimatorInfo, preset: str, seed: int, device: str, scene: Any, states: np.ndarray,
                 pixels: np.ndarray | None, rtol: float, atol: float, root: Path) -> None:
        self.info, self.preset, self.seed, self.device = info, preset, seed, device
        self.scene, self.states, self.pixels = scene, states, pixels
        self.rtol, self.atol, self.root = rtol, atol, root
        self.results: dict[str, RuleResult] = {}
        self.n = len(states)

    # ----------------------------------------------------------------------------------------- plumbing
    def ok(self, rule: str, message: str = "") -> None:
        self.results[rule] = RuleResult(rule, PASSED, message)

    def fail(self, rule: str, message: str, fix: str) -> None:
        self.results[rule] = RuleResult(rule, FAILED, message, fix)

    def skip_rest(self, because: str) -> None:
        for rule in RULES:
            self.results.setdefault(rule, RuleResult(rule, SKIPPED, f"needs rule {because!r} to pass"))

    def batch(self, states: np.ndarray | None = None, pixels: np.ndarray | None = None) -> _SpyBatch:
        states = self.states if states is None else states
        pixels = self.pixels if pixels is None else pixels
        return _batch(self.info.scene_for(self.scene), self.info.observation, states, pixels)

    def subset(self, index: np.ndarray | list[int]) -> _SpyBatch:
        index = np.asarray(index)
        return self.batch(self.states[index], None if self.pixels is None else self.pixels[index])

    def close(self, a: np.ndarray, b: np.ndarray) -> bool:
        return bool(np.allclose(a, b, rtol=self.rtol, atol=self.atol))

    def build_and_fit(self, tag: str) -> tuple[Any, str | None, str | None]:
        """(estimator, failing rule, message). Seeds the globals as ``empbench run`` does first."""
        _seed_globals(self.seed)
        try:
            est = self.info.build(self.scene, preset=self.preset, seed=self.seed, device=self.device)
        except Exception as exc:  # noqa: BLE001 - the estimator's own code
            return None, "build", f"the factory raised {_exc_text(exc)}"
        missing = [m for m in ("fit", "evaluate") if not callable(getattr(est, m, None))]
        if missing or not isinstance(est, Estimator):
            return None, "build", (f"the factory returned a {type(est).__name__} without callable "
                                   f"{' and '.join(missing) or 'fit/evaluate'}")
        work = self.root / tag
        work.mkdir(parents=True, exist_ok=True)
        context = FitContext(scene=self.scene, seed=self.seed, device=self.device, work_dir=work, progress=False)
        try:
            est.fit(context)
        except Exception as exc:  # noqa: BLE001
            return est, "fit", f"fit raised {_exc_text(exc)}"
        if context.transitions < 0:
            return est, "fit", f"fit reported {context.transitions} transitions"
        return est, None, None

    # -------------------------------------------------------------------------------------------- rules
    def run(self) -> dict[str, RuleResult]:
        name = self.info.name
        est, rule, message = self.build_and_fit("first")
        if rule == "build":
            self.fail("build", message or "", "make the registered factory accept (scene, *, preset, seed, device) "
                      "and return an object with fit(context) and evaluate(batch) methods (empbench.contract.estimator."
                      "Estimator)")
            self.skip_rest("build")
            return self.results
        self.ok("build")
        if rule == "fit":
            self.fail("fit", message or "", "fit(context) must train or collect with what FitContext offers "
                      "(context.scene, context.rng / context.seed, context.work_dir, context.recorder) and "
                      "return None; run it alone to see the traceback")
            self.skip_rest("fit")
            return self.results
        self.ok("fit")

        batch = self.batch()
        with _SimulatorSpy(self.scene) as sim:
            try:
                raw, error = est.evaluate(batch), None
            except Exception as exc:  # noqa: BLE001 - ObservationNotGranted included: judged by the reads below
                raw, error = None, exc
        own = "pixels" if self.info.observation == "pixels" else "states"
        other = "states" if own == "pixels" else "pixels"
        if other in batch.reads:
            self.fail("observation", f"{name!r} declared observation={self.info.observation!r} but evaluate read "
                      f"batch.{other}" + (" (and caught the refusal)" if error is None else ""),
                      f"read only batch.{own} in evaluate, or register the estimator with "
                      f"observation={'state' if other == 'states' else 'pixels'!r}")
        elif own not in batch.reads and error is None:
            self.fail("observation", f"evaluate returned values without reading batch.{own}",
                      f"compute the values from batch.{own} (the states to evaluate)")
        else:
            self.ok("observation")
        used = sum(sim.calls.values())
        if not self.info.needs_simulator and used:
            calls = ", ".join(f"scene.{k} x{v}" for k, v in sorted(sim.calls.items()))
            self.fail("simulator", f"{name!r} declared needs_simulator=False but evaluate called {calls}",
                      "register the estimator with needs_simulator=True, or estimate from the experience "
                      "collected in fit")
        else:
            self.ok("simulator", "uses the simulator, as declared" if used else "")
        if error is not None:
            if "observation" not in self.results or self.results["observation"].passed:
                self.fail("output-shape", f"evaluate raised {_exc_text(error)}",
                          "evaluate(batch) must return an array of shape (len(batch),); run it alone on "
                          "StateBatch(scene, ...) to see the traceback")
            self.skip_rest("output-shape" if "output-shape" in self.results else "observation")
            return self.results
        values = self._output_rules(raw)
        if values is None:
            self.skip_rest(next(r for r in ("output-shape", "output-dtype", "finite", "non-negative")
                                if not self.results[r].passed))
            return self.results
        self._batch_agreement(est, values)
        self._repeatable(est, values)
        self._determinism(values)
        self._rejects_bad_input(est)
        self._report(est)
        return self.results

    def _output_rules(self, raw: Any) -> np.ndarray | None:
        n = self.n
        try:
            arr = np.asarray(raw)
        except Exception as exc:  # noqa: BLE001
            arr = None
            why = _exc_text(exc)
        if arr is None or arr.dtype == object:
            self.fail("output-shape", f"evaluate returned {type(raw).__name__}, not an array of numbers"
                      + (f" ({why})" if arr is None else ""),
                      "return a numpy array of shape (len(batch),), e.g. np.asarray(values, dtype=np.float64)")
            return None
        if arr.shape != (n,):
            hint = " (return values.ravel() if you computed an (n, 1) column)" if arr.size == n else ""
            self.fail("output-shape", f"evaluate returned shape {arr.shape} for a batch of {n} states",
                      f"return one value per state, shape ({n},){hint}")
            return None
        self.ok("output-shape")
        if arr.dtype.kind not in "fiu":
            self.fail("output-dtype", f"evaluate returned dtype {arr.dtype} (kind {arr.dtype.kind!r})",
                      "return real floats, e.g. np.asarray(values, dtype=np.float64)")
            return None
        self.ok("output-dtype", str(arr.dtype))
        values = arr.astype(np.float64)
        bad = ~np.isfinite(values)
        if bad.any():
            self.fail("finite", f"{int(bad.sum())} of {n} values are not finite (at states "
                      f"{np.round(self.states[bad][:3], 3).tolist()})",
                      "guard divisions and logarithms (e.g. log1p, np.maximum(x, tiny)); empowerment is finite")
            return None
        self.ok("finite")
        if np.any(values < -NEGATIVE_TOLERANCE):
            self.fail("non-negative", f"min value {values.min():.4g} nats; {int(np.sum(values < 0))} of {n} "
                      "values are negative",
                      "channel capacity is >= 0: fix the estimate, or clip round-off with np.maximum(values, 0.0)")
            return None
        self.ok("non-negative", f"range {values.min():.3g}..{values.max():.3g} nats")
        return values

    def _values(self, est: Any, batch: _SpyBatch) -> np.ndarray | str:
        try:
            return np.asarray(est.evaluate(batch), dtype=np.float64).reshape(len(batch))
        except Exception as exc:  # noqa: BLE001
            return _exc_text(exc)

    def _batch_agreement(self, est: Any, values: np.ndarray) -> None:
        fix = ("compute each state's value from that state alone: no statistics over the batch (e.g. BatchNorm in "
               "training mode: call model.eval()), no random draws whose number depends on the batch size (draw "
               "them once, from the seed, in __init__ or fit)")
        singles = []
        for i in range(self.n):
            v = self._values(est, self.subset([i]))
            if isinstance(v, str):
                self.fail("batch-agreement", f"evaluate on a batch of one state raised {v}",
                          "evaluate must accept any batch size, including 1")
                return
            singles.append(v[0])
        singles_arr = np.array(singles)
        if not self.close(singles_arr, values):
            self.fail("batch-agreement", f"values of states evaluated one at a time differ from the same states in "
                      f"one batch by up to {_max_diff(singles_arr, values):.3g} nats (rtol {self.rtol}, "
                      f"atol {self.atol})", fix)
            return
        order = np.arange(self.n)[::-1]
        v = self._values(est, self.subset(order))
        if isinstance(v, str) or not self.close(v[::-1], values):
            self.fail("batch-agreement", "reordering the batch changed the values" + (f": {v}" if isinstance(v, str)
                      else f" by up to {_max_diff(v[::-1], values):.3g} nats"), fix)
            return
        self.ok("batch-agreement", f"max difference {_max_diff(singles_arr, values):.2g} nats")

    def _repeatable(self, est: Any, values: np.ndarray) -> None:
        v = self._values(est, self.batch())
        if isinstance(v, str) or not self.close(v, values):
            self.fail("repeatable", "evaluating the same batch a second time " + (f"raised {v}" if isinstance(v, str)
                      else f"changed the values by up to {_max_diff(v, values):.3g} nats"),
                      "evaluate must not update the estimator or draw fresh random numbers on each call; fix any "
                      "randomness once, from the seed")
            return
        self.ok("repeatable")

    def _determinism(self, values: np.ndarray) -> None:
        est, rule, message = self.build_and_fit("second")
        if rule is not None:
            self.fail("determinism", f"building and fitting a second time failed: {message}",
                      "build and fit must work more than once in a process (no global state left behind)")
            return
        v = self._values(est, self.batch())
        if isinstance(v, str) or not self.close(v, values):
            self.fail("determinism", f"a second build+fit with seed {self.seed} " + (f"raised {v}" if isinstance(v, str)
                      else f"gave values differing by up to {_max_diff(v, values):.3g} nats"),
                      "derive every random choice from the seed the factory and FitContext receive "
                      "(np.random.default_rng(seed), torch.manual_seed(seed), torch.set_num_threads fixed); no "
                      "time-, hash- or thread-order-dependent randomness")
            return
        self.ok("determinism")

    def _rejects_bad_input(self, est: Any) -> None:
        if self.info.observation == "pixels":
            half = np.ascontiguousarray(self.pixels[:, ::2, ::2])  # type: ignore[index]
            bad = self.batch(pixels=half)
            what = f"pixels of shape {half.shape} (expected {self.pixels.shape})"  # type: ignore[union-attr]
            fix = "check batch.pixels.shape[1:] against the frames you trained on and raise ValueError naming both"
        else:
            wide = np.concatenate([self.states, np.zeros((self.n, 1))], axis=1)
            bad = self.batch(states=wide)
            what = f"states of shape {wide.shape} (the scene's state has {self.scene.state_dim} components)"
            fix = ("check batch.states.shape[1] == scene.state_dim and raise ValueError naming the expected "
                   "shape")
        try:
            with np.errstate(all="ignore"):
                est.evaluate(bad)
        except Exception as exc:  # noqa: BLE001 - raising is what the rule asks
            self.ok("rejects-bad-input", f"raised {type(exc).__name__}")
            return
        self.fail("rejects-bad-input", f"evaluate accepted {what} and returned values", fix)

    def _report(self, est: Any) -> None:
        report = getattr(est, "report", None)
        if report is None:
            self.ok("report", "no report attribute")
            return
        fix = "make `report` a dict mapping str to int/float (it is written into metrics.json)"
        if not isinstance(report, Mapping):
            self.fail("report", f"`report` is a {type(report).__name__}", fix)
            return
        for key, value in report.items():
            try:
                number = float(value)
            except (TypeError, ValueError):
                self.fail("report", f"report[{key!r}] = {value!r} is not a number", fix)
                return
            if not isinstance(key, str):
                self.fail("report", f"report key {key!r} is not a string", fix)
                return
            if key == "eval_transitions" and not (math.isfinite(number) and number >= 0):
                self.fail("report", f"report['eval_transitions'] = {value!r}; the runner adds it to the "
                          "transition count", fix)
                return
        self.ok("report", f"{len(report)} entries")


# ------------------------------------------------------------------------------------------------- scoring
@dataclasses.dataclass(frozen=True)
class Score:
    """The shared metrics of one ``empbench run``, as attributes: ``score.spearman``, ``score.top10_iou`` ...

    ``metrics`` holds every metric by name (None where it is undefined, e.g. Spearman on a constant landscape) and,
    under ``"undefined"``, the reason for each undefined one (``score.undefined``); ``cost`` the cost figures (fit
    seconds, env transitions ...), ``run_dir`` the run folder (metrics.json, landscape.png, run.rrd).
    """

    estimator: str
    env: str
    preset: str
    seed: int
    metrics: dict[str, Any]
    cost: dict[str, Any]
    run_dir: Path

    @classmethod
    def from_result(cls, result: Any, env: str) -> Score:
        """The score of a :class:`empbench.running.runner.RunResult`."""
        m = result.metrics
        return cls(m["estimator"], str(env), m["preset"], int(m["seed"]), dict(m["metrics"]), dict(m["cost"]),
                   Path(result.run_dir))

    def __getattr__(self, name: str) -> Any:
        metrics = self.__dict__.get("metrics")
        if metrics is not None and name in metrics:
            return metrics[name]
        if name.startswith("__") or metrics is None:
            raise AttributeError(name)
        raise AttributeError(f"no metric {name!r} in this score; metrics: {', '.join(sorted(metrics))} "
                             "(add one with the register_metrics hook)")

    def __getitem__(self, name: str) -> Any:
        return self.metrics[name]


def run_estimator(estimator: str, env: str = "pendulum", *, preset: str | None = None, seed: int = 0,
                  out: str | Path | None = None, device: str = "cpu") -> Any:
    """Run a registered estimator exactly as ``empbench run ESTIMATOR ENV`` does (fit, evaluate on the grid,
    score against the reference) with the run folder under ``out`` (default: a new temporary folder); returns
    the :class:`empbench.running.runner.RunResult`."""
    from empbench.running.runner import RunConfig, run

    if not isinstance(env, (str, Path)):
        raise EmpbenchError(f"scoring needs an env name or MJCF path, got {type(env).__name__}")
    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="empbench-score-"))
    return run(RunConfig(estimator=estimator, env=str(env), seed=seed, preset=preset, out=out, device=device,
                         progress=False, command=["empbench.testing", estimator, str(env)]))


def score_estimator(estimator: str, env: str = "pendulum", *, preset: str | None = None, seed: int = 0,
                    out: str | Path | None = None, device: str = "cpu") -> Score:
    """:func:`run_estimator`, returned as a :class:`Score` (``score_estimator("mine", "pendulum").spearman``)."""
    return Score.from_result(run_estimator(estimator, env, preset=preset, seed=seed, out=out, device=device), env)


__all__ = ["RULES", "ConformanceError", "ConformanceReport", "RuleResult", "Score", "check_estimator",
           "run_estimator", "sample_grid_states", "score_estimator"]
