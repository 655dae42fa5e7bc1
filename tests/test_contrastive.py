"""The contrastive (InfoNCE) estimator plugin: tiny presets and small synthetic channels, seconds each."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

import empbench  # noqa: F401
from empbench.contract.estimator import FitContext, StateBatch
from empbench.contract.registry import get_plugins
from empbench.sim.scenes import load_scene
from empbench.testing import check_estimator
from empbench_analytic import channel_matrices
from empbench_contrastive.estimator import CHECKPOINT, ContrastiveEstimator
from empbench_contrastive.model import ContrastiveModel, SetTensors, infonce, set_bounds, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def linear_gaussian_sets(rng, n, k, gain, noise, source_std):
    """n sets of k draws a ~ N(0, source_std^2 I) through y = gain a + noise * N(0, I), with a start feature that
    carries nothing (the channel is the same everywhere)."""
    x = rng.standard_normal((n, 2))
    a = rng.standard_normal((n, k, gain.shape[1])) * source_std
    y = a @ gain.T + noise * rng.standard_normal((n, k, gain.shape[0]))
    t = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    return SetTensors(t(x), t(a), t(y))


def fit_synthetic(train_sets, *, steps, hidden=(64,), d_critic=16, lr=3e-3, seed=0):
    torch.manual_seed(seed)
    m = ContrastiveModel(start_dim=train_sets.x.shape[1], action_dim=train_sets.a.shape[2],
                         end_dim=train_sets.y.shape[2], hidden=hidden, d_critic=d_critic,
                         action_low=-np.ones(1), action_high=np.ones(1))
    m.set_end_scale(train_sets.y, 1e-3)
    history = train(m, torch.optim.Adam(m.parameters(), lr=lr), train_sets, steps=steps, batch_starts=8,
                    generator=torch.Generator().manual_seed(seed), grad_clip=10.0)
    return m, history


def test_plugin_registers_both_estimators():
    plugins = get_plugins()
    assert "contrastive" not in plugins.failures
    px, st = plugins.estimator("contrastive"), plugins.estimator("contrastive-state")
    assert px.observation == "pixels" and st.observation == "state"
    assert not px.needs_simulator and not st.needs_simulator  # evaluation reads the amortised head only
    assert set(px.presets) == {"cpu", "tiny", "paper"} and px.default_preset == "cpu"
    est = st.build(load_scene("pendulum"), preset="tiny", seed=0)
    assert isinstance(est, ContrastiveEstimator) and est.observation == "state"
    assert not hasattr(est, "landscape")  # the runner evaluates it on the grid


@pytest.mark.parametrize("name", ["contrastive-state", "contrastive"])
def test_both_estimators_conform(name, data_dir):
    report = check_estimator(name, str(data_dir / "pendulum_9x9.xml"), preset="tiny", n_states=3)
    assert report.ok


def test_infonce_is_at_most_log_k_for_any_critic():
    g = torch.Generator().manual_seed(0)
    for k in (2, 16, 128):
        for scale in (0.1, 10.0, 1e4):  # any scores at all, huge ones included
            s = torch.randn(32, k, k, generator=g) * scale
            assert torch.all(infonce(s) <= math.log(k) + 1e-5)
        # a critic that puts all its mass on the diagonal reaches the ceiling, no more
        perfect = torch.eye(k).expand(4, k, k) * 1e4
        assert torch.allclose(infonce(perfect), torch.full((4,), math.log(k)), atol=1e-4)


def test_the_bound_saturates_at_log_k_when_the_information_exceeds_it():
    rng = np.random.default_rng(1)
    gain = rng.standard_normal((2, 3))
    noise = 0.01
    mi = 0.5 * np.linalg.slogdet(np.eye(2) + gain @ gain.T / noise**2)[1]
    k = 16
    assert mi > math.log(k) + 4  # ~8 nats through the channel, 2.77 nats of ceiling
    m, _ = fit_synthetic(linear_gaussian_sets(rng, 512, k, gain, noise, 1.0), steps=300)
    bounds, values = set_bounds(m, linear_gaussian_sets(rng, 256, k, gain, noise, 1.0))
    assert np.all(bounds <= math.log(k) + 1e-5)
    assert bounds.mean() > math.log(k) - 0.4  # the ceiling, not the information, is what it measures


def test_the_bound_comes_near_the_closed_form_of_a_gaussian_source_at_large_k():
    # y = G a + n with a ~ N(0, I): I(a; y) = 1/2 logdet(I + G G^T / sigma^2) (here ~1.8 nats), and K = 128 sets a
    # ceiling of 4.85 nats, far above it; InfoNCE with a good critic then comes within its small bias of the truth
    rng = np.random.default_rng(0)
    gain = rng.standard_normal((2, 3))
    noise = 0.25
    mi = 0.5 * np.linalg.slogdet(np.eye(2) + gain @ gain.T / noise**2)[1]
    assert mi == pytest.approx(1.82, abs=0.01)
    m, history = fit_synthetic(linear_gaussian_sets(rng, 1024, 128, gain, noise, 1.0), steps=300)
    bounds, values = set_bounds(m, linear_gaussian_sets(rng, 256, 128, gain, noise, 1.0))
    sem = bounds.std(ddof=1) / math.sqrt(len(bounds))
    assert bounds.mean() - 3 * sem < mi  # a lower bound, up to Monte Carlo error
    assert bounds.mean() > mi - 0.2  # and a tight one
    assert abs(values.mean() - bounds.mean()) < 0.1  # the amortised head learned the per-start bound
    assert np.mean(history[-20:]) > np.mean(history[:20]) + 1.0


def uniform_source_information(c: float) -> float:
    """I(u; c u + n), u ~ U[-1, 1], n ~ N(0, 1), in nats: h(Y) - h(N) by quadrature of Y's closed-form density."""
    def density(y):
        return (stats.norm.cdf(y + c) - stats.norm.cdf(y - c)) / (2 * c)

    def integrand(y):
        p = density(y)
        return -p * np.log(p) if p > 0 else 0.0

    h_y, _ = integrate.quad(integrand, -c - 12, c + 12, limit=400, points=[-c, c])
    return float(h_y - 0.5 * math.log(2 * math.pi * math.e))


