"""Tighter certified brackets (issue 38, part 4): the Kolchinsky-Tracey lower bound maximised over the input
distribution itself.

Checked here, in nats throughout:

* the new lower bound is at least the previous code's (``maximise_lower=False``: the best bound over the
  Blahut-Arimoto iterates, computed here on the same inputs) on every committed alphabet-channel task, with a real
  gain wherever the alphabet does not saturate the bracket, and the committed suite rows of the reference
  (``leaderboards/suite/results/*/reference/``, re-run since) hold what the current code computes;
* it is certified: recomputed independently at the returned ``q_lower`` it gives the reported value, and it stays
  below an independent Blahut-Arimoto capacity of the channel with its output discretised finely (written here,
  sharing no code with :mod:`empbench.maths.channel`), on 5 small tasks with 1-D and 2-D means, while the upper
  bound stays above it;
* brackets saturated at ``ln M`` are flagged as limited by the alphabet.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

from empbench.contract.scene import Scene
from empbench.maths.channel import bracket_summary, gaussian_mixture_capacity
from empbench.sim.scenes import load_scene
from empbench.suite.tasks import all_tasks, alphabet_means
from empbench_reference import reference_landscape
from empbench_reference.compute import ROLLOUTS, TOL, distinct_means

RESULTS = Path(__file__).resolve().parent.parent / "leaderboards" / "suite" / "results"


def _row(task: str) -> dict:
    """The committed suite row of the reference on ``task``."""
    return json.loads((RESULTS / task.replace("/", "-") / "reference" / "default-seed0.json").read_text())


def _committed(task: str) -> dict:
    return _row(task)["reference"]


def _kt_lower(means: np.ndarray, sigma: float, q: np.ndarray) -> float:
    """-sum_i q_i ln sum_j q_j exp(-|mu_i - mu_j|^2 / (8 sigma^2)), with scipy's logsumexp (independent code)."""
    d = np.sum((means[:, None, :] - means[None, :, :]) ** 2, axis=-1)
    on = q > 0
    inner = logsumexp(np.log(q[on])[None, :] - d[np.ix_(on, on)] / (8 * sigma**2), axis=1)
    return -float(np.sum(q[on] * inner))


def _discretised_ba(means: np.ndarray, sigma: float, cells: int) -> tuple[float, float]:
    """Blahut-Arimoto (lower, upper) in nats of the channel a -> mu_a + sigma eps with its output quantised to a grid
    of ``cells`` bins per dimension over the means' range +- 9 sigma (outer bins open): exact Gaussian cell masses
    (the noise is isotropic, so a cell's mass is a product of 1-D normal CDF differences). Quantising can only lose
    information, so the capacity found is <= the channel's, and within ~1e-3 nats of it at these resolutions."""
    m, d = means.shape
    per_dim = []
    for k in range(d):
        edges = np.linspace(means[:, k].min() - 9 * sigma, means[:, k].max() + 9 * sigma, cells + 1)
        edges[0], edges[-1] = -np.inf, np.inf
        per_dim.append(np.diff(norm.cdf((edges[None, :] - means[:, k, None]) / sigma), axis=1))  # (M, cells)
    p = per_dim[0]
    for extra in per_dim[1:]:
        p = (p[:, :, None] * extra[:, None, :]).reshape(m, -1)
    p /= p.sum(axis=1, keepdims=True)
    log_p = np.log(np.where(p > 0, p, 1.0))
    q = np.full(m, 1.0 / m)
    lower, upper = 0.0, np.inf
    for _ in range(20_000):
        r = q @ p
        div = np.sum(p * (log_p - np.log(np.where(r > 0, r, 1.0))), axis=1)
        lower, upper = max(lower, float(q @ div)), min(upper, float(div.max()))
        if upper - lower < 1e-7:
            break
        q = q * np.exp(div - div.max())
        q /= q.sum()
    return lower, upper


