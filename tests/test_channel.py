"""Tests for empbench.maths.channel: water-filling, Gaussian capacity, Blahut-Arimoto, mixture bounds (nats)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.special import logsumexp
from scipy.stats import norm

from empbench.maths import channel
from empbench.maths.channel import (
    BlahutArimotoResult,
    GaussianMixtureCapacity,
    blahut_arimoto,
    gaussian_capacity,
    gaussian_mixture_capacity,
    waterfill,
)

LN2 = float(np.log(2.0))


def _orthogonal(rng: np.random.Generator, n: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))


def _reference_capacity(a: np.ndarray, power: float, noise: float) -> float:
    """Independent reference: SVD, then water level by bisection (no closed form, no Gram matrix)."""
    gains = np.linalg.svd(a, compute_uv=False) ** 2 / noise
    gains = gains[gains > 1e-300]
    if power == 0 or gains.size == 0:
        return 0.0
    lo, hi = 0.0, power + float(np.sum(1.0 / gains))
    for _ in range(200):
        nu = 0.5 * (lo + hi)
        if np.sum(np.maximum(0.0, nu - 1.0 / gains)) > power:
            hi = nu
        else:
            lo = nu
    p = np.maximum(0.0, nu - 1.0 / gains)
    return float(0.5 * np.sum(np.log1p(gains * p)))


def _entropy(p: float) -> float:
    return float(-sum(x * np.log(x) for x in (p, 1 - p) if x > 0))


# ----------------------------------------------------------------------------------------------
# Gaussian linear channel
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(3, 3), (5, 2), (2, 7), (4, 0, 3)])
def test_zero_matrix_has_zero_capacity(shape: tuple[int, ...]) -> None:
    out = gaussian_capacity(np.zeros(shape), 3.0)
    assert out.shape == shape[:-2]
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize("n", [1, 2, 5, 16])
@pytest.mark.parametrize("power", [0.1, 1.0, 37.0])
@pytest.mark.parametrize("noise", [0.01, 1.0, 4.0])
def test_identity_channel(n: int, power: float, noise: float) -> None:
    expected = 0.5 * n * np.log1p(power / (n * noise))
    assert gaussian_capacity(np.eye(n), power, noise) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize(("power", "noise"), [(1.0, 1.0), (2.5, 0.3), (10.0, 4.0)])
def test_kinematic_ball_uses_squared_singular_values(k: int, power: float, noise: float) -> None:
    a = np.hstack([np.eye(2)] * k)  # 2 x 2k: k steps of a 2-D kinematic ball
    expected = np.log1p(k * power / (2 * noise))
    assert gaussian_capacity(a, power, noise) == pytest.approx(expected, rel=1e-12)
    # the seed's formula, with sigma_i in place of sigma_i^2, is a different number for k >= 2
    sigma = np.linalg.svd(a, compute_uv=False)
    _, wrong = waterfill(sigma / noise, power)
    if k >= 2:
        assert abs(float(wrong) - expected) > 1e-2


def test_invariant_under_orthogonal_transforms() -> None:
    rng = np.random.default_rng(0)
    for m, n in [(5, 7), (6, 3), (4, 4)]:
        a = rng.normal(size=(m, n))
        u, v = _orthogonal(rng, m), _orthogonal(rng, n)
        base = gaussian_capacity(a, 2.0, 0.7)
        assert gaussian_capacity(u @ a, 2.0, 0.7) == pytest.approx(base, rel=1e-10)
        assert gaussian_capacity(a @ v, 2.0, 0.7) == pytest.approx(base, rel=1e-10)
        assert gaussian_capacity(u @ a @ v, 2.0, 0.7) == pytest.approx(base, rel=1e-10)


def test_non_decreasing_in_power() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(6, 4)) * np.array([3.0, 1.0, 0.1, 0.01])
    powers = np.concatenate([[0.0], np.logspace(-3, 3, 60)])
    caps = gaussian_capacity(np.broadcast_to(a, (powers.size, 6, 4)), powers)
    assert caps[0] == 0.0
    assert np.all(np.diff(caps) > 0)


def test_rank_deficient_and_ill_conditioned_are_finite() -> None:
    rng = np.random.default_rng(2)
    rank_one = np.outer(rng.normal(size=8), rng.normal(size=5))
    cap = gaussian_capacity(rank_one, 3.0)
    assert np.isfinite(cap)
    assert cap == pytest.approx(0.5 * np.log1p(np.sum(rank_one**2) * 3.0), rel=1e-9)

    u, v = _orthogonal(rng, 6), _orthogonal(rng, 6)
    ill = u @ np.diag(np.logspace(0, -12, 6)) @ v  # condition number 1e12
    for power in [1e-3, 1.0, 1e3]:
        cap = gaussian_capacity(ill, power)
        assert np.isfinite(cap) and cap >= 0
        assert cap == pytest.approx(_reference_capacity(ill, power, 1.0), rel=1e-9, abs=1e-12)
    tall = np.vstack([rank_one, np.zeros((3, 5))])
    assert np.isfinite(gaussian_capacity(tall, 1.0))


def test_batched_equals_loop() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 4, 6, 5))
    power = rng.uniform(0.1, 5.0, size=(3, 4))
    noise = rng.uniform(0.2, 2.0, size=(3, 1))
    out = gaussian_capacity(a, power, noise)
    assert out.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            single = gaussian_capacity(a[i, j], power[i, j], noise[i, 0])
            assert out[i, j] == pytest.approx(float(single), rel=1e-12)


@pytest.mark.parametrize("shape", [(64, 8), (8, 64)])
def test_tall_and_wide_match_svd_reference(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(4)
    for trial in range(3):
        a = rng.normal(size=shape) * rng.uniform(0.01, 2.0, size=(1, shape[1]))
        power, noise = [0.3, 5.0, 80.0][trial], [1.0, 0.25, 3.0][trial]
        got = gaussian_capacity(a, power, noise)
        assert got == pytest.approx(_reference_capacity(a, power, noise), rel=1e-10)


def test_waterfill_allocation_sums_to_power_and_is_non_negative() -> None:
    rng = np.random.default_rng(5)
    gains = rng.exponential(size=(50, 7)) * (rng.uniform(size=(50, 7)) > 0.2)
    power = rng.uniform(0.0, 10.0, size=50)
    p, cap = waterfill(gains, power)
    assert p.shape == gains.shape and cap.shape == (50,)
    assert np.all(p >= 0)
    has_gain = np.any(gains > 0, axis=-1)
    np.testing.assert_allclose(p.sum(-1)[has_gain], power[has_gain], rtol=1e-12, atol=1e-12)
    assert np.all(p[gains == 0] == 0)
    np.testing.assert_allclose(cap, 0.5 * np.sum(np.log1p(gains * p), -1), rtol=1e-12)
    # active channels share one water level nu = p_i + 1/g_i
    for row_p, row_g in zip(p, gains):
        on = row_p > 0
        if on.any():
            level = row_p[on] + 1 / row_g[on]
            np.testing.assert_allclose(level, level[0], rtol=1e-10)
            assert np.all(1 / row_g[(~on) & (row_g > 0)] >= level[0] - 1e-12)


def test_waterfill_edge_cases_and_original_order() -> None:
    p, cap = waterfill([0.5, 3.0, 0.0, 1.0], 1.0)
    np.testing.assert_allclose(p, [0.0, 5 / 6, 0.0, 1 / 6], rtol=1e-12)
    assert cap == pytest.approx(0.5 * (np.log1p(3 * 5 / 6) + np.log1p(1 / 6)), rel=1e-12)
    p, cap = waterfill([[0.0, 0.0], [2.0, 1.0]], 0.0)
    np.testing.assert_array_equal(p, 0.0)
    np.testing.assert_array_equal(cap, 0.0)
    p, cap = waterfill(np.zeros((2, 3)), [1.0, 4.0])
    np.testing.assert_array_equal(p, 0.0)
    np.testing.assert_array_equal(cap, 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_waterfill_matches_numerical_maximisation(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 5))
    gains = rng.exponential(size=n) * 2
    power = float(rng.uniform(0.05, 4.0))

    def neg_rate(x: np.ndarray) -> float:
        return -0.5 * float(np.sum(np.log1p(gains * x)))

    res = minimize(
        neg_rate,
        np.full(n, power / n),
        method="SLSQP",
        bounds=[(0.0, power)] * n,
        constraints=[{"type": "eq", "fun": lambda x: np.sum(x) - power}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    p, cap = waterfill(gains, power)
    assert float(cap) == pytest.approx(-res.fun, abs=1e-8)
    assert float(cap) >= -res.fun - 1e-12  # the closed form is never beaten
    np.testing.assert_allclose(p, res.x, atol=1e-4)


def test_coloured_noise_whitening() -> None:
    rng = np.random.default_rng(6)
    for m, n in [(4, 3), (3, 6)]:
        a = rng.normal(size=(m, n))
        b = rng.normal(size=(m, m))
        s = b @ b.T + 0.3 * np.eye(m)
        w, v = np.linalg.eigh(s)
        s_inv_half = v @ np.diag(w**-0.5) @ v.T
        got = gaussian_capacity(a, 2.0, noise_cov=s)
        assert got == pytest.approx(float(gaussian_capacity(s_inv_half @ a, 2.0)), rel=1e-10)
        for c in [0.1, 2.5]:
            iso = gaussian_capacity(a, 2.0, noise_cov=c * np.eye(m))
            assert iso == pytest.approx(float(gaussian_capacity(a, 2.0, noise=c)), rel=1e-12)


def test_coloured_noise_batched() -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(5, 3, 4))
    b = rng.normal(size=(5, 3, 3))
    s = b @ np.swapaxes(b, -1, -2) + np.eye(3)
    out = gaussian_capacity(a, 1.5, noise_cov=s)
    loop = [float(gaussian_capacity(a[i], 1.5, noise_cov=s[i])) for i in range(5)]
    np.testing.assert_allclose(out, loop, rtol=1e-12)


def test_noise_and_noise_cov_together_raise() -> None:
    with pytest.raises(ValueError, match="noise_cov"):
        gaussian_capacity(np.eye(2), 1.0, 2.0, noise_cov=np.eye(2))
    with pytest.raises(ValueError, match="positive definite"):
        gaussian_capacity(np.eye(2), 1.0, noise_cov=np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="symmetric"):
        gaussian_capacity(np.eye(2), 1.0, noise_cov=np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="noise_cov"):
        gaussian_capacity(np.eye(2), 1.0, noise_cov=np.eye(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_gaussian_non_finite_inputs_name_the_argument(bad: float) -> None:
    a = np.eye(3)
    a_bad = a.copy()
    a_bad[1, 2] = bad
    with pytest.raises(ValueError, match=r"\bA\b"):
        gaussian_capacity(a_bad, 1.0)
    with pytest.raises(ValueError, match="power"):
        gaussian_capacity(a, bad)
    with pytest.raises(ValueError, match="noise"):
        gaussian_capacity(a, 1.0, bad)
    cov = np.eye(3)
    cov[0, 0] = bad
    with pytest.raises(ValueError, match="noise_cov"):
        gaussian_capacity(a, 1.0, noise_cov=cov)
    with pytest.raises(ValueError, match="gains"):
        waterfill([1.0, bad], 1.0)
    with pytest.raises(ValueError, match="power"):
        waterfill([1.0, 2.0], bad)


def test_gaussian_range_errors() -> None:
    with pytest.raises(ValueError, match="power"):
        gaussian_capacity(np.eye(2), -0.1)
    with pytest.raises(ValueError, match="power"):
        gaussian_capacity(np.eye(2)[None].repeat(2, 0), [1.0, -1.0])
    for noise in [0.0, -1.0]:
        with pytest.raises(ValueError, match="noise"):
            gaussian_capacity(np.eye(2), 1.0, noise)
    with pytest.raises(ValueError, match="gains"):
        waterfill([1.0, -0.5], 1.0)
    with pytest.raises(ValueError, match="power"):
        waterfill([1.0], -1.0)


# ----------------------------------------------------------------------------------------------
# Blahut-Arimoto
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("p", [0.0, 0.01, 0.11, 0.3, 0.5])
def test_binary_symmetric_channel(p: float) -> None:
    res = blahut_arimoto(np.array([[1 - p, p], [p, 1 - p]]))
    assert isinstance(res, BlahutArimotoResult)
    assert float(res.capacity) == pytest.approx(LN2 - _entropy(p), abs=1e-9)


@pytest.mark.parametrize("e", [0.0, 0.2, 0.5, 0.9, 1.0])
def test_binary_erasure_channel(e: float) -> None:
    res = blahut_arimoto(np.array([[1 - e, e, 0.0], [0.0, e, 1 - e]]))
    assert float(res.capacity) == pytest.approx((1 - e) * LN2, abs=1e-9)


@pytest.mark.parametrize("x", [1, 2, 3, 5, 8])
def test_noiseless_channel(x: int) -> None:
    res = blahut_arimoto(np.eye(x))
    assert float(res.capacity) == pytest.approx(np.log(x), abs=1e-12)
    np.testing.assert_allclose(res.q, 1 / x)


@pytest.mark.parametrize("p", [0.1, 0.5, 0.8])
def test_z_channel_non_uniform_optimum(p: float) -> None:
    # input 1 flips to 0 with probability p: C = ln(1 + (1 - p) p^(p / (1 - p))) nats
    res = blahut_arimoto(np.array([[1.0, 0.0], [p, 1 - p]]), tol=1e-12)
    expected = np.log1p((1 - p) * p ** (p / (1 - p)))
    assert float(res.capacity) == pytest.approx(expected, abs=1e-10)
    assert bool(res.converged)
    assert res.q[0] > 0.5  # the noiseless input is used more


def test_blahut_arimoto_bounds_and_batch() -> None:
    rng = np.random.default_rng(8)
    transition = rng.dirichlet(np.full(6, 0.4), size=(4, 3, 5))  # (4, 3) channels, X = 5, Y = 6
    tol = 1e-8
    res = blahut_arimoto(transition, tol=tol)
    assert res.capacity.shape == (4, 3) and res.q.shape == (4, 3, 5)
    assert isinstance(res.iterations, int) and 1 <= res.iterations <= 10_000
    assert np.all(res.converged)
    assert np.all(res.lower <= res.capacity) and np.all(res.capacity <= res.upper)
    assert np.all(res.upper - res.lower < tol)
    assert np.all(res.lower >= 0) and np.all(res.upper <= np.log(5) + 1e-12)
    np.testing.assert_allclose(res.q.sum(-1), 1.0, rtol=1e-12)
    for i in range(4):
        for j in range(3):
            single = blahut_arimoto(transition[i, j], tol=tol)
            assert float(single.capacity) == pytest.approx(res.capacity[i, j], abs=1e-12)
            np.testing.assert_allclose(single.q, res.q[i, j], atol=1e-12)


def test_blahut_arimoto_max_iter_reports_not_converged() -> None:
    rng = np.random.default_rng(9)
    transition = rng.dirichlet(np.ones(4), size=6)
    res = blahut_arimoto(transition, tol=1e-14, max_iter=3)
    assert res.iterations == 3
    assert not bool(res.converged)
    assert res.lower <= res.capacity <= res.upper


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_blahut_arimoto_validation(bad: float) -> None:
    t = np.array([[0.5, 0.5], [0.2, 0.8]])
    t_bad = t.copy()
    t_bad[0, 0] = bad
    with pytest.raises(ValueError, match="transition"):
        blahut_arimoto(t_bad)
    with pytest.raises(ValueError, match="transition"):
        blahut_arimoto(np.array([[0.5, 0.6], [0.2, 0.8]]))
    with pytest.raises(ValueError, match="transition"):
        blahut_arimoto(np.array([[1.2, -0.2], [0.2, 0.8]]))
    # within the 1e-6 tolerance is accepted
    assert np.isfinite(blahut_arimoto(np.array([[0.5, 0.5 + 5e-7], [0.2, 0.8]])).capacity)


# ----------------------------------------------------------------------------------------------
# finite-alphabet Gaussian channel (Kolchinsky & Tracey bounds)
# ----------------------------------------------------------------------------------------------


def _discretised_capacity(mu: np.ndarray, sigma: float, bins: int = 2000) -> float:
    """Capacity of the 1-D channel with its output quantised (a lower bound on the true capacity)."""
    edges = np.linspace(mu.min() - 9 * sigma, mu.max() + 9 * sigma, bins + 1)
    edges[0], edges[-1] = -np.inf, np.inf
    cdf = norm.cdf((edges[None, :] - mu[:, None]) / sigma)
    probs = np.diff(cdf, axis=1)
    probs /= probs.sum(axis=1, keepdims=True)
    return float(blahut_arimoto(probs, tol=1e-7).capacity)


def test_mixture_bracket_and_fields() -> None:
    rng = np.random.default_rng(10)
    means = rng.normal(size=(7, 12, 2)) * rng.uniform(0.2, 3.0, size=(7, 1, 1))
    res = gaussian_mixture_capacity(means, 0.5)
    assert isinstance(res, GaussianMixtureCapacity)
    assert res.value.shape == (7,) and res.q.shape == (7, 12) and res.converged.shape == (7,)
    assert np.all(res.converged)
    assert np.all(res.lower <= res.value) and np.all(res.value <= res.upper)
    assert np.all(res.lower >= 0) and np.all(res.upper <= np.log(12) + 1e-12)
    assert np.all(res.q >= 0)
    np.testing.assert_allclose(res.q.sum(-1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_mixture_bounds_bracket_the_1d_capacity(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    m = int(rng.integers(2, 6))
    mu = np.sort(rng.uniform(0.0, 6.0, size=m))
    reference = _discretised_capacity(mu, 1.0)  # <= true capacity, within ~1e-3 of it
    res = gaussian_mixture_capacity(mu[:, None], 1.0)
    assert float(res.lower) <= reference + 2e-3
    assert reference <= float(res.upper) + 1e-9


def test_mixture_binary_input_awgn() -> None:
    # +-a with uniform inputs (optimal by symmetry): I = ln 2 - E[ln(1 + exp(-2 a y))], y ~ N(a, 1)
    y = np.linspace(-40, 40, 200_001)
    for a in [0.3, 1.0, 2.0]:
        weights = norm.pdf(y, loc=a) * (y[1] - y[0])
        exact = LN2 - float(np.sum(weights * np.logaddexp(0.0, -2 * a * y)))
        res = gaussian_mixture_capacity(np.array([[-a], [a]]), 1.0, mc_samples=4000)
        assert float(res.lower) <= exact <= float(res.upper)
        assert float(res.value) == pytest.approx(exact, abs=0.03)
        np.testing.assert_allclose(res.q, 0.5, atol=1e-9)


def test_mixture_single_input_is_zero() -> None:
    res = gaussian_mixture_capacity(np.array([[[1.0, 2.0]], [[-3.0, 0.5]]]), 0.1)
    for field in (res.value, res.lower, res.upper):
        np.testing.assert_array_equal(field, 0.0)
    np.testing.assert_array_equal(res.q, 1.0)


def test_mixture_far_apart_means_give_ln2() -> None:
    res = gaussian_mixture_capacity(np.array([[0.0, 0.0], [40.0, 0.0]]), 1.0)
    assert float(res.value) == pytest.approx(LN2, abs=1e-9)
    assert float(res.lower) == pytest.approx(LN2, abs=1e-9)
    assert float(res.upper) == pytest.approx(LN2, abs=1e-9)


def test_mixture_identical_means_give_zero() -> None:
    res = gaussian_mixture_capacity(np.full((9, 3), 0.7), 0.2)
    assert abs(float(res.value)) < 1e-12
    assert abs(float(res.upper)) < 1e-12


def test_mixture_duplicates_depend_on_distinct_outputs_only() -> None:
    rng = np.random.default_rng(11)
    base = rng.normal(size=(6, 2)) * 2
    dup = np.concatenate([base, base[:3], base[:1]])
    a = gaussian_mixture_capacity(base, 1.0)
    b = gaussian_mixture_capacity(dup, 1.0)
    merged = b.q[:6].copy()
    merged[:3] += b.q[6:9]
    merged[0] += b.q[9]
    np.testing.assert_allclose(merged, a.q, atol=1e-4)
    assert float(b.upper) == pytest.approx(float(a.upper), abs=1e-3)
    assert float(b.lower) <= float(a.upper) and float(a.lower) <= float(b.upper)


@pytest.mark.parametrize(
    "means",
    [
        np.arange(12.0)[:, None] * 4.0,  # 1-D, spacing 4 sigma
        np.arange(30.0)[:, None] * 6.0,  # 1-D, spacing 6 sigma
        np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2) * 5.0,
    ],
    ids=["1d-4sigma", "1d-6sigma", "2d-lattice-5sigma"],
)
def test_mixture_gap_small_when_well_separated(means: np.ndarray) -> None:
    res = gaussian_mixture_capacity(means, 1.0)
    assert float(res.upper - res.lower) < 0.35
    assert float(res.upper) <= np.log(len(means)) + 1e-12


@pytest.mark.parametrize("factor", [4.0, 3.0, 0.1])
def test_mixture_scale_invariance(factor: float) -> None:
    rng = np.random.default_rng(12)
    means = rng.normal(size=(3, 20, 2))
    a = gaussian_mixture_capacity(means, 0.4)
    b = gaussian_mixture_capacity(means * factor, 0.4 * factor)
    rtol = 0.0 if factor == 4.0 else 1e-7  # a power of two scales exactly
    for field in ("value", "lower", "upper", "q"):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=rtol, atol=rtol)


def test_mixture_determinism_and_seed() -> None:
    rng = np.random.default_rng(13)
    means = rng.normal(size=(4, 15, 3))
    a = gaussian_mixture_capacity(means, 0.6, seed=7)
    b = gaussian_mixture_capacity(means, 0.6, seed=7)
    c = gaussian_mixture_capacity(means, 0.6, seed=8)
    for field in ("value", "lower", "upper", "q", "converged"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # the bounds do not depend on the Monte Carlo draw; the estimate does
    np.testing.assert_array_equal(a.lower, c.lower)
    np.testing.assert_array_equal(a.upper, c.upper)
    assert np.any(a.value != c.value)


def test_mixture_batch_equals_loop_and_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(14)
    means = rng.normal(size=(2, 3, 18, 2)) * rng.uniform(0.3, 2.0, size=(2, 3, 1, 1))
    whole = gaussian_mixture_capacity(means, 0.5)
    assert whole.value.shape == (2, 3)
    # force one batch element per chunk in both the bound and Monte Carlo phases
    monkeypatch.setattr(channel, "_MIXTURE_CHUNK_BYTES", 1)
    monkeypatch.setattr(channel, "_MC_CHUNK_BYTES", 1)
    chunked = gaussian_mixture_capacity(means, 0.5)
    for i in range(2):
        for j in range(3):
            single = gaussian_mixture_capacity(means[i, j], 0.5)
            for field in ("value", "lower", "upper"):
                assert float(getattr(single, field)) == pytest.approx(
                    getattr(whole, field)[i, j], abs=1e-10
                )
    for field in ("value", "lower", "upper", "q"):
        np.testing.assert_allclose(getattr(chunked, field), getattr(whole, field), atol=1e-10)


def _kt_bounds(means: np.ndarray, sigma: float, q: np.ndarray) -> tuple[float, np.ndarray]:
    """Independent Kolchinsky-Tracey bounds at q: (I_lo(q), U(q)) with scipy's logsumexp."""
    d = np.sum((means[:, None, :] - means[None, :, :]) ** 2, axis=-1)
    with np.errstate(divide="ignore"):
        log_q = np.log(q)
    i_lo = -float(np.sum(q * logsumexp(log_q[None, :] - d / (8 * sigma**2), axis=1)))
    u = -logsumexp(log_q[None, :] - d / (2 * sigma**2), axis=1)
    return i_lo, u


