"""Shared metrics: scale-free, mask-respecting, periodic where the state is."""

from __future__ import annotations

import numpy as np
import pytest

from empbench.maths.metrics import MetricInputs, region_means, resolved_concordance, score, tie_within

BUILTIN_ONLY = None


def landscape(grid, fn):
    return fn(grid.points[:, 0], grid.points[:, 1])


@pytest.fixture(scope="module")
def pgrid(pendulum):
    return pendulum.grid()


def test_identical_landscapes_score_perfectly(pendulum, pgrid):
    ref = landscape(pgrid, lambda t, v: np.cos(t) - 0.01 * v**2)
    m = score(ref, ref, pgrid, pendulum)
    assert m["spearman"] == pytest.approx(1) and m["pearson"] == pytest.approx(1)
    assert m["nrmse_affine"] == pytest.approx(0, abs=1e-12) and m["argmax_error"] == 0 and m["top10_iou"] == 1
    assert m["mean_signed_error"] == 0


def test_headline_metrics_are_invariant_to_affine_rescaling(pendulum, pgrid):
    rng = np.random.default_rng(0)
    ref = landscape(pgrid, lambda t, v: np.cos(t) - 0.01 * v**2)
    est = ref + 0.1 * rng.normal(size=ref.shape)
    a, b = score(est, ref, pgrid, pendulum), score(7.0 * est + 3.0, ref, pgrid, pendulum)
    for key in ("spearman", "pearson", "nrmse_affine", "argmax_error", "top10_iou"):
        assert a[key] == pytest.approx(b[key])
    assert a["mean_signed_error"] != pytest.approx(b["mean_signed_error"])
    inverted = score(-est, ref, pgrid, pendulum)
    assert inverted["spearman"] == pytest.approx(-a["spearman"]) and inverted["spearman"] < 0


def test_argmax_error_is_periodic_in_angles(pendulum, pgrid):
    ref = np.zeros(pgrid.points.shape[0])
    est = np.zeros_like(ref)
    theta, vel = pgrid.points[:, 0], pgrid.points[:, 1]
    ref[(np.isclose(theta, -np.pi)) & (vel == 0)] = 1.0
    est[(np.isclose(theta, np.pi)) & (vel == 0)] = 1.0
    m = score(est, ref, pgrid, pendulum)
    assert m["argmax_error"] == pytest.approx(0.0, abs=1e-12)  # -pi and pi are the same angle
    assert m["argmax_error_hinge.pos"] == pytest.approx(0.0, abs=1e-12)


def test_masked_states_do_not_count(tunnel):
    grid = tunnel.grid()
    ref = grid.points[:, 0].copy()
    est = ref.copy()
    est[~grid.mask.ravel()] = -1e6  # garbage where the ball would be inside a wall
    assert score(est, ref, grid, tunnel)["spearman"] == pytest.approx(1.0)
    inputs = MetricInputs.from_landscapes(est, ref, grid, tunnel)
    assert len(inputs.estimate) == grid.mask.sum()


def test_region_means(tunnel):
    grid = tunnel.grid()
    values = np.where(tunnel.spec.regions["open_top"].contains(grid.points), 2.0, 1.0)
    means = region_means(values, grid, tunnel)
    assert means["open_top"] == 2.0 and means["wide_tunnel"] == 1.0


def test_plugin_metrics_are_picked_up(pendulum, pgrid):
    from empbench.contract.registry import get_plugins

    system = get_plugins()
    system._add_metric("always_42", lambda m: 42.0, plugin_name="test")
    try:
        ref = landscape(pgrid, lambda t, v: np.cos(t))
        assert score(ref, ref, pgrid, pendulum)["always_42"] == 42.0
    finally:
        del system.metrics["always_42"]


def test_spearman_equals_scipys_rank_correlation_with_ties():
    from scipy import stats

    from empbench.maths.metrics import average_ranks

    rng = np.random.default_rng(0)
    for trial in range(50):
        x = rng.integers(0, 4, size=40).astype(float) if trial % 2 else rng.normal(size=40)
        y = rng.normal(size=40)
        assert np.array_equal(average_ranks(x), stats.rankdata(x))
        rho = np.corrcoef(average_ranks(x), average_ranks(y))[0, 1]
        assert rho == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)


def test_tie_within_groups_only_neighbours_closer_than_the_tolerance():
    labels = tie_within(np.array([2.0, 1.0, 1.00005, 3.0, 1.0002]), 1e-4)
    assert labels.tolist() == [2.0, 0.0, 0.0, 3.0, 1.0]  # 1.0 ~ 1.00005; 1.0002 is 1.5e-4 from 1.00005
    assert tie_within(np.array([0.3, 0.1, 0.2]), 0.0).tolist() == [2.0, 0.0, 1.0]  # no tolerance: plain order


