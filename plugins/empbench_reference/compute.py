"""Reference landscapes: alphabet enumeration, exact rollouts, Gaussian-mixture Blahut–Arimoto, disk cache."""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np
from tqdm.auto import tqdm

import empbench
from empbench.base.cache import ArrayCache, make_key
from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import CostEstimate, FitContext, GridLandscape, StateBatch
from empbench.contract.scene import Grid, Scene
from empbench.maths import alphabets
from empbench.maths.alphabets import MAX_SEQUENCES
from empbench.maths.channel import gaussian_mixture_capacity
from empbench_reference.rollouts import enumerated_finals, tree_finals

MAX_ALPHABET = 16_384  # sequences per state at most: Blahut-Arimoto holds M x M matrices (2 GiB each at this M)
ALGORITHM = "kt-ba-gh/5"  # bump when the computation changes: it is part of the cache key
TOL = 1e-4
QUADRATURE_NODES = 256  # Gauss-Hermite nodes per input for I(q): n per output dimension, n**d <= this
SUPPORT_MASS = 1e-9  # inputs with less optimised probability than this are left out of the I(q) sum
QUADRATURE_BLOCK = 2**21  # doubles of the largest temporary of I(q)'s quadrature (16 MiB)
# End points on one lattice cell of this fraction of sigma are merged into one output. Moving a mean by
# delta changes each output law by KL <= delta^2 / (2 sigma^2) (here <= 1.25e-3 nats), so bounds and values move
# by about that much; in exchange Blahut-Arimoto sees tens instead of hundreds of near-identical inputs.
MERGE_FRACTION = 0.05
ESTIMATE_QUICK = 0.5  # s: a state cheaper than this is measured again in a batch (cost_estimate)
ESTIMATE_BATCH = 16  # states of that batch (one Blahut-Arimoto chunk)


def default_levels(scene: Scene, cap: int = MAX_SEQUENCES) -> int:
    """The declared levels, else the largest number (>= 2, <= 3) whose alphabet fits in ``cap`` (see alphabets)."""
    return alphabets.default_levels(scene, cap)


def check_alphabet(scene: Scene, levels: int, chunk: int = 16) -> None:
    """Refuse, before anything is allocated, an alphabet over :data:`MAX_ALPHABET` sequences per state or one whose
    matrices for a chunk of states would not fit in the memory available now."""
    n = alphabets.blocks(scene) * scene.nu  # independent action choices per sequence
    m = alphabets.sequence_count(scene, levels)
    fit = max((lv for lv in range(2, levels) if lv**n <= MAX_ALPHABET), default=None)
    fix = (f"pass --levels {fit} (or fewer)" if fit else
           f"shorten the horizon: {scene.horizon} steps x {scene.nu} actuator(s) give 2^{n} sequences even at 2 "
           "levels (--horizon, or empbench:horizon in the scene)")
    if m > MAX_ALPHABET:
        raise EmpbenchError(f"reference levels {levels}: {levels}^{n} = {m} action sequences per state, over the "
                            f"limit of {MAX_ALPHABET}; {fix}")
    need = 3 * min(chunk, 4) * m * m * 8  # distance, kernel and log-kernel matrices of a few states at once
    avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if need > avail:
        raise EmpbenchError(f"reference levels {levels}: {m} action sequences per state need about "
                            f"{need / 2**30:.1f} GiB, more than the {avail / 2**30:.1f} GiB of memory available; "
                            + (f"pass --levels {levels - 1} (or fewer)" if levels > 2 else fix))