@pytest.mark.parametrize("sigma", [0.05, 0.15, 0.5])
def test_mixture_returned_q_certifies_the_bounds(sigma: float) -> None:
    # 3^4 action sequences through a random smooth map into 2-D (a small pendulum-like alphabet)
    rng = np.random.default_rng(16)
    actions = np.stack(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 4, indexing="ij"), -1).reshape(-1, 4)
    means = np.stack(
        [np.tanh(actions @ rng.normal(size=(4, 2)) * s) for s in rng.uniform(0.1, 0.6, size=6)]
    )
    tol = 1e-4
    res = gaussian_mixture_capacity(means, sigma, tol=tol)
    assert np.all(res.converged)
    for b in range(len(means)):
        i_lo, u = _kt_bounds(means[b], sigma, res.q[b])
        assert res.lower[b] >= i_lo - 1e-12  # lower is the best over evaluated q, final q included
        assert res.upper[b] <= u.max() + 1e-12
        assert u.max() - float(res.q[b] @ u) < tol  # the returned q is a fixed point to tol


def test_mixture_high_dimensional_means_use_the_same_distances() -> None:
    # d > 16 takes the Gram-matrix route to D_ij; embedding 2-D means in 24-D changes no bound
    rng = np.random.default_rng(15)
    means = rng.normal(size=(3, 25, 2))
    rot = _orthogonal(rng, 24)[:, :2]  # an isometric embedding R^2 -> R^24
    low = gaussian_mixture_capacity(means, 0.5)
    high = gaussian_mixture_capacity(means @ rot.T + 3.0, 0.5)
    np.testing.assert_allclose(high.lower, low.lower, atol=1e-9)
    np.testing.assert_allclose(high.upper, low.upper, atol=1e-9)
    assert np.all(high.lower <= high.value) and np.all(high.value <= high.upper)


