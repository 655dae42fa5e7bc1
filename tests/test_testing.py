"""empbench.testing.check_estimator: real estimators pass every rule; each deliberately broken estimator breaks
exactly the rule it violates, with a message naming the rule and the fix; wrong arguments fail clearly."""

from __future__ import annotations

import numpy as np
import pytest

from empbench.base.errors import EmpbenchError, UnknownNameError
from empbench.contract.estimator import EstimatorInfo
from empbench.testing import RULES, ConformanceError, check_estimator


@pytest.fixture(scope="module")
def small(data_dir):
    from empbench.sim.scenes import load_scene

    return load_scene(str(data_dir / "pendulum_9x9.xml"))


def info(cls, *, observation="state", needs_simulator=True, factory=None):
    """An unregistered EstimatorInfo around a throwaway estimator class."""
    factory = factory or (lambda scene, *, preset, seed, device: cls(scene, seed))
    return EstimatorInfo(cls.__name__.lower(), factory, observation, needs_simulator, ("default",), "default",
                         "test estimator", "test")


class Good:
    """A small honest estimator: spread of the end states of 8 fixed random sequences."""

    def __init__(self, scene, seed):
        self.scene = scene
        self.actions = np.random.default_rng(seed).uniform(-1, 1, size=(8, scene.horizon, scene.nu))

    def fit(self, context):
        pass

    def evaluate(self, batch):
        s = np.asarray(batch.states, dtype=float)
        if s.shape[1:] != (self.scene.state_dim,):
            raise ValueError(f"states must be (n, {self.scene.state_dim})")
        ends = self.scene.scaled(self.scene.rollout(np.repeat(s, 8, axis=0), np.tile(self.actions, (len(s), 1, 1))))
        return np.log1p(ends.reshape(len(s), 8, -1).std(axis=1).sum(axis=1))


class Column(Good):
    def evaluate(self, batch):
        return super().evaluate(batch)[:, None]


class Negative(Good):
    def evaluate(self, batch):
        return super().evaluate(batch) - 10.0


class NotFinite(Good):
    def evaluate(self, batch):
        v = super().evaluate(batch)
        v[0] = np.nan
        return v


class Complex(Good):
    def evaluate(self, batch):
        return super().evaluate(batch) + 0j


class BatchNormed(Good):
    def evaluate(self, batch):
        v = super().evaluate(batch)
        return v - v.min()  # depends on the other states of the batch


class Noisy(Good):
    def __init__(self, scene, seed):
        super().__init__(scene, seed)
        self.rng = np.random.default_rng(seed)

    def evaluate(self, batch):
        return super().evaluate(batch) + self.rng.uniform(0, 0.1, size=len(batch))  # fresh draws every call


class Unseeded(Good):
    def __init__(self, scene, seed):
        super().__init__(scene, seed)
        self.actions = np.random.default_rng().uniform(-1, 1, size=self.actions.shape)  # ignores the seed


class Lenient(Good):
    def evaluate(self, batch):
        s = batch.states
        return np.full(len(s), 0.5)  # never checks the state width


class FitFails(Good):
    def fit(self, context):
        raise RuntimeError("no data")


class BadReport(Good):
    report = ["not", "a", "dict"]


class Peeks(Good):
    """Declares pixels but reads the states, and hides the refusal."""

    def evaluate(self, batch):
        try:
            batch.states
        except PermissionError:
            pass
        if batch.pixels.shape[1:3] != (64, 64):
            raise ValueError("expected 64x64 frames")
        return np.full(len(batch.pixels), 0.1)


class Pixels(Good):
    """An honest pixel estimator: mean brightness of the last frame."""

    def evaluate(self, batch):
        px = batch.pixels
        if px.shape[1:3] != (64, 64):
            raise ValueError("expected 64x64 frames")
        return px[..., -3:].reshape(len(px), -1).mean(axis=1) / 255.0