def test_resolved_concordance_counts_only_the_pairs_the_reference_resolves():
    rng = np.random.default_rng(0)
    ref = np.r_[np.full(20, 2.0) + rng.uniform(0, 1e-3, 20), np.linspace(0.0, 1.0, 10)]  # a plateau and a slope
    d, pairs = resolved_concordance(ref, ref, 1e-2)
    assert d == 1.0 and pairs == 20 * 10 + 45  # plateau-slope pairs and slope pairs; none inside the plateau
    assert resolved_concordance(-ref, ref, 1e-2)[0] == -1.0
    assert resolved_concordance(np.ones_like(ref), ref, 1e-2)[0] == 0.0  # a flat estimate
    shuffled = ref.copy()
    shuffled[:20] = rng.permutation(shuffled[:20]) * -1.0 + 4.0  # reorders (and reverses) only inside the plateau
    assert resolved_concordance(shuffled, ref, 1e-2)[0] == 1.0


def test_a_flat_reference_leaves_every_shape_metric_undefined_with_its_reason(pendulum, pgrid):
    est = landscape(pgrid, lambda t, v: np.cos(t))
    flat = np.full_like(est, 1.2) + 1.6e-6 * np.sin(np.arange(est.size))  # end-point merging noise, not a landscape
    m = score(est, flat, pgrid, pendulum, estimate_channel="gaussian", truth_channel="alphabet")
    for name in ("spearman", "pearson", "nrmse_affine", "argmax_error", "top10_iou", "argmax_error_hinge.pos"):
        assert m[name] is None and name in m["undefined"], name
    assert "truth is constant" in m["undefined"]["spearman"]
    assert m["mean_signed_error"] is None and "another channel" in m["undefined"]["mean_signed_error"]
    same = score(est, flat, pgrid, pendulum, estimate_channel="alphabet", truth_channel="alphabet")
    assert same["mean_signed_error"] == pytest.approx(float(np.mean((est - flat)[pgrid.mask.ravel()])))


def test_inside_bracket_scores_a_run_against_the_references_bracket_within_its_channel(pendulum, pgrid):
    ref = landscape(pgrid, lambda t, v: 1.5 + np.cos(t) - 0.01 * v**2)
    bracket = (ref - 0.05, ref + 0.1)
    same = {"estimate_channel": "alphabet", "truth_channel": "alphabet", "bracket": bracket}
    assert score(ref, ref, pgrid, pendulum, **same)["inside_bracket"] == 1.0
    assert score(ref + 0.2, ref, pgrid, pendulum, **same)["inside_bracket"] == 0.0
    other = score(ref, ref, pgrid, pendulum, estimate_channel="gaussian", truth_channel="alphabet", bracket=bracket)
    assert other["inside_bracket"] is None and "another channel" in other["undefined"]["inside_bracket"]
    unknown = score(ref, ref, pgrid, pendulum, estimate_channel="alphabet", truth_channel="alphabet")
    assert unknown["inside_bracket"] is None and "no certified bracket" in unknown["undefined"]["inside_bracket"]


def test_ties_at_the_top_leave_argmax_undefined_but_ranks_defined(pendulum, pgrid):
    ref = landscape(pgrid, lambda t, v: np.cos(t) - 0.01 * v**2)
    est = np.minimum(ref, np.quantile(ref, 0.99))  # a plateau of ~1% of the states at the top
    m = score(est, ref, pgrid, pendulum)
    assert m["argmax_error"] is None and "tie at the top" in m["undefined"]["argmax_error"]
    assert m["top10_iou"] is not None and m["spearman"] > 0.9  # fewer ties than the top 10% holds


def test_collapsed_means_zero_everywhere_or_constant_against_a_varying_truth():
    from empbench.maths.metrics import collapsed

    ramp = np.arange(5.0)
    assert collapsed(np.zeros(5), np.full(5, 1.0)) and collapsed(np.full(5, 2.0), ramp)
    assert not collapsed(np.full(5, 2.0), np.full(5, 1.6)) and not collapsed(ramp, ramp)


def test_a_row_that_predates_an_absolute_metric_reads_it_as_undefined_across_channels_only():
    """A result recorded before inside_bracket existed: across channels the metric is undefined all the same (the
    tables show 'other channel', not a missing value); within one channel nothing is invented for it."""
    from empbench.contract.registry import get_plugins
    from empbench.maths.metrics import UNDEFINED, across_channels, judge

    needs = {name: info.needs for name, info in get_plugins().metrics.items()}
    assert needs["inside_bracket"].absolute
    old = {"spearman": 0.5, "nrmse_affine": 0.1}
    other = judge(old, needs, estimate_channel="gaussian", truth_channel="alphabet")
    assert other["inside_bracket"] is None and across_channels(other[UNDEFINED]["inside_bracket"])
    assert other["spearman"] == 0.5
    same = judge(old, needs, estimate_channel="alphabet", truth_channel="alphabet")
    assert "inside_bracket" not in same and same["nrmse_affine"] == 0.1