def test_mixture_underflowing_sums_fall_back_to_exact_log_sum_exp() -> None:
    # an input 100 sigma away from all the mass: its mixture sum underflows to 0 in linear space
    mu = np.array([[[0.0], [1.0], [100.0]]])
    dist = channel._squared_distances(mu)
    inv2s2 = 0.5
    k2 = channel._exp_normal(-dist * inv2s2)
    k8 = channel._exp_normal(-dist * inv2s2 / 4)
    sel = np.array([[0, 1]])
    qs = np.array([[0.5, 0.5]])
    u, gap, _ = channel._mixture_eval(
        qs, sel, k2[:, [0, 1], :], k8[:, [0, 1], :][:, :, [0, 1]], dist, inv2s2
    )
    exact = -np.logaddexp(np.log(0.5) - 100.0**2 / 2, np.log(0.5) - 99.0**2 / 2)
    assert u[0, 2] == pytest.approx(exact, rel=1e-12)
    assert np.isfinite(gap).all()


def test_empty_batches() -> None:
    assert gaussian_mixture_capacity(np.zeros((0, 5, 2)), 1.0).value.shape == (0,)
    assert blahut_arimoto(np.full((0, 3, 2), 0.5)).capacity.shape == (0,)
    assert gaussian_capacity(np.zeros((0, 3, 2)), 1.0).shape == (0,)
    p, cap = waterfill(np.zeros((0, 3)), 1.0)
    assert p.shape == (0, 3) and cap.shape == (0,)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_mixture_validation(bad: float) -> None:
    means = np.zeros((3, 2))
    means_bad = means.copy()
    means_bad[1, 0] = bad
    with pytest.raises(ValueError, match="means"):
        gaussian_mixture_capacity(means_bad, 1.0)
    with pytest.raises(ValueError, match="sigma"):
        gaussian_mixture_capacity(means, bad)
    for sigma in [0.0, -1.0]:
        with pytest.raises(ValueError, match="sigma"):
            gaussian_mixture_capacity(means, sigma)
    with pytest.raises(ValueError, match="means"):
        gaussian_mixture_capacity(np.zeros(3), 1.0)