# --- the committed tasks -------------------------------------------------------------------------------------

FLAT_TASKS = sorted(name for name, t in all_tasks().items() if t.flat and (RESULTS / t.slug / "reference").is_dir())
#: landscape tasks checked at every ``step``-th committed state (their rollouts and bounds take seconds)
LANDSCAPE_TASKS = {"suite/pendulum-k5": 12, "suite/pendulum-k10": 20, "suite/pendulum-k20": 20,
                   "suite/acrobot-k5": 8, "suite/acrobot-k10": 10, "suite/contact-wall": 12,
                   "suite/contact-wall-frictionless": 12, "suite/gap-w2p5": 10, "suite/gap-w6": 12}


def test_every_committed_alphabet_task_is_checked() -> None:
    committed = {p.parent.parent.name for p in RESULTS.glob("*/reference/default-seed0.json")}
    checked = {name.replace("/", "-") for name in [*FLAT_TASKS, *LANDSCAPE_TASKS]}
    landscape = {t.slug for t in all_tasks().values() if not t.flat}
    assert landscape & committed <= checked | {"suite-gap-w3", "suite-gap-w4"}  # two gap widths stand for four
    assert {t.replace("/", "-") for t in FLAT_TASKS} == {s for s in committed if s not in landscape}


@pytest.mark.parametrize("name", FLAT_TASKS)
def test_lower_bound_improves_on_the_previous_code_on_flat_tasks(name: str) -> None:
    """The committed rows hold the new brackets, and a replaced row's ``history`` keeps its provenance, not its
    bounds, so the previous code's lower bound is computed here (``maximise_lower=False``) on the alphabet's
    closed-form end points (:func:`alphabet_means`, no simulator), beside the current one on the same means. The
    reference, rolling the simulator out at one grid state (linear dynamics: every state has the same end points up
    to a shift), must give the current bracket, and so must the committed row on every state."""
    committed = _committed(name)
    p = all_tasks()[name].linear
    assert p is not None
    means = alphabet_means(dataclasses.replace(p, levels=int(committed["levels"])))
    assert len(means) == committed["sequences"]
    new = gaussian_mixture_capacity(means, p.noise_std, tol=TOL, mc_samples=None)
    old = gaussian_mixture_capacity(means, p.noise_std, tol=TOL, mc_samples=None, maximise_lower=False)
    assert float(new.lower) >= float(old.lower) - 1e-9
    if len(means) > 2 and float(old.lower) < np.log(len(means)) - 1e-3:
        # not saturated at ln M, nor two inputs (uniform q is optimal by symmetry): a real gain, not a tie
        assert float(new.lower) - float(old.lower) > 0.01
    assert float(new.upper) == pytest.approx(float(old.upper), abs=1e-12)  # the upper bound's computation is unchanged
    scene = load_scene(name)
    grid = scene.grid()
    land = reference_landscape(scene, grid.points[grid.mask.ravel()][:1], levels=int(committed["levels"]),
                               progress=False)
    assert land.sequences == committed["sequences"]
    assert land.lower[0] == pytest.approx(float(new.lower), abs=1e-9)
    assert land.upper[0] == pytest.approx(float(new.upper), abs=1e-9)
    np.testing.assert_allclose(committed["lower"], float(new.lower), rtol=0, atol=1e-9)
    np.testing.assert_allclose(committed["upper"], float(new.upper), rtol=0, atol=1e-9)
    assert land.lower[0] <= land.value[0] <= land.upper[0] <= np.log(land.sequences) + 1e-12


def test_flat_tasks_gain_on_average() -> None:
    # the flat tasks' mean gain of the lower bound over the previous code's, saturated and two-input tasks included
    gains = []
    for name in FLAT_TASKS:
        p = all_tasks()[name].linear
        assert p is not None
        means = alphabet_means(dataclasses.replace(p, levels=int(_committed(name)["levels"])))
        new, old = (gaussian_mixture_capacity(means, p.noise_std, tol=TOL, mc_samples=None, maximise_lower=flag)
                    for flag in (True, False))
        gains.append(float(new.lower) - float(old.lower))
    assert min(gains) >= -1e-9 and np.mean(gains) > 0.02


