"""empbench's pytest plugin, driven through pytester: the fixtures, the --empbench-estimator suite and its
summary table, failures reported by rule, and a plugin that stays out of the way when unused."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest_plugins = ["pytester"]

# Nested runs that fit and score go through subprocesses: pytester's in-process runs drop the modules they imported
# when they finish, and re-importing numpy / mujoco / torch extensions in one process is not safe. The light
# in-process runs below find every plugin module already imported here.
from empbench.contract.registry import get_plugins  # noqa: E402

get_plugins()


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.getbasetemp() / "shared-reference-cache")  # this session's, shared by plugin tests


@pytest.fixture(autouse=True)
def _one_reference_cache(shared_cache, monkeypatch):
    monkeypatch.setenv("EMPBENCH_CACHE", shared_cache)  # the nested runs share one (still isolated) cache


@pytest.fixture
def small_env(data_dir) -> str:
    return f"--empbench-env={data_dir / 'pendulum_9x9.xml'}"


def test_fixtures_build_scenes_references_runs_and_scores(pytester, small_env):
    pytester.makepyfile(test_author="""
        import numpy as np

        def test_score(score, empbench_env):
            s = score("analytic", empbench_env)
            assert s.spearman > 0.9 and s.preset == "default" and (s.run_dir / "metrics.json").exists()
            assert s is not None and score("analytic", empbench_env).metrics == s.metrics  # cached, same numbers

        def test_run_and_reference(empbench_run, empbench_reference, empbench_scene, empbench_env):
            result = empbench_run("analytic", empbench_env)
            land = empbench_reference(empbench_env)
            assert np.allclose(result.reference, land.value, equal_nan=True)
            assert empbench_scene(empbench_env).grid().shape == (9, 9) == result.grid.shape

        def test_check(empbench_check, empbench_env):
            assert empbench_check("analytic", empbench_env).ok

        def test_unknown_metric(score, empbench_env):
            import pytest
            with pytest.raises(AttributeError, match="no metric 'spearmann'.*spearman"):
                score("analytic", empbench_env).spearmann
    """)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", small_env, "--empbench-states", "3")
    result.assert_outcomes(passed=4)
    result.stdout.fnmatch_lines(["*empbench: conformance and scores against the reference*",
                                 "estimator*env*preset*seed*conformance*spearman*",
                                 "analytic*pendulum_9x9.xml*default*0*13/13 ok*0.99*"])


def test_the_suite_runs_every_rule_and_a_score_for_an_installed_estimator(pytester, small_env):
    pytester.makepyfile(test_other="def test_beside_the_suite():\n    assert True\n")
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-v", "test_other.py", "--empbench-estimator",
                                           "analytic", small_env, "--empbench-min-spearman", "0.9",
                                           "--empbench-states", "3")
    result.assert_outcomes(passed=15)  # 13 rules + the score, and the test of the path given
    result.stdout.fnmatch_lines(["*test_other.py::test_beside_the_suite PASSED*",
                                 "*empbench::analytic[[]pendulum_9x9[]]::conformance[[]batch-agreement[]] PASSED*",
                                 "*empbench::analytic[[]pendulum_9x9[]]::score PASSED*",
                                 "analytic*13/13 ok*"])


def test_a_broken_estimator_fails_by_rule_with_the_fix(pytester, small_env):
    pytester.makeconftest("""
        import numpy as np
        import empbench
        from empbench.contract.registry import get_plugins

        class Negative:
            def __init__(self, scene, *, preset, seed, device):
                self.scene = scene
            def fit(self, context):
                pass
            def evaluate(self, batch):
                s = batch.states
                if s.shape[1] != self.scene.state_dim:
                    raise ValueError("bad width")
                return -1.0 - np.abs(s[:, 0])

        class Plugin:
            @empbench.hookimpl
            def register_estimators(self, register):
                register("negative", Negative, observation="state", needs_simulator=False)

        def pytest_configure(config):
            get_plugins().add_plugin(Plugin(), name="negative-plugin")
    """)
    pytester.makepyfile(test_project="def test_not_in_the_suite():\n    assert False\n")
    # no test path given: only the suite runs, not the project's own tests
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--empbench-estimator", "negative", small_env,
                                           "--empbench-states", "3")
    outcomes = result.parseoutcomes()
    assert outcomes["failed"] == 2 and outcomes["passed"] == 7 and outcomes["skipped"] == 5  # non-negative + score
    result.stdout.fnmatch_lines(["*rule 'non-negative' broke: min value -* nats; 3 of 3 values are negative "
                                 "Fix: channel capacity is >= 0*",
                                 "*negative*returned negative empowerment*"])
    result.stdout.fnmatch_lines(["negative*7/13 broke: non-negative*", "negative on *run failed*"])
    assert result.ret == 1 and "test_not_in_the_suite" not in result.stdout.str()


def test_an_unknown_estimator_is_a_clear_collection_error(pytester):
    result = pytester.runpytest("-p", "no:cacheprovider", "--empbench-estimator", "analytik")
    result.stdout.fnmatch_lines(["*--empbench-estimator analytik: unknown estimator 'analytik'. Did you mean "
                                 "'analytic'?*"])
    assert result.ret != 0


def test_bad_option_values_are_usage_errors(pytester):
    result = pytester.runpytest("-p", "no:cacheprovider", "--empbench-states", "1")
    result.stderr.fnmatch_lines(["*--empbench-states must be >= 2, got 1*"])
    assert result.ret == pytest.ExitCode.USAGE_ERROR


def test_without_the_options_the_plugin_adds_no_tests_and_no_table(pytester):
    pytester.makepyfile(test_plain="def test_plain():\n    assert True\n")
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
    assert "empbench:" not in result.stdout.str()


def test_loading_the_plugin_imports_nothing_heavy():
    code = textwrap.dedent("""
        import sys
        import empbench.testing.pytest_plugin
        heavy = [m for m in ("torch", "matplotlib", "rerun", "scipy", "empbench.running.runner",
                             "empbench.testing.checks") if m in sys.modules]
        print(heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
