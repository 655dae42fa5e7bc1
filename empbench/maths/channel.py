"""Channel-capacity mathematics for empbench (everything in nats).

Three families of channels, all batched over leading dimensions with no Python loop over batch
elements:

* the Gaussian linear channel ``y = A x + n``, ``n ~ N(0, N I)``, ``E||x||^2 <= P``, solved in closed
  form by water-filling on the squared singular values of ``A`` (:func:`waterfill`,
  :func:`gaussian_capacity`);
* discrete memoryless channels, solved by Blahut-Arimoto with certified bounds at every iteration
  (:func:`blahut_arimoto`);
* the finite-alphabet Gaussian channel ``a -> mu_a + sigma * eps``, bracketed by the pairwise-distance
  bounds of Kolchinsky & Tracey (2017) and estimated by Monte Carlo with common random numbers
  (:func:`gaussian_mixture_capacity`).

All logarithms are natural; every capacity, bound and divergence returned here is in nats. Divide by
``ln 2`` for bits (display only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BlahutArimotoResult",
    "BracketSummary",
    "GaussianMixtureCapacity",
    "blahut_arimoto",
    "bracket_summary",
    "gaussian_capacity",
    "gaussian_mixture_capacity",
    "waterfill",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

#: Tolerance on ``sum_y p(y|x) = 1`` for transition matrices.
_ROW_SUM_TOL = 1e-6
#: Bytes allowed for the per-chunk ``M x M`` working set of :func:`gaussian_mixture_capacity`.
_MIXTURE_CHUNK_BYTES = 96 * 2**20
#: Bytes allowed for one ``(chunk, K, S, M)`` Monte Carlo array (a few such temporaries coexist).
_MC_CHUNK_BYTES = 24 * 2**20
#: Inputs whose (sorted) tail mass is below this are left out of the Monte Carlo outer sum.
_MC_TAIL_MASS = 1e-9
#: Support truncation of the mixture iterate: tail mass below this times ``tol`` is dropped.
_SUPPORT_TAIL = 1e-3
#: Iterations between support refreshes in :func:`gaussian_mixture_capacity`.
_SUPPORT_EVERY = 8
#: Largest step multiplier of the accelerated mixture update.
_MAX_STEP = 16.0
#: Mass threshold (relative to the largest) that seeds the active-set working set.
_ACTIVE_SET_TAU = 0.1
#: Most inputs an active-set seed keeps (the heaviest ones).
_ACTIVE_SET_MAX_START = 80
#: Rows with more seed candidates than this are left to the plain update for now.
_ACTIVE_SET_BROAD = 192
#: Rows whose active-set working set grows beyond this are left to the plain update. It also keeps
#: every stacked solve below 100 x 100: from there OpenBLAS threads each small LU, which on a busy
#: 2-core machine made a solve 100-1000x slower (measured: 2.5 ms at n = 99, 0.8-3.7 s at n = 100).
_ACTIVE_SET_MAX_WORK = 96
#: Passes (one input added or dropped per row each) of the active-set step.
_ACTIVE_SET_PASSES = 32
#: Ridge added to the active-set system (the kernel's diagonal is 1), for coincident means.
_ACTIVE_SET_RIDGE = 1e-8
#: Rounds of block principal pivoting at most, and the full exchanges allowed without progress.
_PIVOT_ROUNDS = 64
_PIVOT_BACKUP = 3
#: Passes of the monotone descent that finishes what pivoting could not.
_DESCENT_PASSES = 256
#: Exponentials below this are flushed to zero (no subnormal floats; see :func:`_exp_normal`).
_FLUSH = 1e-300
#: Kernel entries below this are dropped from the active-set linear systems.
_SOLVE_FLUSH = 1e-100
#: Below this, a matrix-vector mixture sum is recomputed with an exact log-sum-exp.
_UNDERFLOW_GUARD = 1e-250
#: First step size of the lower-bound ascent (:func:`_maximise_lower`), and its growth and shrink factors.
_LOWER_STEP0 = 4.0
_LOWER_GROW = 1.2
_LOWER_SHRINK = 0.5
#: Momentum (heavy ball, in log space) of the lower-bound ascent: measured on the pendulum's default grid it
#: cut the iterations from ~160 to ~85 at a slightly higher bound (plain mirror ascent crawls along the
#: ill-conditioned directions of ``I_lo``).
_LOWER_MOMENTUM = 0.9
#: Largest and smallest step sizes of the lower-bound ascent (below the smallest a row stops).
_LOWER_MAX_STEP = 1e4
_LOWER_MIN_STEP = 1e-8
#: Iterations over which the lower-bound ascent must gain ``lower_tol`` nats to go on.
_LOWER_WINDOW = 10
#: The lower-bound ascent drops inputs whose mass falls below this fraction of the largest one.
_LOWER_DROP = 1e-9
#: The ascent's working arrays are compacted once the support or the live rows fall to this fraction.
_LOWER_COMPACT = 0.8


# ----------------------------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------------------------


def _finite_array(value: ArrayLike, name: str) -> FloatArray:
    """Convert ``value`` to a float64 array, raising ValueError naming ``name`` if not finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric array ({exc})") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{name} contains NaN or inf; pass only finite values "
            f"(check for a diverged model or an uninitialised rollout)"
        )
    return arr


def _nonnegative(arr: FloatArray, name: str) -> None:
    if np.any(arr < 0):
        raise ValueError(f"{name} must be non-negative; got a minimum of {arr.min()!r}")


def _positive(arr: FloatArray, name: str) -> None:
    if np.any(arr <= 0):
        raise ValueError(f"{name} must be strictly positive; got a minimum of {arr.min()!r}")


def _exp_normal(x: FloatArray) -> FloatArray:
    """``exp(x)`` with results below ``_FLUSH`` set to 0, so no subnormal floats are produced.

    Subnormal arithmetic is ~100x slower on x86 (it made stacked solves and matrix products crawl);
    dropping values below 1e-300 changes no sum here by a representable amount.
    """
    out = np.exp(x)
    out[out < _FLUSH] = 0.0
    return out


def _logsumexp(x: FloatArray, axis: int) -> FloatArray:
    """``ln sum exp(x)`` along ``axis`` (drops the axis); ``x`` must have a finite maximum."""
    m = np.max(x, axis=axis, keepdims=True)
    out = np.log(np.sum(_exp_normal(x - m), axis=axis)) + np.squeeze(m, axis=axis)
    return np.asarray(out, dtype=np.float64)


# ----------------------------------------------------------------------------------------------
# Gaussian linear channel
# ----------------------------------------------------------------------------------------------