def test_alphabet_1dof_k1_lower_bound_is_0552() -> None:
    # the example: the previous code's lower bound 0.4645, the ascent's 0.5521 (truth 0.6386); the
    # committed row, re-run, holds the ascent's
    committed = _committed("suite/alphabet-1dof-k1")
    assert min(committed["lower"]) == pytest.approx(0.552, abs=5e-4)
    assert max(committed["lower"]) == pytest.approx(0.552, abs=5e-4)
    p = all_tasks()["suite/alphabet-1dof-k1"].linear
    assert p is not None
    res = gaussian_mixture_capacity(alphabet_means(p), p.noise_std, mc_samples=None)
    old_way = gaussian_mixture_capacity(alphabet_means(p), p.noise_std, mc_samples=None, maximise_lower=False)
    assert float(old_way.lower) == pytest.approx(0.4645, abs=1e-4)
    assert float(res.lower) == pytest.approx(0.5521, abs=2e-4)
    np.testing.assert_allclose(committed["lower"], float(res.lower), rtol=0, atol=1e-9)
    lo, hi = all_tasks()["suite/alphabet-1dof-k1"].truth_bounds()  # type: ignore[misc]
    assert float(res.lower) <= lo and hi <= float(res.upper)
    assert float(res.width) < float(old_way.width) - 0.08


def test_linear_1dof_k1_bracket() -> None:
    # two sequences (levels 2): the ascent's q is uniform by symmetry, and the lower bound is I_lo(1/2, 1/2)
    old = _committed("suite/linear-1dof-k1")
    p = all_tasks()["suite/linear-1dof-k1"].linear
    assert p is not None
    means = alphabet_means(p.__class__(**{**p.__dict__, "levels": int(old["levels"])}))
    res = gaussian_mixture_capacity(means, p.noise_std, mc_samples=None)
    assert float(res.lower) >= max(old["lower"]) - 1e-3  # the committed value merged end points (<= 1.25e-3)
    assert float(res.lower) == pytest.approx(_kt_lower(means, p.noise_std, np.full(2, 0.5)), abs=1e-9)


CHUNK = 16  # states the reference solves as one batch (reference_landscape's default chunk)


def _reference_inputs(scene: Scene, states: np.ndarray, levels: int) -> np.ndarray:
    """The means the reference solves for ``states`` (at most one batch of :data:`CHUNK`, all finite), rebuilt as
    :func:`empbench_reference.compute.reference_landscape` builds them: its rollouts (the prefix tree, or every
    sequence where actions are held), the scene's scaling, identical end points merged and each state padded to the
    batch's width."""
    assert len(states) <= CHUNK
    finals = scene.scaled(ROLLOUTS["tree" if scene.spec.alphabet_hold == 1 else "enumerate"](scene, states, levels))
    assert np.all(np.isfinite(finals))
    return distinct_means(finals, scene.spec.noise_std)[0]