def check_quadrature(scene: Scene) -> None:
    """Refuse a state with more dimensions than the quadrature of I(q) can cover with two nodes on each (2^d nodes
    per input, over :data:`QUADRATURE_NODES` past d = 8), before anything is allocated."""
    d = scene.state_dim
    if 2**d > QUADRATURE_NODES:
        raise EmpbenchError(
            f"{scene.name}: the reference computes each state's information by Gauss-Hermite quadrature with at "
            f"least 2 nodes per state dimension; this state has {d} dimensions, so 2^{d} = {2**d:,} nodes per "
            f"action sequence, over the {QUADRATURE_NODES} it allows (d <= {QUADRATURE_NODES.bit_length() - 1}); "
            "declare fewer state components (empbench:state), or run estimators without a reference "
            "(empbench run --no-reference)")


def action_alphabet(scene: Scene, levels: int) -> np.ndarray:
    """Every (structured, see :mod:`empbench.maths.alphabets`) k-step sequence: (M, k, nu); refuses what
    cannot be enumerated."""
    return alphabets.action_alphabet(scene, levels)




def distinct_means(finals: np.ndarray, sigma: float) -> tuple[np.ndarray, int]:
    """Merge identical end points (inputs with the same output are one input for the capacity); pad every
    state's list to the same length with copies of its first mean (copies change no bound or value)."""
    keys = np.round(finals / (sigma * MERGE_FRACTION))
    uniq = [np.unique(k, axis=0, return_index=True)[1] for k in keys]
    width = max(len(u) for u in uniq)
    out = np.empty((finals.shape[0], width, finals.shape[2]))
    for i, u in enumerate(uniq):
        idx = np.sort(u)
        out[i, : len(idx)] = finals[i, idx]
        out[i, len(idx):] = finals[i, idx[0]]
    return out, width