def waterfill(gains: ArrayLike, power: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Water-fill ``power`` over parallel Gaussian channels with gains ``g_i = sigma_i^2 / N``.

    Solves ``max sum_i 1/2 ln(1 + g_i p_i)`` subject to ``p_i >= 0`` and ``sum_i p_i = P`` in closed
    form: with the gains sorted in descending order, ``nu_m = (P + sum_{i<=m} 1/g_i) / m`` and the
    active set is the largest ``m`` with ``nu_m > 1/g_m`` (zero gains are never active); then
    ``p_i = max(0, nu - 1/g_i)``. ``gains`` has shape ``(..., n)`` (non-negative), ``power`` is
    broadcastable to ``(...)`` (non-negative). Returns ``(p, capacity)``: the allocation ``p`` of shape
    ``(..., n)`` in the original (unsorted) order, and ``capacity = 1/2 sum_i ln(1 + g_i p_i)`` of
    shape ``(...)`` in nats. ``P = 0`` or all gains zero give ``p = 0`` and capacity 0.
    """
    g = _finite_array(gains, "gains")
    if g.ndim == 0:
        raise ValueError("gains must have at least one dimension (..., n); got a scalar")
    _nonnegative(g, "gains")
    pw = _finite_array(power, "power")
    _nonnegative(pw, "power")
    batch = np.broadcast_shapes(g.shape[:-1], pw.shape)
    n = g.shape[-1]
    g = np.broadcast_to(g, (*batch, n))
    pw = np.broadcast_to(pw, batch)
    if n == 0:
        return np.zeros((*batch, 0)), np.zeros(batch)

    order = np.argsort(-g, axis=-1, kind="stable")
    gs = np.take_along_axis(g, order, axis=-1)
    pos = gs > 0
    inv = np.where(pos, 1.0 / np.where(pos, gs, 1.0), 0.0)
    m = np.arange(1, n + 1, dtype=np.float64)
    nu_m = (pw[..., None] + np.cumsum(inv, axis=-1)) / m
    valid = pos & (nu_m > inv)
    any_valid = np.any(valid, axis=-1)
    # index of the last valid m (the largest active set); 0 where none is valid
    last = n - 1 - np.argmax(valid[..., ::-1], axis=-1)
    nu = np.take_along_axis(nu_m, last[..., None], axis=-1)
    active = (np.arange(n) <= last[..., None]) & any_valid[..., None] & pos
    ps = np.where(active, np.maximum(nu - inv, 0.0), 0.0)

    p = np.empty_like(ps)
    np.put_along_axis(p, order, ps, axis=-1)
    capacity = 0.5 * np.sum(np.log1p(gs * ps), axis=-1)
    return p, np.asarray(capacity, dtype=np.float64)


def gaussian_capacity(
    A: ArrayLike,
    power: ArrayLike,
    noise: ArrayLike = 1.0,
    *,
    noise_cov: ArrayLike | None = None,
) -> FloatArray:
    """Capacity in nats of ``y = A x + n``, ``n ~ N(0, N I)``, ``E||x||^2 <= P``, for ``A`` (..., m, n).

    ``C = 1/2 sum_i ln(1 + sigma_i^2 p_i / N)`` with ``sigma_i^2`` the SQUARED singular values of
    ``A`` and ``p`` the water-filling allocation of ``P`` (:func:`waterfill` on gains
    ``sigma_i^2 / N``). ``noise`` is the noise VARIANCE ``N`` (> 0), not a standard deviation. The
    squared singular values are the eigenvalues (``np.linalg.eigvalsh``, clipped at 0) of the smaller
    Gram matrix, ``A^T A`` if ``m >= n`` else ``A A^T``. ``noise_cov`` (..., m, m), symmetric positive
    definite, gives coloured noise: ``A`` is whitened to ``L^{-1} A`` with ``S = L L^T`` (Cholesky)
    and unit noise; it cannot be combined with ``noise != 1``. ``power`` (>= 0), ``noise`` and
    ``noise_cov`` broadcast over the batch dimensions; the result has the broadcast batch shape.
    """
    a = _finite_array(A, "A")
    if a.ndim < 2:
        raise ValueError(f"A must have shape (..., m, n); got shape {a.shape}")
    pw = _finite_array(power, "power")
    _nonnegative(pw, "power")
    nz = _finite_array(noise, "noise")
    _positive(nz, "noise")

    if noise_cov is not None:
        if np.any(nz != 1.0):
            raise ValueError(
                "give either noise (an isotropic variance) or noise_cov (a full covariance), not both;"
                " fold a scalar variance into noise_cov"
            )
        s = _finite_array(noise_cov, "noise_cov")
        m_out = a.shape[-2]
        if s.ndim < 2 or s.shape[-2:] != (m_out, m_out):
            raise ValueError(
                f"noise_cov must have shape (..., {m_out}, {m_out}) to match A of shape {a.shape};"
                f" got {s.shape}"
            )
        st = np.swapaxes(s, -1, -2)
        scale = max(float(np.max(np.abs(s))), np.finfo(np.float64).tiny) if s.size else 1.0
        if np.any(np.abs(s - st) > 1e-8 * scale):
            raise ValueError("noise_cov must be symmetric; symmetrise it as (S + S^T) / 2")
        try:
            chol = np.linalg.cholesky(0.5 * (s + st))
        except np.linalg.LinAlgError as exc:
            raise ValueError(
                "noise_cov must be positive definite (Cholesky failed); add a small ridge to it"
            ) from exc
        batch_a = np.broadcast_shapes(a.shape[:-2], chol.shape[:-2])
        chol = np.broadcast_to(chol, (*batch_a, m_out, m_out))
        a = np.broadcast_to(a, (*batch_a, *a.shape[-2:]))
        a = np.linalg.solve(chol, a)

    rows, cols = a.shape[-2:]
    at = np.swapaxes(a, -1, -2)
    gram = at @ a if rows >= cols else a @ at
    if gram.shape[-1] == 0:
        sq = np.zeros(gram.shape[:-1])
    else:
        sq = np.clip(np.linalg.eigvalsh(gram), 0.0, None)
    gains = sq / nz[..., None]
    _, capacity = waterfill(gains, pw)
    return capacity


# ----------------------------------------------------------------------------------------------
# Blahut-Arimoto for discrete memoryless channels
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BlahutArimotoResult:
    """Result of :func:`blahut_arimoto`, all in nats.

    ``capacity`` (...,) is the midpoint ``(lower + upper) / 2`` of the final certified bounds
    ``lower = sum_a q(a) D_a <= C <= upper = max_a D_a`` with ``D_a = KL(p(.|a) || sum q p)``;
    ``q`` (..., X) is the final input distribution; ``iterations`` is the number of iterations run
    (bound evaluations, at least 1); ``converged`` (...,) says where ``upper - lower < tol``.
    """

    capacity: FloatArray
    lower: FloatArray
    upper: FloatArray
    q: FloatArray
    iterations: int
    converged: BoolArray


def _validate_transition(transition: ArrayLike) -> FloatArray:
    p = _finite_array(transition, "transition")
    if p.ndim < 2:
        raise ValueError(f"transition must have shape (..., X, Y); got shape {p.shape}")
    if p.shape[-2] == 0 or p.shape[-1] == 0:
        raise ValueError(f"transition needs at least one input and one output; got shape {p.shape}")
    if np.any(p < 0):
        raise ValueError(
            f"transition probabilities must be non-negative; got a minimum of {p.min()!r}"
        )
    sums = p.sum(axis=-1)
    if np.any(np.abs(sums - 1.0) > _ROW_SUM_TOL):
        worst = float(np.max(np.abs(sums - 1.0)))
        raise ValueError(
            "every row of transition (p(y|x) over the last axis) must sum to 1 within "
            f"{_ROW_SUM_TOL:g}; the worst row is off by {worst:.3g} — normalise the rows"
        )
    return p


def blahut_arimoto(
    transition: ArrayLike, *, tol: float = 1e-9, max_iter: int = 10_000
) -> BlahutArimotoResult:
    """Capacity in nats of discrete memoryless channels ``transition[..., x, y] = p(y|x)``.

    Blahut-Arimoto from the uniform input: ``q <- q exp(D) / Z`` with
    ``D_a = KL(p(.|a) || sum_a' q(a') p(.|a')) = sum_y p(y|a) ln(p(y|a) / r(y))`` (natural log,
    ``0 ln 0 = 0``). At every iteration ``sum_a q(a) D_a <= C <= max_a D_a``; a batch element stops
    (its ``q`` is frozen) once ``upper - lower < tol``, and the loop ends when all have stopped or
    after ``max_iter`` iterations. Rows must be non-negative and sum to 1 within 1e-6. Vectorised
    over the batch ``(...)``; see :class:`BlahutArimotoResult` for the outputs.
    """
    p = _validate_transition(transition)
    if not np.isfinite(tol) or tol <= 0:
        raise ValueError(f"tol must be a finite positive number; got {tol!r}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be at least 1; got {max_iter!r}")
    batch = p.shape[:-2]
    nx, ny = p.shape[-2:]
    flat = np.ascontiguousarray(p.reshape(-1, nx, ny))
    nb = flat.shape[0]

    safe = np.where(flat > 0, flat, 1.0)
    neg_entropy = np.sum(flat * np.log(safe), axis=-1)  # sum_y p ln p, (B, X)

    q_all = np.full((nb, nx), 1.0 / nx)
    lower_all = np.zeros(nb)
    upper_all = np.zeros(nb)
    conv_all = np.zeros(nb, dtype=bool)

    idx = np.arange(nb)
    work_p, work_h, q = flat, neg_entropy, q_all.copy()
    iterations = 0
    while idx.size and iterations < max_iter:
        iterations += 1
        r = (q[:, None, :] @ work_p)[:, 0, :]  # (b, Y)
        log_r = np.log(np.where(r > 0, r, 1.0))
        d = work_h - (work_p @ log_r[:, :, None])[:, :, 0]  # (b, X)
        d = np.maximum(d, 0.0)  # KL >= 0; removes rounding below zero
        lo = np.sum(q * d, axis=-1)
        up = np.max(d, axis=-1)
        done = (up - lo) < tol
        q_all[idx] = q
        lower_all[idx] = lo
        upper_all[idx] = up
        conv_all[idx] = done
        keep = ~done
        if not np.all(keep):
            idx, work_p, work_h = idx[keep], work_p[keep], work_h[keep]
            q, d = q[keep], d[keep]
        if idx.size == 0 or iterations >= max_iter:
            break
        q = q * _exp_normal(d - np.max(d, axis=-1, keepdims=True))
        q[q < _FLUSH] = 0.0  # an input this unlikely is out of the support for good
        q /= np.sum(q, axis=-1, keepdims=True)

    lower = np.minimum(lower_all, upper_all)
    return BlahutArimotoResult(
        capacity=(0.5 * (lower + upper_all)).reshape(batch),
        lower=lower.reshape(batch),
        upper=upper_all.reshape(batch),
        q=q_all.reshape(*batch, nx),
        iterations=iterations,
        converged=conv_all.reshape(batch),
    )


# ----------------------------------------------------------------------------------------------
# finite-alphabet Gaussian channel (Gaussian mixture outputs)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GaussianMixtureCapacity:
    """Result of :func:`gaussian_mixture_capacity`, all in nats.

    ``lower`` (...,) is the best certified lower bound ``I_lo(q)`` and ``upper`` (...,) the best
    certified upper bound ``max_a U_a(q)`` on the capacity over every distribution ``q`` evaluated:
    the Blahut-Arimoto-style iterates of the upper bound and, unless ``maximise_lower=False``, the
    distribution ``q_lower`` (..., M) found by maximising ``I_lo`` itself, so that
    ``lower = max(I_lo(q_lower), max_t I_lo(q_t))`` (in practice ``I_lo(q_lower)``). ``q`` (..., M) is
    the final iterate of the upper bound's optimisation; ``value`` (...,) is a Monte Carlo estimate of
    ``I(q)`` at that ``q``, clipped into ``[lower, upper]``. ``iterations`` is the number of
    iterations run (the most over the batch) and ``converged`` (...,) says where the final ``q`` has
    ``max_a U_a - sum_a q_a U_a < tol``. ``lower_iterations`` counts the iterations of the lower
    bound's ascent (the most over the batch; 0 without it). ``width = upper - lower`` (nats).
    """

    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    q: FloatArray
    iterations: int
    converged: BoolArray
    q_lower: FloatArray
    lower_iterations: int = 0

    @property
    def width(self) -> FloatArray:
        """The certified bracket's width ``upper - lower`` in nats, shape (...,)."""
        return np.asarray(self.upper - self.lower, dtype=np.float64)


def _squared_distances(mu: FloatArray) -> FloatArray:
    """``D_ij = ||mu_i - mu_j||^2`` for ``mu`` (b, M, d) -> (b, M, M); exact zeros on coincidences."""
    b, m, d = mu.shape
    if d <= 16:
        out = np.zeros((b, m, m))
        for k in range(d):  # loop over coordinates, not batch elements
            col = mu[:, :, k]
            diff = col[:, :, None] - col[:, None, :]
            out += diff * diff
        return out
    sq = np.sum(mu * mu, axis=-1)
    gram: FloatArray = mu @ np.swapaxes(mu, -1, -2)
    big: FloatArray = sq[:, :, None] + sq[:, None, :] - 2.0 * gram
    np.maximum(big, 0.0, out=big)
    i = np.arange(m)
    big[:, i, i] = 0.0
    return big


def _support(logq: FloatArray, tail_mass: float) -> tuple[IntArray, BoolArray]:
    """Top inputs of each row of ``logq`` (b, M) whose left-out tail mass is below ``tail_mass``.

    Returns ``(sel, mask)``: ``sel`` (b, S) indices sorted by decreasing mass, padded to the largest
    support in the chunk, and ``mask`` (b, S) true on each row's own support.
    """
    logq.shape[-1]
    order = np.argsort(-logq, axis=-1, kind="stable")
    q_sorted = _exp_normal(np.take_along_axis(logq, order, axis=-1) - np.max(logq, -1, keepdims=True))
    q_sorted /= np.sum(q_sorted, axis=-1, keepdims=True)
    tail = 1.0 - np.cumsum(q_sorted, axis=-1)
    n_keep = 1 + np.sum(tail[:, :-1] > tail_mass, axis=-1)
    size = int(n_keep.max()) if n_keep.size else 1
    return order[:, :size], np.arange(size) < n_keep[:, None]


def _mixture_eval(
    qs: FloatArray,
    sel: IntArray,
    k2_rows: FloatArray,
    k8_sub: FloatArray,
    dist: FloatArray,
    inv2s2: float,
    which: IntArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bounds at a distribution supported on ``sel`` (b, S) with masses ``qs`` (b, S).

    ``k2_rows`` (b, S, M) holds ``exp(-D_ja / (2 s^2))`` for ``j`` in ``sel`` and ``k8_sub`` (b, S, S)
    ``exp(-D_ij / (8 s^2))`` on ``sel x sel``; row ``i`` belongs to ``dist[which[i]]`` (``which``
    defaults to all rows in order). Returns ``(U, max_a U_a - sum q U, I_lo)``.
    """
    tiny = np.finfo(np.float64).tiny
    s2 = (qs[:, None, :] @ k2_rows)[:, 0, :]  # (b, M): sum_j q_j exp(-D_aj / (2 s^2))
    u = -np.log(np.maximum(s2, tiny))
    low = s2 < _UNDERFLOW_GUARD
    if np.any(low):  # exact log-sum-exp for the mixture sums that underflowed
        rows, cols = np.nonzero(low)
        with np.errstate(divide="ignore"):
            log_qs = np.log(qs[rows])
        d_rows = rows if which is None else which[rows]
        d_rc = np.take_along_axis(dist[d_rows, cols], sel[rows], axis=-1)
        u[rows, cols] = -_logsumexp(log_qs - d_rc * inv2s2, axis=-1)
    s8 = (qs[:, None, :] @ k8_sub)[:, 0, :]  # (b, S)
    i_lo = -np.sum(qs * np.log(np.maximum(s8, tiny)), axis=-1)
    gap = np.max(u, axis=-1) - np.sum(qs * np.take_along_axis(u, sel, axis=-1), axis=-1)
    return u, gap, i_lo


def _active_set_seed(logq: FloatArray, tau: float) -> tuple[BoolArray, FloatArray, BoolArray]:
    """Active-set seed: working set ``q_a >= tau max q`` and its start ``p = q / max q`` (b, M).

    The working set keeps at most the ``_ACTIVE_SET_MAX_START`` heaviest inputs; the third output
    flags rows with more than ``_ACTIVE_SET_BROAD`` candidates (a broad support, left to the update).
    """
    top = np.max(logq, axis=-1, keepdims=True)
    work = logq >= top + np.log(tau)
    count = work.sum(axis=-1)
    order = np.argsort(-logq, axis=-1, kind="stable")
    cut = np.zeros(logq.shape, dtype=bool)  # keep only the _ACTIVE_SET_MAX_START heaviest
    np.put_along_axis(cut, order[:, :_ACTIVE_SET_MAX_START], True, axis=-1)
    work &= cut
    p = np.where(work, _exp_normal(logq - top), 0.0)
    return work, p, count > _ACTIVE_SET_BROAD


def _active_set_step(
    k2: FloatArray, which: IntArray, work: BoolArray, p: FloatArray, tol: float
) -> tuple[BoolArray, FloatArray, BoolArray, BoolArray]:
    """Up to ``_ACTIVE_SET_PASSES`` passes of a primal active-set method for the mixture fixed point.

    At a fixed point of the update, ``U_a(q) = c`` on the support and ``U_a(q) <= c`` elsewhere; with
    ``K = exp(-D / (2 s^2))`` (positive semi-definite) and ``p = e^c q`` this is the convex problem
    ``min_p 1/2 p^T K p - 1^T p`` subject to ``p >= 0``, whose solution on a working set ``W`` solves
    ``K_WW p = 1`` (a ridge of ``_ACTIVE_SET_RIDGE`` handles coincident means). Each pass either steps
    from ``p`` towards the working-set solution and drops the blocking inputs, or adds the outside
    input with the largest ``U_a - c > tol / 10``. The state ``work`` and ``p`` (b, M) belongs to the
    kernels ``k2[which]``; it is returned updated, with ``optimal`` (b,) (no step or addition left)
    and ``overflow`` (b,) (the working set outgrew ``_ACTIVE_SET_MAX_WORK``; such rows stop). ``p``
    stays non-negative throughout, so ``p / sum p`` is a genuine distribution whatever happens.
    """
    nb, m = p.shape
    tiny = np.finfo(np.float64).tiny
    work, p = work.copy(), p.copy()
    optimal = np.zeros(nb, dtype=bool)
    overflow = np.zeros(nb, dtype=bool)
    rows = np.arange(nb)  # rows still changing
    for _ in range(_ACTIVE_SET_PASSES):
        if rows.size == 0:
            break
        # compact each row's working set (plus one free slot) into the first columns
        r_work = work[rows]
        width = min(m, int(r_work.sum(axis=-1).max()) + 1)
        sel = np.argsort(~r_work, axis=-1, kind="stable")[:, :width]
        r_mask = np.take_along_axis(r_work, sel, axis=-1)
        r_p = np.take_along_axis(p[rows], sel, axis=-1)
        r_k2 = k2[which[rows][:, None], sel]  # (r, L, M)
        kss = np.take_along_axis(r_k2, sel[:, None, :], axis=2)
        # entries below _SOLVE_FLUSH are dropped: they change p by ~cond * 1e-100, and their products
        # would otherwise create subnormals inside the LU factorisation
        system = np.where(r_mask[:, :, None] & r_mask[:, None, :] & (kss > _SOLVE_FLUSH), kss, 0.0)
        diag = np.arange(width)
        system[:, diag, diag] = np.where(r_mask, 1.0 + _ACTIVE_SET_RIDGE, 1.0)
        try:
            p_star = np.linalg.solve(system, r_mask.astype(np.float64)[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            break
        neg = r_mask & ~(p_star > 0)
        has_neg = np.any(neg, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(neg, r_p / (r_p - p_star), np.inf)
        alpha = np.clip(np.min(ratio, axis=-1), 0.0, 1.0)
        stepped = np.maximum(r_p + alpha[:, None] * (p_star - r_p), 0.0)
        block = neg & (ratio <= alpha[:, None] * (1 + 1e-12))
        new_p = np.where(r_mask, np.where(has_neg[:, None], np.where(block, 0.0, stepped), p_star), 0.0)
        new_mask = r_mask & (new_p > 0)
        empty = ~np.any(new_mask, axis=-1)  # never empty: keep the first input at unit mass
        new_mask[empty, 0] = True
        new_p[empty, 0] = 1.0
        # rows at their working-set optimum: add the worst violator, if any
        total = np.sum(new_p, axis=-1, keepdims=True)
        u = -np.log(np.maximum(((new_p / total)[:, None, :] @ r_k2)[:, 0, :], tiny))
        c = np.sum(new_p / total * np.take_along_axis(u, sel, axis=-1), axis=-1)
        inside = np.zeros((rows.size, m), dtype=bool)
        np.put_along_axis(inside, sel, new_mask, axis=-1)
        viol = np.where(inside, -np.inf, u - c[:, None])
        best = np.argmax(viol, axis=-1)
        add = ~has_neg & (np.take_along_axis(viol, best[:, None], axis=-1)[:, 0] > 0.1 * tol)
        p_rows = np.zeros((rows.size, m))
        np.put_along_axis(p_rows, sel, new_p, axis=-1)
        inside[add, best[add]] = True
        work[rows], p[rows] = inside, p_rows
        changing = has_neg | add
        optimal[rows[~changing]] = True
        too_big = inside.sum(axis=-1) > _ACTIVE_SET_MAX_WORK
        overflow[rows[too_big]] = True
        rows = rows[changing & ~too_big]
    return work, p, optimal, overflow


def _kernel_system(k: FloatArray, f: IntArray) -> FloatArray:
    """``K_FF`` with the ridge ``_ACTIVE_SET_RIDGE`` on its diagonal, for the inputs ``f`` of the kernel ``k`` (M, M).

    Entries below ``_SOLVE_FLUSH`` are dropped, as in :func:`_active_set_step`: they change ``p`` by
    ~cond * 1e-100, and their products would otherwise create subnormals inside the LU factorisation.
    """
    system = k[np.ix_(f, f)]
    system[system < _SOLVE_FLUSH] = 0.0
    system[np.diag_indices_from(system)] = 1.0 + _ACTIVE_SET_RIDGE
    return system


def _pivot_row(k: FloatArray, free: BoolArray, tol: float) -> tuple[FloatArray, bool]:
    """Block principal pivoting on one kernel ``k`` (M, M) from the support guess ``free`` (M,); returns
    ``(p, solved)`` with ``p`` unclipped (see :func:`_pivot_fixed_point`)."""
    m = k.shape[0]
    free = free.copy()
    best, backup = m + 1, _PIVOT_BACKUP
    p = np.zeros(m)
    for _ in range(_PIVOT_ROUNDS):
        f = np.flatnonzero(free)
        p = np.zeros(m)
        p[f] = np.linalg.solve(_kernel_system(k, f), np.ones(f.size))
        bad = np.where(free, p < 0, k @ p - 1.0 < -0.1 * tol)
        n_bad = int(np.count_nonzero(bad))
        if n_bad == 0:
            return p, True
        if n_bad < best or backup > 0:  # exchange every infeasible index
            backup = _PIVOT_BACKUP if n_bad < best else backup - 1
            best = min(best, n_bad)
            free ^= bad
        else:  # Murty's rule: only the last one
            free[np.flatnonzero(bad)[-1]] ^= True
    return p, False


def _descend_row(k: FloatArray, free: BoolArray, tol: float) -> FloatArray:
    """The primal active-set method of :func:`_active_set_step` on one kernel ``k`` (M, M), but adding
    every violator (``w_i < -tol / 10``) at once, from ``p = 0`` on the working set ``free`` (M,).

    Each pass steps from ``p`` towards the working-set solution as far as ``p >= 0`` allows and drops
    the blocking inputs, so ``1/2 p^T K p - 1^T p`` never rises and the method cannot cycle the way
    pivoting can on an ill-conditioned ``K``; it takes more (and smaller) solves. At most
    ``_DESCENT_PASSES`` passes; returns ``p`` >= 0.
    """
    m = k.shape[0]
    work = free.copy()
    p = np.zeros(m)
    for _ in range(_DESCENT_PASSES):
        f = np.flatnonzero(work)
        target = np.zeros(m)
        target[f] = np.linalg.solve(_kernel_system(k, f), np.ones(f.size))
        neg = work & ~(target > 0)
        if neg.any():  # step to the first input that reaches 0, and drop it
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(neg, p / (p - target), np.inf)
            alpha = float(np.clip(np.min(ratio), 0.0, 1.0))
            p = np.maximum(p + alpha * (target - p), 0.0)
            block = neg & (ratio <= alpha * (1 + 1e-12))
            p[block] = 0.0
            work &= ~block
            continue
        p = target
        add = ~work & (k @ p - 1.0 < -0.1 * tol)
        if not add.any():
            break
        work |= add
    return p


def _pivot_fixed_point(k2: FloatArray, which: IntArray, free: BoolArray, tol: float) -> FloatArray:
    """The exact fixed point of the mixture update for the rows of a broad support, which the active-set
    step (one input added per pass) would take hundreds of passes to reach.

    As in :func:`_active_set_step`, the fixed point solves the linear complementarity problem
    ``w = K p - 1``, ``p >= 0``, ``w >= 0``, ``p.w = 0`` (``K`` = the kernels ``k2[which]`` with a ridge
    of ``_ACTIVE_SET_RIDGE``, ``p = e^c q``). Block principal pivoting (Judice & Pires 1994; Kim & Park
    2011 use it for non-negative least squares, :func:`_pivot_row`) starts from the support guess
    ``free`` (r, M), solves ``K_FF p_F = 1`` and exchanges every infeasible index at once: ``p_i < 0``
    inside ``F``, ``w_i < -tol / 10`` outside it (there ``U_i - c = -ln(1 + w_i)``). A round that does
    not lower the number of infeasible indices spends one of ``_PIVOT_BACKUP`` further full exchanges;
    with none left only the last infeasible index is exchanged (Murty's rule), for at most
    ``_PIVOT_ROUNDS`` rounds. Where that does not finish (an ill-conditioned ``K`` can make it cycle), a
    monotone descent takes over from the same guess (:func:`_descend_row`). On 20 reset states of a
    drafted Reacher-v5 with 1,024 sequences (supports of 200-530 inputs) pivoting finished 18 times in
    9-32 rounds (0.1-0.2 s); the descent finished the other two in 60-88 passes (about 0.5 s).

    Returns ``p`` (r, M) clipped at 0, so that ``p / sum p`` is a genuine distribution however a row
    ended. Nothing here certifies anything: the caller evaluates the bounds at ``p / sum p``.
    """
    p = np.zeros(free.shape)
    for row in range(free.shape[0]):  # one system per row: supports this broad differ in size
        k = k2[which[row]]
        try:
            p_row, solved = _pivot_row(k, free[row], tol)
            if not solved:
                p_row = _descend_row(k, free[row], tol)
        except np.linalg.LinAlgError:
            continue
        p[row] = np.maximum(p_row, 0.0)
    return p


def _mixture_bounds(
    dist: FloatArray, inv2s2: float, tol: float, max_iter: int
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, int]:
    """Optimise ``q`` on one chunk of squared-distance matrices ``dist`` (b, M, M).

    The update is ``ln q <- ln q + lam U(q~) - ln Z`` from the uniform ``q``. Three things keep it fast
    while every reported bound stays exact for a genuine distribution:

    * ``q~``, the iterate all bounds are computed at, drops a sorted tail of mass below
      ``_SUPPORT_TAIL * tol`` (re-chosen every ``_SUPPORT_EVERY`` iterations) and is renormalised,
      so the mixture sums cost ``O(M |supp q~|)``;
    * ``lam`` (per element, in ``[1, _MAX_STEP]``) grows by 1.2 while the gap falls and halves when it
      rises; ``lam = 1`` is the plain update and the fixed points are the same;
    * every ``_SUPPORT_EVERY`` iterations a few passes of :func:`_active_set_step` (seeded from the
      current ``q``, its state kept between attempts) propose the exact fixed point, which becomes
      the answer if its gap is below ``tol``; its bounds count towards ``lower``/``upper`` anyway.
      A row whose support is too broad for that (a seed over ``_ACTIVE_SET_BROAD`` inputs, or a
      working set over ``_ACTIVE_SET_MAX_WORK``) gets one attempt of :func:`_pivot_fixed_point` instead,
      seeded the same way, whose answer is taken on the same terms.

    Returns ``(q, lower, upper, converged, iterations)``.
    """
    nb, m, _ = dist.shape
    tail_mass = _SUPPORT_TAIL * tol
    q_all = np.full((nb, m), 1.0 / m)
    lower_all = np.full(nb, -np.inf)
    upper_all = np.full(nb, np.inf)
    conv_all = np.zeros(nb, dtype=bool)

    # working rows: compacted (copied down to the rows still iterating) when a quarter has stopped.
    # Kernels below 1e-300 are flushed to 0 (no subnormals): U only grows (still an upper bound)
    # and I_lo moves by less than M * 1e-300.
    idx = np.arange(nb)  # batch element of each working row
    live = np.ones(nb, dtype=bool)
    w_dist = dist
    w_k2 = _exp_normal(dist * -inv2s2)  # exp(-D / (2 s^2)), for U
    w_k8 = _exp_normal(dist * (-0.25 * inv2s2))  # exp(-D / (8 s^2)), for I_lo
    logq = np.full((nb, m), -np.log(m))
    lam = np.ones(nb)
    prev_gap = np.full(nb, np.inf)
    w_lower, w_upper = lower_all.copy(), upper_all.copy()
    sel: IntArray = np.broadcast_to(np.arange(m), (nb, m))
    mask = np.ones((nb, m), dtype=bool)
    k2_s, k8_s = w_k2, w_k8
    as_work = np.zeros((nb, m), dtype=bool)  # active-set state, kept between attempts
    as_p = np.zeros((nb, m))
    as_seeded = np.zeros(nb, dtype=bool)
    as_off = np.zeros(nb, dtype=bool)  # support outgrew the active-set limit: update only
    pivoted = np.zeros(nb, dtype=bool)  # block pivoting tried (once per row)
    iterations = 0

    def finish(rows: IntArray, sel_: IntArray, q_: FloatArray) -> None:
        """Record the final distributions ``q_`` (on ``sel_``) of the working ``rows``."""
        q_full = np.zeros((rows.size, m))
        np.put_along_axis(q_full, sel_, q_, axis=-1)
        q_all[idx[rows]] = q_full

    def certify(rows: IntArray, p_rows: FloatArray) -> BoolArray:
        """Evaluate the proposed distributions ``p_rows`` of the working ``rows`` on their supports, tighten
        the rows' bounds with them and finish the rows whose gap is below ``tol``; returns which those are."""
        pos = p_rows > 0
        c_sel = np.argsort(~pos, axis=-1, kind="stable")[:, : int(pos.sum(axis=-1).max())]
        c_q = np.take_along_axis(p_rows, c_sel, axis=-1)
        c_q /= np.sum(c_q, axis=-1, keepdims=True)
        c_k2 = w_k2[rows[:, None], c_sel]
        c_k8 = np.take_along_axis(w_k8[rows[:, None], c_sel], c_sel[:, None, :], axis=2)
        c_u, c_gap, c_lo = _mixture_eval(c_q, c_sel, c_k2, c_k8, w_dist, inv2s2, rows)
        w_lower[rows] = np.maximum(w_lower[rows], c_lo)
        w_upper[rows] = np.minimum(w_upper[rows], np.max(c_u, axis=-1))
        ok = c_gap < tol
        if np.any(ok):
            finish(rows[ok], c_sel[ok], c_q[ok])
            done[rows[ok]] = True
        return ok

    while True:
        refresh = iterations % _SUPPORT_EVERY == 0
        if refresh:
            sel, mask = _support(logq, tail_mass)
            if sel.shape[1] == m:  # dense: use the kernels in place, in natural order
                sel = np.broadcast_to(np.arange(m), logq.shape)
                mask = np.ones(logq.shape, dtype=bool)
                k2_s, k8_s = w_k2, w_k8
            else:  # the kernels are symmetric: gather contiguous rows, not columns
                rows_b = np.arange(sel.shape[0])[:, None]
                k2_s = w_k2[rows_b, sel]  # (b, S, M)
                k8_s = np.take_along_axis(w_k8[rows_b, sel], sel[:, None, :], axis=2)  # (b, S, S)
        iterations += 1
        lq_s = np.where(mask, np.take_along_axis(logq, sel, axis=-1), -np.inf)
        qs = _exp_normal(lq_s - np.max(lq_s, axis=-1, keepdims=True))
        qs /= np.sum(qs, axis=-1, keepdims=True)
        u, gap, i_lo = _mixture_eval(qs, sel, k2_s, k8_s, w_dist, inv2s2)
        w_lower = np.where(live, np.maximum(w_lower, i_lo), w_lower)
        w_upper = np.where(live, np.minimum(w_upper, np.max(u, axis=-1)), w_upper)
        done = live & (gap < tol)
        if np.any(done):
            rows = np.nonzero(done)[0]
            finish(rows, sel[rows], qs[rows])

        todo = np.nonzero(live & ~done & ~as_off)[0]
        wide = np.zeros(0, dtype=np.intp)  # rows for block pivoting: broad seeds, overflowed working sets
        if refresh and iterations > 1 and todo.size:  # an active-set attempt
            seed = todo[~as_seeded[todo]]
            if seed.size:
                as_work[seed], as_p[seed], broad = _active_set_seed(logq[seed], _ACTIVE_SET_TAU)
                as_seeded[seed] = ~broad  # a broad seed is left to the update, re-seeded next time
                wide = seed[broad]
                todo = todo[as_seeded[todo]]
        if refresh and iterations > 1 and todo.size:
            work_t, p_t, opt_t, over_t = _active_set_step(w_k2, todo, as_work[todo], as_p[todo], tol)
            as_work[todo], as_p[todo] = work_t, p_t
            as_off[todo[over_t]] = True
            wide = np.concatenate([wide, todo[over_t]])
            ok = certify(todo, p_t)
            as_seeded[todo[opt_t & ~ok]] = False  # stuck at a wrong optimum: re-seed next time
        wide = wide[~pivoted[wide] & ~done[wide]]
        if wide.size:  # once per row, from the support the update has found so far
            pivoted[wide] = as_off[wide] = True  # then the update alone, if pivoting fell short
            top = np.max(logq[wide], axis=-1, keepdims=True)
            p_t = _pivot_fixed_point(w_k2, wide, logq[wide] >= top + np.log(_ACTIVE_SET_TAU), tol)
            ok_rows = np.any(p_t > 0, axis=-1)
            wide, p_t = wide[ok_rows], p_t[ok_rows]
        if wide.size:
            certify(wide, p_t)

        stop = live if iterations >= max_iter else done
        late = np.nonzero(stop & ~done)[0]
        if late.size:
            finish(late, sel[late], qs[late])
        lower_all[idx[stop]] = w_lower[stop]
        upper_all[idx[stop]] = w_upper[stop]
        conv_all[idx[done]] = True
        live &= ~stop
        n_live = int(np.count_nonzero(live))
        if n_live == 0:
            break
        lam = np.where(gap < prev_gap, np.minimum(lam * 1.2, _MAX_STEP), np.maximum(lam * 0.5, 1.0))
        prev_gap = gap
        step = logq + lam[:, None] * u
        step -= _logsumexp(step, axis=-1)[:, None]
        logq = np.where(live[:, None], step, logq)
        if n_live <= 0.75 * live.size:  # compact the working rows
            keep = live
            idx, w_k2, w_k8, w_dist = idx[keep], w_k2[keep], w_k8[keep], w_dist[keep]
            logq, lam, prev_gap = logq[keep], lam[keep], prev_gap[keep]
            w_lower, w_upper = w_lower[keep], w_upper[keep]
            sel, mask, k2_s, k8_s = sel[keep], mask[keep], k2_s[keep], k8_s[keep]
            as_work, as_p = as_work[keep], as_p[keep]
            as_seeded, as_off, pivoted = as_seeded[keep], as_off[keep], pivoted[keep]
            live = np.ones(n_live, dtype=bool)
    return q_all, lower_all, upper_all, conv_all, iterations


def _kt_lower_terms(qs: FloatArray, k8_sub: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(I_lo(q), s)`` per row of ``qs`` (b, S): ``s_i = sum_j q_j K_ij`` and, in nats,
    ``I_lo(q) = -sum_i q_i ln s_i`` with ``K_ij = exp(-D_ij / (8 sigma^2))`` given on the support as
    ``k8_sub`` (b, S, S) (flushed below 1e-300). Zero masses contribute 0; each ``s_i`` holds its own
    term ``q_i K_ii = q_i``, so ``s_i`` is floored at ``q_i`` against rounding (which can only lower the
    bound) and is positive wherever ``q_i > 0``.
    """
    tiny = np.finfo(np.float64).tiny
    s8 = np.maximum((qs[:, None, :] @ k8_sub)[:, 0, :], qs)
    terms = np.where(qs > 0, qs * np.log(np.maximum(s8, tiny)), 0.0)
    return np.asarray(-np.sum(terms, axis=-1), dtype=np.float64), s8


def _normalised(logq: FloatArray, mask: BoolArray) -> FloatArray:
    """``exp(logq)`` where ``mask`` (0 elsewhere), each row renormalised to sum 1; ``logq`` (b, S)."""
    lq = np.where(mask, logq, -np.inf)
    q = _exp_normal(lq - np.max(lq, axis=-1, keepdims=True))
    q /= np.sum(q, axis=-1, keepdims=True)
    return q


def _maximise_lower(
    dist: FloatArray, inv8s2: float, gain_tol: float, max_iter: int
) -> tuple[FloatArray, FloatArray, int]:
    """Maximise the Kolchinsky-Tracey lower bound ``I_lo(q)`` over ``q`` for one chunk ``dist`` (b, M, M).

    ``I_lo(q) = -sum_i q_i ln sum_j q_j K_ij`` in nats, with ``K_ij = exp(-D_ij inv8s2)`` and
    ``inv8s2 = 1 / (8 sigma^2)``: ``D_ij / (8 sigma^2)`` is the Bhattacharyya distance between two
    Gaussians of common covariance ``sigma^2 I``, the Chernoff alpha-divergence
    ``alpha (1 - alpha) D_ij / (2 sigma^2)`` at its largest (``alpha = 1/2``), so this is the tightest
    lower bound of the pairwise family here. Its gradient is ``g_k = -ln s_k - sum_i K_ik q_i / s_i``,
    ``s = K q``. From the uniform ``q``, each iteration proposes the exponentiated-gradient (mirror
    ascent) step with heavy-ball momentum, ``v <- (g - max g) + _LOWER_MOMENTUM v`` and
    ``ln q <- ln q + eta v - ln Z``, and keeps it only if ``I_lo`` does not fall; ``eta`` grows by
    ``_LOWER_GROW`` after a kept step and shrinks by ``_LOWER_SHRINK`` after a refused one, which also
    resets ``v`` to 0. ``I_lo`` is not concave in ``q``, so this finds a local maximum, which costs
    tightness only: every distribution gives a certified lower bound on the capacity.

    The support only shrinks: every ``_SUPPORT_EVERY`` iterations the inputs with less than
    ``_LOWER_DROP`` times the largest mass are dropped and the rest renormalised (a genuine
    distribution, whose bound is evaluated afresh), so an iteration costs ``O(S^2)`` on a support of
    ``S`` inputs, and the bound returned for the final ``q`` is recomputed from ``dist`` on exactly
    its support. A row stops when
    ``I_lo`` gained less than ``gain_tol`` nats over the last ``_LOWER_WINDOW`` iterations, when
    ``eta`` falls below ``_LOWER_MIN_STEP``, or after ``max_iter`` iterations.

    Returns ``(q, lower, iterations)``: ``q`` (b, M), the final distributions (zero off their
    support); ``lower`` (b,), ``I_lo(q)`` in nats evaluated at exactly that ``q``; and the number of
    iterations run (the most over the chunk).
    """
    nb, m, _ = dist.shape
    q_all = np.full((nb, m), 1.0 / m)
    lower_all = np.zeros(nb)
    if m == 1 or nb == 0:
        return q_all, lower_all, 0
    tiny = np.finfo(np.float64).tiny
    idx = np.arange(nb)  # batch element of each working row
    live = np.ones(nb, dtype=bool)
    sel: IntArray = np.broadcast_to(np.arange(m), (nb, m))  # each row's support, padded
    mask = np.ones((nb, m), dtype=bool)
    k_sub = _exp_normal(dist * -inv8s2)  # (b, S, S) on the support
    logq = np.full((nb, m), -np.log(m))  # on the support, -inf off each row's mask
    vel = np.zeros((nb, m))  # the momentum, 0 off each row's mask
    eta = np.full(nb, _LOWER_STEP0)
    qs = _normalised(logq, mask)
    f, s = _kt_lower_terms(qs, k_sub)
    mark = np.full(nb, -np.inf)  # I_lo at the start of the current window
    iterations = 0
    while True:
        iterations += 1
        r = np.where(qs > 0, qs / np.maximum(s, tiny), 0.0)
        g = np.where(mask, -np.log(np.maximum(s, tiny)) - (r[:, None, :] @ k_sub)[:, 0, :], -np.inf)
        v_c = np.where(mask, g - np.max(g, axis=-1, keepdims=True) + _LOWER_MOMENTUM * vel, 0.0)
        q_c = _normalised(logq + eta[:, None] * v_c, mask)
        f_c, s_c = _kt_lower_terms(q_c, k_sub)
        ok = f_c >= f
        logq = np.where(ok[:, None] & mask, np.log(np.maximum(q_c, tiny)), logq)
        vel = np.where(ok[:, None], v_c, 0.0)
        qs = np.where(ok[:, None], q_c, qs)
        s = np.where(ok[:, None], s_c, s)
        f = np.where(ok, f_c, f)
        eta = np.where(ok, np.minimum(eta * _LOWER_GROW, _LOWER_MAX_STEP), eta * _LOWER_SHRINK)
        stop = (eta < _LOWER_MIN_STEP) | (iterations >= max_iter)
        if iterations % _LOWER_WINDOW == 0:
            stop |= f - mark < gain_tol
            mark = f.copy()
        stop &= live
        if np.any(stop):
            rows = np.nonzero(stop)[0]
            q_full = np.zeros((rows.size, m))
            np.put_along_axis(q_full, sel[rows], np.where(mask[rows], qs[rows], 0.0), axis=-1)
            q_all[idx[rows]] = q_full
            # the certificate: I_lo in float64 at exactly this q, on its support
            s_rows = sel[rows]
            d_rows = np.take_along_axis(dist[idx[rows][:, None], s_rows], s_rows[:, None, :], axis=2)
            lower_all[idx[rows]] = _kt_lower_terms(qs[rows], _exp_normal(d_rows * -inv8s2))[0]
            live &= ~stop
        n_live = int(np.count_nonzero(live))
        if n_live == 0:
            break
        if iterations % _SUPPORT_EVERY == 0:  # drop each row's tail; compact when worth it
            mask &= qs >= _LOWER_DROP * np.max(qs, axis=-1, keepdims=True)
            n_keep = np.sum(mask, axis=-1)
            logq = np.where(mask, logq, -np.inf)
            vel = np.where(mask, vel, 0.0)
            width = int(np.max(n_keep[live]))
            if width <= _LOWER_COMPACT * mask.shape[1] or n_live <= _LOWER_COMPACT * live.size:
                keep = np.nonzero(live)[0]
                pos = np.argsort(~mask[keep], axis=-1, kind="stable")[:, :width]  # support first
                rows_k = np.arange(keep.size)[:, None]
                sel = np.take_along_axis(sel[keep], pos, axis=-1)
                k_sub = np.take_along_axis(k_sub[keep][rows_k, pos], pos[:, None, :], axis=2)
                logq = np.take_along_axis(logq[keep], pos, axis=-1)
                vel = np.take_along_axis(vel[keep], pos, axis=-1)
                mask = np.take_along_axis(mask[keep], pos, axis=-1)
                idx, eta, mark = idx[keep], eta[keep], mark[keep]
                live = np.ones(keep.size, dtype=bool)
            qs = _normalised(logq, mask)
            f, s = _kt_lower_terms(qs, k_sub)
    return q_all, lower_all, iterations


def _mixture_mc(
    mu: FloatArray, dist: FloatArray, q: FloatArray, sigma: float, eps: FloatArray
) -> FloatArray:
    """Monte Carlo ``I(q)`` for one chunk: ``mu`` (b, M, d), ``dist`` (b, M, M), ``eps`` (M, S, d).

    ``I(q) = sum_a q_a mean_s [ln p(y_as|a) - ln sum_j q_j p(y_as|j)]``, ``y_as = mu_a + sigma eps_as``,
    which equals ``sum_a q_a mean_s [mu_a.eps_as / sigma - lse_j(ln q_j - D_aj / (2 sigma^2) +
    mu_j.eps_as / sigma)]``. Inputs in a sorted tail of mass below ``_MC_TAIL_MASS`` are skipped; the
    ``(c, K, S, M)`` exponent is held in float32 and processed in blocks of ``_MC_CHUNK_BYTES``.
    """
    nb, m, d = mu.shape
    s = eps.shape[1]
    inv2s2 = 0.5 / sigma**2
    with np.errstate(divide="ignore"):
        logq = np.log(q)  # -inf off the support; each log-sum-exp keeps a finite maximum
    order = np.argsort(-q, axis=-1, kind="stable")
    q_sorted = np.take_along_axis(q, order, axis=-1)
    tail = np.sum(q_sorted, axis=-1, keepdims=True) - np.cumsum(q_sorted, axis=-1)
    n_keep = 1 + np.sum(tail[:, :-1] > _MC_TAIL_MASS, axis=-1)
    out = np.zeros(nb)
    row_bytes = s * m * 4  # one input's (S, M) float32 exponent
    per_elem = max(1, int(n_keep.max())) * row_bytes
    step = max(1, _MC_CHUNK_BYTES // per_elem)
    for start in range(0, nb, step):  # memory chunks, each vectorised over its batch elements
        sl = slice(start, start + step)
        kk = int(n_keep[sl].max())
        mu_c = mu[sl]
        c = mu_c.shape[0]
        mu_t = np.swapaxes(mu_c, -1, -2).astype(np.float32)  # (c, d, M)
        k_step = max(1, _MC_CHUNK_BYTES // (c * row_bytes))
        for k0 in range(0, kk, k_step):  # blocks of inputs, for very large alphabets
            sel = order[sl, k0 : k0 + k_step]  # (c, K) input indices
            kb = sel.shape[1]
            rank = np.arange(k0, k0 + kb)
            w = np.where(rank < n_keep[sl, None], np.take_along_axis(q[sl], sel, axis=-1), 0.0)
            mu_a = np.take_along_axis(mu_c, sel[:, :, None], axis=1)  # (c, K, d)
            eps_a = eps[sel]  # (c, K, S, d)
            d_a = np.take_along_axis(dist[sl], sel[:, :, None], axis=1)  # (c, K, M)
            dot_a = np.einsum("ckd,cksd->cks", mu_a, eps_a) / sigma  # (c, K, S)
            eps_s = (eps_a.reshape(c, kb * s, d) / sigma).astype(np.float32)
            expo = (eps_s @ mu_t).reshape(c, kb, s, m)  # mu_j . eps / sigma
            expo += (logq[sl, None, :] - d_a * inv2s2).astype(np.float32)[:, :, None, :]
            top = np.max(expo, axis=-1, keepdims=True)
            expo -= top
            np.maximum(expo, -87.0, out=expo)  # no float32 subnormals (their weight is < M e-38)
            np.exp(expo, out=expo)
            lse = np.log(np.sum(expo, axis=-1, dtype=np.float64)) + top[..., 0]
            out[sl] += np.sum(w * np.mean(dot_a - lse, axis=-1), axis=-1)
    return out


def gaussian_mixture_capacity(
    means: ArrayLike,
    sigma: float,
    *,
    tol: float = 1e-4,
    max_iter: int = 2_000,
    mc_samples: int | None = 16,
    seed: int = 0,
    maximise_lower: bool = True,
    lower_tol: float = 3e-5,
    lower_iter: int = 1_000,
) -> GaussianMixtureCapacity:
    """Capacity in nats of ``a -> y = mu_a + sigma eps``, ``eps ~ N(0, I_d)``, ``means`` (..., M, d).

    With ``D_ij = ||mu_i - mu_j||^2`` and ``sigma`` a STANDARD DEVIATION (> 0, variance ``sigma^2``),
    the pairwise-distance bounds of Kolchinsky & Tracey (2017) hold for every input distribution
    ``q``: ``I(q) >= I_lo(q) = -sum_i q_i ln sum_j q_j exp(-D_ij / (8 sigma^2))`` and
    ``D_a <= U_a(q) = -ln sum_j q_j exp(-D_aj / (2 sigma^2))``, so ``C <= max_a U_a(q)``. ``q`` starts
    uniform and follows the Blahut-Arimoto-style update ``q <- q exp(U(q)) / Z`` (log space, with an
    adaptive step and a periodic exact active-set solve of its fixed point, see ``_mixture_bounds``)
    until ``max_a U_a - sum_a q_a U_a < tol`` or ``max_iter``; ``lower``/``upper`` are the best bounds
    over all distributions evaluated. With ``maximise_lower`` (the default) the lower bound is then
    maximised over ``q`` directly (``_maximise_lower``: mirror ascent with momentum from the uniform ``q``, stopped
    once it gains less than ``lower_tol`` nats over 10 iterations, or after ``lower_iter``); its
    distribution is returned as ``q_lower`` and ``I_lo(q_lower)``, evaluated at exactly that ``q``,
    enters ``lower``. ``I_lo`` uses the Bhattacharyya distance ``D_ij / (8 sigma^2)``, the largest
    Chernoff alpha-divergence between these Gaussians (``alpha = 1/2``), so the tightest lower bound of
    the pairwise family; ``U`` uses the Kullback-Leibler divergence ``D_ij / (2 sigma^2)``, which the
    upper bound needs. ``value`` is a Monte Carlo estimate of ``I(q)`` at the final
    ``q`` with common random numbers (``default_rng(seed)`` draws ``eps`` of shape
    (M, mc_samples, d), shared by all batch elements; a sorted tail of inputs of mass < 1e-9 is
    skipped), CLIPPED into ``[lower, upper]`` so it never leaves the certified bracket; with the
    default 16 samples it carries Monte Carlo noise of order 0.1 nats; ``mc_samples=None`` skips it
    (``value`` is NaN), for callers that compute ``I(q)`` their own way. Coincident means are allowed;
    ``M = 1`` gives 0. The batch is processed in chunks (about 100 MB of ``M x M`` matrices each).
    """
    mu = _finite_array(means, "means")
    if mu.ndim < 2:
        raise ValueError(f"means must have shape (..., M, d); got shape {mu.shape}")
    if mu.shape[-2] == 0:
        raise ValueError("means needs at least one input (M >= 1)")
    sig = _finite_array(sigma, "sigma")
    if sig.ndim != 0:
        raise ValueError(f"sigma must be a scalar standard deviation; got shape {sig.shape}")
    _positive(sig, "sigma")
    if not np.isfinite(tol) or tol <= 0:
        raise ValueError(f"tol must be a finite positive number; got {tol!r}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be at least 1; got {max_iter!r}")
    if not np.isfinite(lower_tol) or lower_tol <= 0:
        raise ValueError(f"lower_tol must be a finite positive number; got {lower_tol!r}")
    if lower_iter < 1:
        raise ValueError(f"lower_iter must be at least 1; got {lower_iter!r}")
    if mc_samples is not None and mc_samples < 1:
        raise ValueError(f"mc_samples must be at least 1 (or None for no estimate); got {mc_samples!r}")
    s_val = float(sig)
    batch = mu.shape[:-2]
    m, d = mu.shape[-2:]
    flat = np.ascontiguousarray(mu.reshape(-1, m, d))
    nb = flat.shape[0]
    eps = None if mc_samples is None else np.random.default_rng(seed).standard_normal((m, mc_samples, d))

    value = np.zeros(nb)
    lower = np.zeros(nb)
    upper = np.zeros(nb)
    q_out = np.zeros((nb, m))
    q_low = np.zeros((nb, m))
    conv = np.zeros(nb, dtype=bool)
    iterations = lower_iterations = 0
    # D, the two kernels and a temporary: about 4 M^2 doubles per batch element
    step = max(1, _MIXTURE_CHUNK_BYTES // (4 * m * m * 8))
    for start in range(0, nb, step):  # memory chunks, each vectorised over its batch elements
        sl = slice(start, start + step)
        dist = _squared_distances(flat[sl])
        qq, lo, up, cv, it = _mixture_bounds(dist, 0.5 / s_val**2, tol, max_iter)
        iterations = max(iterations, it)
        if maximise_lower:
            q_lo, lo_asc, it_lo = _maximise_lower(dist, 0.125 / s_val**2, lower_tol, lower_iter)
            lower_iterations = max(lower_iterations, it_lo)
            lo = np.maximum(lo, lo_asc)
        else:
            q_lo = qq
        est = np.full(len(qq), np.nan) if eps is None else _mixture_mc(flat[sl], dist, qq, s_val, eps)
        lo = np.maximum(lo, 0.0)  # I >= 0 always
        up = np.maximum(up, lo)  # only rounding can order them otherwise
        value[sl] = np.clip(est, lo, up)
        lower[sl], upper[sl], q_out[sl], q_low[sl], conv[sl] = lo, up, qq, q_lo, cv
    return GaussianMixtureCapacity(
        value=value.reshape(batch),
        lower=lower.reshape(batch),
        upper=upper.reshape(batch),
        q=q_out.reshape(*batch, m),
        iterations=iterations,
        converged=conv.reshape(batch),
        q_lower=q_low.reshape(*batch, m),
        lower_iterations=lower_iterations,
    )


# ----------------------------------------------------------------------------------------------
# summaries of certified brackets
# ----------------------------------------------------------------------------------------------

#: Both bounds within this many nats of ``ln M``: the bracket is saturated by the alphabet.
SATURATION_TOL = 1e-3


@dataclass(frozen=True)
class BracketSummary:
    """How tight the certified brackets ``[lower, upper]`` of a landscape are (all in nats).

    ``states`` counts the finite brackets; ``mean_width`` and ``max_width`` are the mean and largest
    ``upper - lower`` over them (NaN when there are none); ``ln_m`` is ``ln M`` for ``M`` action
    sequences per state, the most any input alphabet of that size can carry; ``saturated`` counts the
    states whose bounds are both within ``SATURATION_TOL`` of ``ln M``. ``message`` is None unless some
    state is saturated; it then says that the alphabet, not the channel, limits those states.
    """

    states: int
    mean_width: float
    max_width: float
    ln_m: float
    saturated: int
    message: str | None

    def to_json(self) -> dict[str, float | int | str | None]:
        """The summary as a JSON-ready dict (widths and ``ln_m`` in nats)."""
        return {"states": self.states, "mean_width": self.mean_width, "max_width": self.max_width,
                "ln_m": self.ln_m, "saturated": self.saturated, "message": self.message}


def bracket_summary(
    lower: ArrayLike, upper: ArrayLike, sequences: int, *, tol: float = SATURATION_TOL
) -> BracketSummary:
    """Summarise certified brackets ``lower <= C <= upper`` (nats, any shape; NaN entries are skipped)
    of a channel whose input alphabet has ``sequences`` action sequences per state.

    A bracket with both bounds within ``tol`` nats of ``ln(sequences)`` is saturated: every sequence is
    told apart from every other, so the capacity is ``ln M`` whatever the channel does beyond that and
    the landscape there measures the alphabet. Returns a :class:`BracketSummary`.
    """
    lo = np.asarray(lower, dtype=np.float64).ravel()
    hi = np.asarray(upper, dtype=np.float64).ravel()
    if lo.shape != hi.shape:
        raise ValueError(f"lower and upper must have the same size; got {lo.size} and {hi.size}")
    if sequences < 1:
        raise ValueError(f"sequences must be at least 1; got {sequences!r}")
    ok = np.isfinite(lo) & np.isfinite(hi)
    lo, hi = lo[ok], hi[ok]
    ln_m = float(np.log(sequences))
    width = hi - lo
    saturated = int(np.count_nonzero((lo >= ln_m - tol) & (hi >= ln_m - tol))) if lo.size else 0
    message = None
    if saturated:
        message = (
            f"{saturated} of {lo.size} states have both bounds at ln M = {ln_m:.4f} nats (M = {sequences} "
            "sequences): the alphabet, not the channel, is the limit there, so the landscape cannot rank "
            "them; declare more levels (empbench:alphabet_levels), held over several steps "
            "(empbench:alphabet_hold) to keep the sequence count within the cap"
        )
    return BracketSummary(
        states=int(lo.size),
        mean_width=float(np.mean(width)) if lo.size else float("nan"),
        max_width=float(np.max(width)) if lo.size else float("nan"),
        ln_m=ln_m,
        saturated=saturated,
        message=message,
    )