@pytest.mark.parametrize("name", sorted(LANDSCAPE_TASKS))
def test_lower_bound_improves_on_the_previous_code_on_landscapes(name: str) -> None:
    """``reference_landscape`` has no switch for the previous code's bound, and a replaced row's ``history`` keeps
    its provenance, not its bounds; so the test rebuilds the reference's inputs at states spread over the committed
    grid (one batch, so padded alike), checks the rebuild against the reference itself (the same bracket to
    round-off), and calls :func:`gaussian_mixture_capacity` on them twice: as the reference does, and with
    ``maximise_lower=False`` (the previous code)."""
    committed = _committed(name)
    scene = load_scene(name)
    grid = scene.grid()
    states = grid.points[grid.mask.ravel()]
    assert len(states) == len(committed["lower"])  # the committed bounds are on the grid's states, in order
    levels = int(committed["levels"])
    pick = np.arange(0, len(states), LANDSCAPE_TASKS[name])
    means, sigma = _reference_inputs(scene, states[pick], levels), scene.spec.noise_std
    new = gaussian_mixture_capacity(means, sigma, tol=TOL, mc_samples=None)
    old = gaussian_mixture_capacity(means, sigma, tol=TOL, mc_samples=None, maximise_lower=False)
    land = reference_landscape(scene, states[pick], levels=levels, progress=False)
    np.testing.assert_allclose(land.lower, new.lower, rtol=0, atol=1e-12)  # the rebuild is the reference's
    np.testing.assert_allclose(land.upper, new.upper, rtol=0, atol=1e-12)
    assert np.all(new.lower >= old.lower - 1e-9)
    assert np.mean(new.lower - old.lower) > 0.02  # a real gain, not a tie
    np.testing.assert_allclose(new.upper, old.upper, rtol=0, atol=1e-12)  # the upper bound's computation is unchanged
    assert np.all(land.lower <= land.value) and np.all(land.value <= land.upper)


@pytest.mark.parametrize("name", sorted(LANDSCAPE_TASKS))
def test_committed_landscape_brackets_are_the_current_codes(name: str) -> None:
    """The committed reference row holds what the current code computes: the grid's first :data:`CHUNK` states,
    which the committed run solved as one batch, give its bounds and point values to round-off (states batched
    otherwise move by the ascent's and Blahut-Arimoto's tolerances, so only a whole batch is compared exactly), and
    its lower bounds there are above the previous code's."""
    committed = _committed(name)
    scene = load_scene(name)
    grid = scene.grid()
    block = grid.points[grid.mask.ravel()][:CHUNK]
    levels = int(committed["levels"])
    land = reference_landscape(scene, block, levels=levels, progress=False)
    np.testing.assert_allclose(committed["lower"][:CHUNK], land.lower, rtol=0, atol=1e-9)
    np.testing.assert_allclose(committed["upper"][:CHUNK], land.upper, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_row(name)["truth"]["values"][:CHUNK], land.value, rtol=0, atol=1e-9)
    old = gaussian_mixture_capacity(_reference_inputs(scene, block, levels), scene.spec.noise_std, tol=TOL,
                                    mc_samples=None, maximise_lower=False)
    assert np.all(np.asarray(committed["lower"][:CHUNK]) >= old.lower - 1e-9)
    assert np.mean(np.asarray(committed["lower"][:CHUNK]) - old.lower) > 0.02


# --- certification against an independent capacity -------------------------------------------------------

def _task_means(name: str) -> tuple[np.ndarray, float]:
    p = all_tasks()[name].linear
    assert p is not None
    return alphabet_means(p), p.noise_std


def _small_tasks() -> dict[str, tuple[np.ndarray, float, int]]:
    rng = np.random.default_rng(38)
    one_d = np.sort(rng.uniform(0.0, 5.0, size=6))[:, None]
    two_d = rng.normal(size=(7, 2)) * 1.5
    return {
        "alphabet-1dof-k1 (2-D means)": (*_task_means("suite/alphabet-1dof-k1"), 600),
        "alphabet-1dof-k3 (2-D means)": (*_task_means("suite/alphabet-1dof-k3"), 500),
        "alphabet-1dof-k4 (2-D means)": (*_task_means("suite/alphabet-1dof-k4"), 400),
        "random 1-D, 6 inputs": (one_d, 1.0, 20_000),
        "random 2-D, 7 inputs": (two_d, 0.7, 500),
    }