def test_public_names() -> None:
    assert sorted(channel.__all__) == sorted(
        [
            "BlahutArimotoResult",
            "BracketSummary",
            "GaussianMixtureCapacity",
            "blahut_arimoto",
            "bracket_summary",
            "gaussian_capacity",
            "gaussian_mixture_capacity",
            "waterfill",
        ]
    )
    for name in channel.__all__:
        assert getattr(channel, name).__doc__


def _one_over_sigma_capacity(a: np.ndarray, power: float) -> float:
    """The water-filling of the authors' follow-up code (PhilipZRH/latent-gce), written out as a foil: noise
    levels 1/sigma_i and gains sigma_i, where the Gaussian channel needs 1/sigma_i^2 and sigma_i^2 (unit noise)."""
    sigma = np.linalg.svd(a, compute_uv=False)
    sigma = sigma[sigma > 1e-12]
    levels = np.sort(1.0 / sigma)
    for m in range(len(levels), 0, -1):  # the active set: the m lowest noise levels under the water level
        nu = (power + levels[:m].sum()) / m
        if nu > levels[m - 1]:
            break
    p = np.maximum(nu - 1.0 / sigma, 0.0)
    return float(0.5 * np.log1p(sigma * p).sum())


@pytest.mark.parametrize("gain", [0.3, 2.0, 5.0])
@pytest.mark.parametrize("power", [0.5, 1.0, 8.0])
def test_one_over_sigma_water_filling_is_caught(gain: float, power: float) -> None:
    """The follow-up code's 1/sigma mistake gives another number for any gain but 1, and our maths does not make it:
    for A = g I_n with unit noise the capacity is (n/2) ln(1 + g^2 P / n), and for the kinematic ball ln(1 + kP/2)."""
    n = 3
    a = gain * np.eye(n)
    truth = 0.5 * n * np.log1p(gain ** 2 * power / n)
    assert gaussian_capacity(a, power, 1.0) == pytest.approx(truth, rel=1e-12)
    wrong = _one_over_sigma_capacity(a, power)
    assert wrong == pytest.approx(0.5 * n * np.log1p(gain * power / n), rel=1e-12)  # the foil is what it claims
    assert abs(wrong - truth) > 1e-2
    ball = np.hstack([np.eye(2)] * 4)  # unit singular values sqrt(k) = 2: the mistake shows here too
    assert gaussian_capacity(ball, power, 1.0) == pytest.approx(np.log1p(4 * power / 2), rel=1e-12)
    assert abs(_one_over_sigma_capacity(ball, power) - np.log1p(4 * power / 2)) > 1e-2


def test_mixture_capacity_without_monte_carlo_gives_the_same_bounds_and_q():
    rng = np.random.default_rng(3)
    means = rng.normal(size=(4, 12, 2)) * 0.1
    full = gaussian_mixture_capacity(means, 0.05)
    bare = gaussian_mixture_capacity(means, 0.05, mc_samples=None)
    assert np.all(np.isnan(bare.value)) and np.all(np.isfinite(full.value))
    assert np.array_equal(full.lower, bare.lower) and np.array_equal(full.upper, bare.upper)
    assert np.array_equal(full.q, bare.q)
    with pytest.raises(ValueError, match="mc_samples"):
        gaussian_mixture_capacity(means, 0.05, mc_samples=0)
