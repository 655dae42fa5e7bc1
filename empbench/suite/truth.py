"""Known answers, computed on a path of their own (numpy on the task's matrices, never an estimator's code).

* :func:`waterfill_capacity`: Gaussian-channel capacity of ``y = G a + n``, ``n ~ N(0, sigma^2 I)``,
  ``E||a||^2 <= P``, in nats: ``1/2 sum_i ln(1 + s_i p_i / sigma^2)`` on the SQUARED singular values ``s_i`` of
  ``G`` (from ``np.linalg.svd``), the water level found by bisection to machine precision. It deliberately
  shares no code with :func:`empbench.maths.channel.gaussian_capacity` (eigenvalues of the Gram matrix and a sorted
  closed form), which the analytic estimator uses: the suite checks one against the other.
* :func:`alphabet_capacity`: capacity of the finite-alphabet channel ``a -> m_a + sigma eps`` for means ``m``
  (M, d) with d <= 2, by Blahut-Arimoto with every divergence ``D_a`` integrated by Gauss-Hermite quadrature,
  stopped when ``max_a D_a - sum_a q_a D_a`` is below ``tol``: the capacity lies in ``[lower, upper]`` up to the
  quadrature's error (measured by the caller against a finer rule).
"""

from __future__ import annotations

import numpy as np


def waterfill_capacity(matrix: np.ndarray, power: float, noise_std: float) -> float:
    """Capacity in nats of the Gaussian linear channel (see module docstring)."""
    gains = np.linalg.svd(np.asarray(matrix, dtype=np.float64), compute_uv=False) ** 2 / noise_std**2
    gains = gains[gains > 0]
    if gains.size == 0 or power <= 0:
        return 0.0
    inv = 1.0 / gains
    lo, hi = 0.0, float(power + inv.max())  # the water level nu: sum max(0, nu - 1/g) = P
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if np.sum(np.maximum(0.0, mid - inv)) > power:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-16 * hi:
            break
    alloc = np.maximum(0.0, 0.5 * (lo + hi) - inv)
    return float(0.5 * np.sum(np.log1p(gains * alloc)))


def _quadrature(nodes: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Hermite nodes ``eps`` (N, d) and weights (N,) summing to 1, for ``E f(eps)``, ``eps ~ N(0, I)``."""
    x, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / w.sum()
    eps = np.stack(np.meshgrid(*([x] * d), indexing="ij"), axis=-1).reshape(-1, d)
    weights = np.prod(np.stack(np.meshgrid(*([w] * d), indexing="ij"), axis=-1).reshape(-1, d), axis=-1)
    return eps, weights


def _log_kernel(means: np.ndarray, sigma: float, eps: np.ndarray) -> np.ndarray:
    """``log N(y_an; m_j, s^2 I)`` up to a constant, (M, N, M), at the outputs ``y_an = m_a + s eps_n`` of each
    input a at every quadrature node n: what does not change between Blahut-Arimoto iterations."""
    y = means[:, None, :] + sigma * eps[None, :, :]  # (M, N, d)
    return -np.sum((y[:, :, None, :] - means[None, None, :, :]) ** 2, axis=-1) / (2 * sigma**2)


def _divergences(log_kernel: np.ndarray, own: np.ndarray, q: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """D_a = KL(N(m_a, s^2 I) || sum_j q_j N(m_j, s^2 I)) for every a, by quadrature on :func:`_log_kernel`'s
    nodes; ``own`` (N,) is ``log N(y_an; m_a, s^2 I)`` with the same constant."""
    with np.errstate(divide="ignore"):
        log_mix = np.log(q)[None, None, :] + log_kernel
    top = log_mix.max(axis=2, keepdims=True)
    lse = top[..., 0] + np.log(np.exp(log_mix - top).sum(axis=2))  # (M, N)
    return np.maximum((own[None, :] - lse) @ weights, 0.0)


def alphabet_capacity(means: np.ndarray, sigma: float, *, nodes: int = 48, tol: float = 1e-7,
                      max_iter: int = 20_000) -> tuple[float, float]:
    """(lower, upper) in nats for the finite-alphabet Gaussian channel (see module docstring)."""
    means = np.asarray(means, dtype=np.float64)
    if means.ndim != 2 or means.shape[1] > 2:
        raise ValueError(f"alphabet_capacity needs means (M, d) with d <= 2, got {means.shape}")
    q = np.full(len(means), 1.0 / len(means))
    eps, weights = _quadrature(nodes, means.shape[1])
    log_kernel, own = _log_kernel(means, sigma, eps), -np.sum(eps**2, axis=1) / 2
    lower, upper = 0.0, np.inf
    for _ in range(max_iter):
        dv = _divergences(log_kernel, own, q, weights)
        lower, upper = max(lower, float(q @ dv)), min(upper, float(dv.max()))
        if upper - lower < tol:
            break
        q = q * np.exp(dv - dv.max())
        q /= q.sum()
    return lower, upper