def test_on_a_linear_suite_task_the_bound_comes_near_the_uniform_sources_information():
    # suite/linear-1dof-k1: one action, one step, so the channel y = g u + n is rank one; the plugin's source is
    # uniform on [-1, 1], whose information is a 1-D integral of a closed-form density (below the Gaussian capacity)
    scene = load_scene("suite/linear-1dof-k1")
    g = channel_matrices(scene, scene.spec.start[None])[0][:, 0]  # scaled end state per unit action
    c = float(np.linalg.norm(g) / scene.spec.noise_std)
    truth = uniform_source_information(c)
    assert 0.05 < truth < 0.13673  # at most the task's Gaussian capacity (0.136727 nats), as a uniform source must be
    est = ContrastiveEstimator(scene, preset="tiny", seed=0, observation="state", starts=1024, per_start=64,
                               heldout=512, steps=300, batch_starts=16, hidden=(32,))
    ctx = FitContext(scene=scene, seed=0, progress=False)
    est.fit(ctx)
    r = est.report
    assert ctx.transitions == (1024 + 512) * 64 * scene.horizon  # every rollout is counted
    assert r["log_k"] == pytest.approx(math.log(64))
    assert r["heldout_bound_mc"] - 3 * r["heldout_bound_mc_sem"] < truth
    assert r["heldout_bound_mc"] > truth - 0.05
    values = est.evaluate(StateBatch.from_states(scene, scene.grid().points))
    assert np.all(values >= 0) and np.all(values <= math.log(64))
    assert abs(values.mean() - truth) < 0.05


def test_checkpoint_resume_is_exact(pendulum, tmp_path):
    states = pendulum.grid((3, 3)).points

    def fitted(steps, work):
        est = ContrastiveEstimator(pendulum, preset="tiny", seed=2, observation="state", steps=steps)
        est.fit(FitContext(scene=pendulum, seed=2, work_dir=work, progress=False))
        return est

    straight = fitted(30, tmp_path / "a")
    fitted(10, tmp_path / "b")  # a run stopped after 10 steps: its checkpoint is on disk
    assert (tmp_path / "b" / CHECKPOINT).is_file()
    resumed = fitted(30, tmp_path / "b")
    assert len(resumed.bound_history) == 30
    batch = StateBatch.from_states(pendulum, states)
    assert np.array_equal(straight.evaluate(batch), resumed.evaluate(batch))


def test_start_sets_share_their_start_and_carry_the_declared_noise(pendulum):
    from empbench.sim.collect import start_sets

    sets = start_sets(pendulum, np.random.default_rng(0), 64, 32)
    again = start_sets(pendulum, np.random.default_rng(0), 64, 32)
    assert np.array_equal(sets.ends, again.ends) and sets.transitions == 64 * 32 * pendulum.horizon
    spec = pendulum.spec
    assert np.all(sets.actions >= spec.action_low) and np.all(sets.actions <= spec.action_high)
    clean = pendulum.rollout(np.repeat(sets.starts, 32, axis=0), sets.actions.reshape(64 * 32, pendulum.horizon, -1))
    residual = (sets.ends.reshape(64 * 32, -1) - clean) / spec.state_scale  # the channel noise, scaled coordinates
    assert np.std(residual) == pytest.approx(spec.noise_std, rel=0.05)
    assert abs(np.mean(residual)) < 0.01