@pytest.mark.parametrize("case", sorted(_small_tasks()))
def test_bracket_holds_an_independent_blahut_arimoto(case: str) -> None:
    means, sigma, cells = _small_tasks()[case]
    res = gaussian_mixture_capacity(means, sigma, mc_samples=None)
    old = gaussian_mixture_capacity(means, sigma, mc_samples=None, maximise_lower=False)
    ba_lower, ba_upper = _discretised_ba(means, sigma, cells)  # C_quantised <= C, within ~1e-3 of it
    assert ba_upper - ba_lower < 1e-6
    # certified: the lower bound, recomputed independently at the returned q_lower, is what was reported
    assert float(res.lower) == pytest.approx(_kt_lower(means, sigma, res.q_lower), abs=1e-10)
    np.testing.assert_allclose(res.q_lower.sum(), 1.0, rtol=1e-12)
    assert np.all(res.q_lower >= 0)
    assert float(res.lower) <= ba_upper + 2e-3  # lower <= C, and C exceeds the quantised capacity by < 2e-3
    assert ba_lower <= float(res.upper) + 1e-9  # the quantised capacity <= C <= upper
    assert float(res.lower) >= float(old.lower) - 1e-12
    assert float(res.upper) == pytest.approx(float(old.upper), abs=1e-12)


def test_lower_tolerance_only_loosens() -> None:
    # a coarse stopping rule stops earlier and lower, but stays a lower bound evaluated at its own q
    rng = np.random.default_rng(5)
    means = rng.normal(size=(6, 40, 2))
    fine = gaussian_mixture_capacity(means, 0.4, mc_samples=None, lower_tol=1e-7)
    coarse = gaussian_mixture_capacity(means, 0.4, mc_samples=None, lower_tol=1e-2, lower_iter=20)
    assert coarse.lower_iterations <= 20 < fine.lower_iterations
    assert np.all(coarse.lower <= fine.lower + 1e-9)
    for b in range(6):
        assert float(coarse.lower[b]) >= _kt_lower(means[b], 0.4, coarse.q_lower[b]) - 1e-10
        assert float(fine.lower[b]) == pytest.approx(_kt_lower(means[b], 0.4, fine.q_lower[b]), abs=1e-10)
    with pytest.raises(ValueError, match="lower_tol"):
        gaussian_mixture_capacity(means, 0.4, lower_tol=0.0)
    with pytest.raises(ValueError, match="lower_iter"):
        gaussian_mixture_capacity(means, 0.4, lower_iter=0)


# --- saturation at ln M -----------------------------------------------------------------------------------

def test_saturated_brackets_name_the_alphabet() -> None:
    old = _committed("suite/linear-4dof-k20")  # 256 sequences, both bounds at ln 256 on every state
    summary = bracket_summary(old["lower"], old["upper"], int(old["sequences"]))
    assert summary.saturated == summary.states == len(old["lower"])
    assert summary.ln_m == pytest.approx(np.log(256))
    assert summary.max_width < 1e-3
    assert summary.message is not None
    for needed in ("alphabet, not the channel", "empbench:alphabet_levels", "empbench:alphabet_hold"):
        assert needed in summary.message
    json.dumps(summary.to_json())


def test_unsaturated_brackets_say_nothing_and_report_widths() -> None:
    lower = np.array([0.5, 1.0, np.nan, 1.2])
    upper = np.array([0.9, 1.3, np.nan, np.log(4) - 0.01])
    summary = bracket_summary(lower, upper, 4)
    assert summary.states == 3 and summary.saturated == 0 and summary.message is None
    assert summary.mean_width == pytest.approx(np.mean([0.4, 0.3, np.log(4) - 1.21]))
    assert summary.max_width == pytest.approx(0.4)
    # one state at ln M: only the upper bound there is not enough, both bounds must reach it
    part = bracket_summary([np.log(4) - 0.5, np.log(4)], [np.log(4), np.log(4)], 4)
    assert part.saturated == 1 and part.message is not None and part.message.startswith("1 of 2 states")
    with pytest.raises(ValueError):
        bracket_summary([0.0], [0.0, 1.0], 2)