def mixture_information(means: np.ndarray, sigma: float, q: np.ndarray, *,
                        nodes: int = QUADRATURE_NODES) -> np.ndarray:
    """I(q) in nats of the channel a -> mu_a + sigma * eps, eps ~ N(0, I), for means (b, M, d) and input
    distributions q (b, M), by tensor-product Gauss-Hermite quadrature over eps (deterministic, and the value of
    one state never depends on the other states in the batch).

    I(q) = sum_a q_a E_eps[-ln sum_j q_j exp(-|delta_aj|^2 / 2 - eps.delta_aj)], delta_aj = (mu_a - mu_j) / sigma.

    The quadrature's nodes form a grid, eps = (x_i1, ..., x_id), so each term factors over the dimensions:
    exp(-eps.delta) = prod_k exp(-x_ik delta_k). The n**d node values of a pair (a, j) are products of d x n
    exponentials, and the sums over j are one matrix product per input: d x n + 1 exponentials per pair instead
    of n**d (17 instead of 256 at d = 4). Each factor is scaled by exp(-x_max |delta_k|), its largest value over
    the nodes, so no product overflows; the scale comes back in the log-sum-exp's shift.
    """
    b, m, d = means.shape
    per_dim = max(2, int(np.floor(nodes ** (1.0 / d) + 1e-9)))
    x, w = np.polynomial.hermite_e.hermegauss(per_dim)  # weight exp(-x^2 / 2)
    w = w / np.sqrt(2 * np.pi)
    weights = np.prod(np.meshgrid(*([w] * d), indexing="ij"), axis=0).ravel()  # (n**d,), sums to 1
    x_max = float(np.max(np.abs(x)))
    out = np.zeros(b)
    for i in range(b):
        # only inputs with q_j > 0 enter the mixture sum (the others add exact zeros), only those with
        # q_a > SUPPORT_MASS the outer sum
        cols = np.flatnonzero(q[i] > 0)
        rows = cols[q[i, cols] > SUPPORT_MASS]
        log_q = np.log(q[i, cols])
        per = max(1, QUADRATURE_BLOCK // (len(cols) * per_dim ** (d - 1)))  # inputs a per block
        for lo in range(0, len(rows), per):
            r = rows[lo: lo + per]
            delta = (means[i, r][:, None, :] - means[i, cols][None, :, :]) / sigma  # (A, J, d)
            size = np.abs(delta)
            shift = log_q - 0.5 * np.sum(delta * delta, axis=-1) + x_max * np.sum(size, axis=-1)  # (A, J)
            top = np.max(shift, axis=-1, keepdims=True)
            # (A, J, n**h) products over the first h = d // 2 dimensions (with the shift), (A, J, n**(d-h)) over
            # the others; the sum over j of their outer products is one batched matrix product
            halves = [np.exp(shift - top)[:, :, None], np.ones((len(r), len(cols), 1))]
            for k in range(d):
                factor = np.exp(-x * delta[:, :, k, None] - x_max * size[:, :, k, None])  # (A, J, n), <= 1
                half = halves[k >= d // 2]
                halves[k >= d // 2] = (half[:, :, :, None] * factor[:, :, None, :]).reshape(len(r), len(cols), -1)
            sums = np.matmul(np.swapaxes(halves[0], 1, 2), halves[1]).reshape(len(r), -1)  # (A, n**d)
            lse = top + np.log(sums)
            out[i] += float(np.sum(q[i, r] * -(lse @ weights)))
    return out


ROLLOUTS = {"tree": tree_finals, "enumerate": enumerated_finals}  # how end points are computed (same values)


def reference_landscape(scene: Scene, states: np.ndarray, *, levels: int | None = None,
                        chunk: int = 16, progress: bool = True, rollouts: str = "tree",
                        max_distinct: int | None = None) -> GridLandscape:
    """Compute the reference at raw states (n, d) (no cache; see :func:`grid_reference` for the cached grid).

    ``rollouts`` = ``tree`` (the prefix tree, default) or ``enumerate`` (one full rollout per sequence, the
    original method, kept as the baseline): both give the same end points, so the same landscape. The
    Blahut-Arimoto solve runs on blocks of ``chunk`` states (vectorised within a block).

    The alphabet is refused up front when its sequences would not fit (:func:`check_alphabet`). With
    ``max_distinct`` that check is replaced by one on each state's *distinct* end points, which is what
    Blahut-Arimoto holds once identical end points are merged: see :func:`refined_landscape`."""
    if rollouts not in ROLLOUTS:
        raise ValueError(f"rollouts must be one of {sorted(ROLLOUTS)}, got {rollouts!r}")
    levels = levels or default_levels(scene)
    check_quadrature(scene)
    if max_distinct is None:
        check_alphabet(scene, levels)  # before any rollout is allocated
    m = alphabets.sequence_count(scene, levels)
    if scene.spec.alphabet_hold != 1:  # the prefix tree forks every step; a held alphabet is enumerated
        rollouts = "enumerate"
    sigma = scene.spec.noise_std
    states = np.atleast_2d(states)
    n = len(states)
    value, lower, upper = (np.full(n, np.nan) for _ in range(3))
    start = time.perf_counter()
    bar = tqdm(total=n, desc=f"reference {scene.name} ({m} sequences/state)", unit="state",
               disable=not progress, leave=False)
    # many states per rollout call (the tree's levels batch well), then Blahut-Arimoto block by block
    per_call = max(chunk, (4096 // max(1, m // 64)) // chunk * chunk) if rollouts == "tree" else chunk
    for top in range(0, n, per_call):
        finals_all = scene.scaled(ROLLOUTS[rollouts](scene, states[top: top + per_call], levels))
        for lo in range(0, len(finals_all), chunk):
            finals = finals_all[lo: lo + chunk]
            # a state with any unstable rollout (NaN, see Scene.rollout) has no trustworthy channel: NaN
            ok = np.all(np.isfinite(finals), axis=(1, 2))
            if ok.any():
                means, width = distinct_means(finals[ok], sigma)
                if max_distinct is not None and width > max_distinct:
                    raise EmpbenchError(
                        f"reference levels {levels}: a state of {scene.name} reaches {width} distinct end points, "
                        f"over the {max_distinct} allowed; pass fewer levels")
                res = gaussian_mixture_capacity(means, sigma, tol=TOL, mc_samples=None)
                # I(q) at the upper bound's q (compact support: its quadrature is cheap; at the lower bound's
                # broader q_lower it cost 10x more), clipped into the bracket: where it falls below the maximised
                # lower bound, the value is that bound
                info = np.clip(mixture_information(means, sigma, res.q), res.lower, res.upper)
                idx = top + lo + np.flatnonzero(ok)
                value[idx], lower[idx], upper[idx] = info, res.lower, res.upper
            bar.update(len(finals))
    bar.close()
    return GridLandscape(value, lower, upper, levels, m, n * m * scene.horizon,
                              time.perf_counter() - start)


def refined_landscape(scene: Scene, states: np.ndarray, levels: int, *,
                      progress: bool = True) -> GridLandscape:
    """The reference at raw states with an alphabet too large to enumerate as a mixture (over
    :data:`MAX_ALPHABET` sequences), such as the tunnel's 3 levels (3^10 = 59,049 sequences): the prefix tree rolls
    every sequence out, identical end points are merged, and Blahut-Arimoto runs one state at a time on the
    distinct ones (at most 2,881 per state there). A state with over :data:`MAX_ALPHABET` distinct end points is
    refused. For checking how far the declared alphabet's landscape is from a finer one; not cached."""
    if scene.spec.alphabet_hold != 1:
        raise EmpbenchError(f"{scene.name} holds its actions for {scene.spec.alphabet_hold} steps: a refined "
                            "landscape needs the prefix tree, which forks every step")
    return reference_landscape(scene, states, levels=levels, chunk=1, progress=progress,
                               max_distinct=MAX_ALPHABET)


def _grid_key(scene: Scene, grid: Grid, levels: int) -> str:
    return make_key("reference", ALGORITHM, empbench.__version__, scene.content_hash,
                    [a.tolist() for a in grid.axes], levels, TOL, QUADRATURE_NODES, MERGE_FRACTION)


def grid_reference(scene: Scene, grid: Grid | None = None, *, levels: int | None = None,
                   progress: bool = True, use_cache: bool = True) -> GridLandscape:
    """The reference over a grid (NaN outside the grid's mask), cached on disk by
    scene content, channel, grid, alphabet, algorithm and empbench version."""
    grid = grid or scene.grid()
    levels = levels or default_levels(scene)
    key = _grid_key(scene, grid, levels)
    cache = ArrayCache("reference")
    if use_cache:
        hit = cache.get(key)
        if hit is not None:
            return GridLandscape(hit["value"], hit["lower"], hit["upper"], levels,
                                      int(hit["sequences"]), 0, float(hit["seconds"]), cached=True)
    mask = grid.mask.ravel()
    part = reference_landscape(scene, grid.points[mask], levels=levels, progress=progress)
    value, lower, upper = (np.full(mask.size, np.nan) for _ in range(3))
    value[mask], lower[mask], upper[mask] = part.value, part.lower, part.upper
    land = dataclasses.replace(part, value=value, lower=lower, upper=upper)
    cache.put(key, {"value": land.value, "lower": land.lower, "upper": land.upper,
                    "sequences": np.array(land.sequences), "seconds": np.array(land.seconds)},
              {"scene": scene.name, "levels": levels, "algorithm": ALGORITHM, "version": empbench.__version__})
    return land


REFINE_MAX_SEQUENCES = 4096


def refinement_report(scene: Scene, levels: int, *, progress: bool = True) -> str:
    """How much the landscape moves when the alphabet is refined from ``levels`` to ``levels + 1`` per action
    dimension, on a grid of about half the declared resolution (both landscapes computed fresh there)."""
    from scipy import stats

    finer = (levels + 1) ** scene.action_dim
    if finer > REFINE_MAX_SEQUENCES:
        return (f"  refinement: not computed ({levels + 1} levels give {finer} sequences per state, over the "
                f"{REFINE_MAX_SEQUENCES} this check allows)")
    coarse_shape = tuple(max(1, (n + 1) // 2) if n > 1 else 1 for n in scene.spec.grid_shape)
    grid = scene.grid(coarse_shape)
    pts = grid.points[grid.mask.ravel()]
    a = reference_landscape(scene, pts, levels=levels, progress=progress).value
    b = reference_landscape(scene, pts, levels=levels + 1, progress=progress).value
    rho = float(stats.spearmanr(a, b).statistic) if np.ptp(a) > 0 and np.ptp(b) > 0 else float("nan")
    return (f"  refinement {levels} -> {levels + 1} levels on a {'x'.join(map(str, coarse_shape))} grid: "
            f"max |change| {np.max(np.abs(b - a)):.3f} nats, mean change {np.mean(b - a):+.3f} nats, "
            f"Spearman {rho:.3f}")


class ReferenceEstimator:
    """The reference as an ordinary estimator (state observation, needs the simulator).

    Presets: ``default`` (scene default levels), ``coarse`` (2 levels), ``fine`` (default + 1 levels).
    ``landscape(grid)`` gives values with bounds (cached); ``evaluate`` works at arbitrary states.
    """

    def __init__(self, scene: Scene, *, preset: str = "default", seed: int = 0) -> None:
        # the reference is deterministic: ``seed`` is accepted for the common factory signature and unused
        self.scene = scene
        base = default_levels(scene)
        self.levels = {"default": base, "coarse": 2, "fine": base + 1}[preset]
        check_quadrature(scene)  # at build time, before an estimator under test is fitted
        check_alphabet(scene, self.levels)
        self.report: dict[str, float] = {"levels": self.levels}

    def fit(self, context: FitContext) -> None:
        """Nothing to learn: the reference reads the simulator."""

    def landscape(self, grid: Grid, *, progress: bool = True) -> GridLandscape:
        land = grid_reference(self.scene, grid, levels=self.levels, progress=progress)
        # the cost of the landscape is its rollouts, whether computed now or read back from the cache
        states = int(grid.mask.sum())
        self.report.update(sequences=land.sequences, reference_seconds=land.seconds, cached=float(land.cached),
                           eval_transitions=states * land.sequences * self.scene.horizon)
        return land

    def cost_estimate(self, grid: Grid) -> CostEstimate:
        """What :meth:`landscape` of ``grid`` will cost: nothing when it is cached, else the grid's states x the
        seconds of one state, measured now: on the state nearest the grid's centre, and where that took under
        :data:`ESTIMATE_QUICK` s, again on :data:`ESTIMATE_BATCH` states spread over the grid, computed together as
        the landscape computes them (one state alone pays the batch's fixed costs)."""
        states = int(grid.mask.sum())
        sequences = alphabets.sequence_count(self.scene, self.levels)
        if ArrayCache("reference").get(_grid_key(self.scene, grid, self.levels)) is not None:
            return CostEstimate(states, sequences, 0.0, cached=True)
        points = grid.points[grid.mask.ravel()]
        centre = points[np.argmin(np.linalg.norm(self.scene.normalise(points - points.mean(0)), axis=1))]
        start = time.perf_counter()
        reference_landscape(self.scene, centre[None], levels=self.levels, progress=False)
        per_state = time.perf_counter() - start
        if per_state < ESTIMATE_QUICK and states > ESTIMATE_BATCH:
            spread = points[np.linspace(0, len(points) - 1, ESTIMATE_BATCH).astype(int)]
            start = time.perf_counter()
            reference_landscape(self.scene, spread, levels=self.levels, progress=False)
            per_state = (time.perf_counter() - start) / ESTIMATE_BATCH
        return CostEstimate(states, sequences, per_state, cached=False)

    def refinement_report(self, *, progress: bool = True) -> str:
        """:func:`refinement_report` at this estimator's levels."""
        return refinement_report(self.scene, self.levels, progress=progress)

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        return reference_landscape(self.scene, batch.states, levels=self.levels, progress=False).value
