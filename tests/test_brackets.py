"""Tighter certified brackets (issue 38, part 4): the Kolchinsky-Tracey lower bound maximised over the input
distribution itself.

Checked here, in nats throughout:

* the new lower bound is at least the committed one (computed by the previous code and stored in
  ``leaderboards/suite/results/*/reference/``) on every committed alphabet-channel task, at the committed states;
* it is certified: recomputed independently at the returned ``q_lower`` it gives the reported value, and it stays
  below an independent Blahut-Arimoto capacity of the channel with its output discretised finely (written here,
  sharing no code with :mod:`empbench.maths.channel`), on 5 small tasks with 1-D and 2-D means, while the upper
  bound stays above it;
* brackets saturated at ``ln M`` are flagged as limited by the alphabet.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

from empbench.maths.channel import bracket_summary, gaussian_mixture_capacity
from empbench.sim.scenes import load_scene
from empbench.suite.tasks import all_tasks, alphabet_means
from empbench_reference import reference_landscape

RESULTS = Path(__file__).resolve().parent.parent / "leaderboards" / "suite" / "results"


def _committed(task: str) -> dict:
    path = RESULTS / task.replace("/", "-") / "reference" / "default-seed0.json"
    return json.loads(path.read_text())["reference"]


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
def test_lower_bound_improves_on_committed_flat_tasks(name: str) -> None:
    # linear dynamics: every state has the same end points up to a shift, so one state stands for all
    old = _committed(name)
    scene = load_scene(name)
    grid = scene.grid()
    state = grid.points[grid.mask.ravel()][:1]
    land = reference_landscape(scene, state, levels=int(old["levels"]), progress=False)
    assert land.sequences == old["sequences"]
    assert land.lower[0] >= max(old["lower"]) - 1e-9
    assert land.lower[0] <= land.value[0] <= land.upper[0]
    assert land.upper[0] <= min(old["upper"]) + 1e-6  # the upper bound's computation is unchanged
    assert land.upper[0] <= np.log(land.sequences) + 1e-12


def test_alphabet_1dof_k1_lower_bound_is_0552() -> None:
    # the example: the committed bracket's lower bound 0.4645, the ascent's 0.5521 (truth 0.6386)
    old = _committed("suite/alphabet-1dof-k1")
    assert min(old["lower"]) == pytest.approx(0.4645, abs=1e-4)
    p = all_tasks()["suite/alphabet-1dof-k1"].linear
    assert p is not None
    res = gaussian_mixture_capacity(alphabet_means(p), p.noise_std, mc_samples=None)
    old_way = gaussian_mixture_capacity(alphabet_means(p), p.noise_std, mc_samples=None, maximise_lower=False)
    assert float(old_way.lower) == pytest.approx(0.4645, abs=1e-4)
    assert float(res.lower) == pytest.approx(0.5521, abs=2e-4)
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


@pytest.mark.parametrize("name", sorted(LANDSCAPE_TASKS))
def test_lower_bound_improves_on_committed_landscapes(name: str) -> None:
    old = _committed(name)
    scene = load_scene(name)
    grid = scene.grid()
    states = grid.points[grid.mask.ravel()]
    assert len(states) == len(old["lower"])  # the committed bounds are on the grid's states, in order
    pick = np.arange(0, len(states), LANDSCAPE_TASKS[name])
    land = reference_landscape(scene, states[pick], levels=int(old["levels"]), progress=False)
    old_lower = np.asarray(old["lower"])[pick]
    ok = np.isfinite(land.lower)
    assert ok.all()
    assert np.all(land.lower >= old_lower - 1e-9)
    assert np.mean(land.lower - old_lower) > 0.02  # a real gain, not a tie
    # the upper bound's computation is unchanged, but its path depends on which states share its batch (here a
    # subset of the grid) and it is not converged everywhere, so it is not compared with the committed one here
    assert np.all(land.upper >= old_lower)
    assert np.all(land.lower <= land.value) and np.all(land.value <= land.upper)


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