BROKEN = [
    (Column, {}, "output-shape", "values.ravel()"),
    (Negative, {}, "non-negative", "np.maximum"),
    (NotFinite, {}, "finite", "log1p"),
    (Complex, {}, "output-dtype", "dtype=np.float64"),
    (BatchNormed, {}, "batch-agreement", "statistics over the batch"),
    (Noisy, {}, ("batch-agreement", "repeatable"), "fresh random numbers"),
    (Unseeded, {}, "determinism", "from the seed"),
    (Lenient, {}, "rejects-bad-input", "state_dim"),
    (Good, {"needs_simulator": False}, "simulator", "needs_simulator=True"),
    (BadReport, {}, "report", "dict mapping str"),
    (Peeks, {"observation": "pixels", "needs_simulator": False}, "observation", "observation='state'"),
]


def test_an_honest_estimator_passes_every_rule(small):
    report = check_estimator(info(Good), small, n_states=4)
    assert report.ok and [r.rule for r in report.results] == list(RULES)
    assert all(r.passed for r in report.results)


@pytest.mark.parametrize("cls, declared, rules, fix", BROKEN, ids=[b[0].__name__ for b in BROKEN])
def test_each_broken_estimator_breaks_exactly_its_rule(small, cls, declared, rules, fix):
    rules = (rules,) if isinstance(rules, str) else rules
    report = check_estimator(info(cls, **declared), small, n_states=4, raise_on_failure=False)
    assert [r.rule for r in report.failures] == list(rules), report.failure_text()
    rule = rules[-1]  # (fresh random draws on every call break batch agreement too)
    text = str(report.result(rule))
    assert text.startswith(f"rule {rule!r} broke:") and "Fix:" in text and fix in text


def test_failures_raise_one_error_listing_every_broken_rule(small):
    with pytest.raises(ConformanceError) as err:
        check_estimator(info(Negative), small, n_states=3)
    assert isinstance(err.value, AssertionError) and isinstance(err.value, EmpbenchError)
    assert "rule 'non-negative' broke" in str(err.value) and "'negative'" in str(err.value)


def test_a_broken_factory_or_fit_skips_the_rules_that_need_it(small):
    bad_factory = info(Good, factory=lambda scene, *, preset: Good(scene, 0))  # misses seed and device
    report = check_estimator(bad_factory, small, n_states=3, raise_on_failure=False)
    assert [r.rule for r in report.failures] == ["build"]
    assert "(scene, *, preset, seed, device)" in report.failures[0].fix
    assert {r.status for r in report.results[1:]} == {"skipped"}
    report = check_estimator(info(FitFails), small, n_states=3, raise_on_failure=False)
    assert [r.rule for r in report.failures] == ["fit"] and "no data" in report.failures[0].message


def test_a_pixel_estimator_gets_frames_and_never_the_state(small):
    report = check_estimator(info(Pixels, observation="pixels", needs_simulator=False), small, n_states=3)
    assert report.ok and report.observation == "pixels"


def test_the_built_in_estimators_conform(small):
    for name in ("analytic", "reference"):
        assert check_estimator(name, small, n_states=3).ok


def test_the_learned_pixel_estimator_conforms_under_its_tiny_preset(small):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    assert check_estimator("latent", small, preset="tiny", n_states=3).ok


def test_wrong_arguments_fail_before_anything_runs(small):
    with pytest.raises(UnknownNameError, match="Did you mean 'analytic'"):
        check_estimator("analytik", small)
    with pytest.raises(UnknownNameError, match="preset of estimator 'analytic'"):
        check_estimator("analytic", small, preset="huge")
    with pytest.raises(EmpbenchError, match="n_states must be a whole number >= 2"):
        check_estimator("analytic", small, n_states=1)
    with pytest.raises(EmpbenchError, match="unknown env 'pendulumm'"):
        check_estimator("analytic", "pendulumm")
    with pytest.raises(EmpbenchError, match="estimator name"):
        check_estimator(42, small)
    with pytest.raises(EmpbenchError, match="has only 81 grid states"):
        check_estimator("analytic", small, n_states=100)
