"""The variational (Barber-Agakov) estimator plugin: tiny presets, seconds."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

import empbench  # noqa: F401
from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import FitContext, ObservationNotGranted, StateBatch
from empbench.contract.registry import get_plugins
from empbench.maths.channel import gaussian_capacity
from empbench.running.runner import RunConfig, run
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene
from empbench.viewing.recording import read_recording
from empbench_analytic import channel_matrices
from empbench_variational.estimator import CHECKPOINT, VariationalEstimator
from empbench_variational.model import Gaussian
from empbench_variational.presets import PRESETS


class ListRecorder:
    def __init__(self):
        self.scalars = []

    def log_scalars(self, step, values, *, prefix="train"):
        self.scalars.append((step, prefix, dict(values)))

    def log_image(self, path, image):
        pass


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def point_mass(data_dir):
    return load_scene(str(data_dir / "point_mass.xml"))


@pytest.fixture(scope="module")
def grid_pixels(pendulum):
    with PixelRenderer(pendulum) as r:
        return r.render(pendulum.grid((5, 5)).points)


def fit(scene, *, seed=0, observation="pixels", work_dir=None, recorder=None, preset="tiny", **overrides):
    est = VariationalEstimator(scene, preset=preset, seed=seed, observation=observation, **overrides)
    ctx = FitContext(scene=scene, seed=seed, work_dir=work_dir, progress=False)
    if recorder is not None:
        ctx.recorder = recorder
    est.fit(ctx)
    return est, ctx


@pytest.fixture(scope="module")
def fitted(pendulum, tmp_path_factory):
    rec = ListRecorder()
    work = tmp_path_factory.mktemp("variational")
    est, ctx = fit(pendulum, work_dir=work, recorder=rec)
    return est, ctx, rec, work


@pytest.fixture(scope="module")
def point_mass_fit(point_mass):
    # enough steps for q to learn a real bound on a channel with ~4 nats of capacity (~2 s)
    return fit(point_mass, observation="state", steps_state=150, envs_state=64, hidden=(64,), state_hidden=(64,),
               d_z=16, omega_warmup=50, lr=3e-3, heldout=2048)


def test_plugin_registers_both_estimators():
    plugins = get_plugins()
    assert "variational" not in plugins.failures
    px, st = plugins.estimator("variational"), plugins.estimator("variational-state")
    assert px.observation == "pixels" and st.observation == "state"
    assert not px.needs_simulator and not st.needs_simulator  # evaluation runs no rollouts (module docstring)
    assert set(px.presets) == {"cpu", "cpu-pca", "tiny"} and px.default_preset == "cpu"
    est = px.build(load_scene("pendulum"), preset="tiny", seed=0)
    assert isinstance(est, VariationalEstimator) and est.observation == "pixels"
    assert not hasattr(est, "landscape")  # not self-scoring: the runner evaluates it on the grid


def test_gaussian_entropy_and_density_match_torch():
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(3, 4, generator=g)
    raw = torch.randn(3, 4, 4, generator=g)
    tril = torch.tril(raw, -1) + torch.diag_embed(torch.rand(3, 4, generator=g) + 0.3)
    u = torch.randn(3, 4, generator=g)
    ref = torch.distributions.MultivariateNormal(mean, scale_tril=tril)
    mine = Gaussian(mean, tril)
    assert torch.allclose(mine.entropy(), ref.entropy(), atol=1e-5)
    assert torch.allclose(mine.log_prob(u), ref.log_prob(u), atol=1e-5)


def test_bound_is_finite_and_below_the_closed_form_capacity(point_mass_fit, point_mass):
    est, ctx = point_mass_fit
    spec = point_mass.spec
    # the point mass is a linear channel with Gaussian end-state noise: actions in the box [-1, 1]^(k nu) have
    # power at most k*nu, so the box-constrained capacity is at most the power-constrained closed form
    jac = channel_matrices(point_mass, spec.start[None])[0]
    box_power = float(np.sum(np.maximum(spec.action_low**2, spec.action_high**2)) * spec.horizon)
    capacity = gaussian_capacity(jac, box_power, noise=spec.noise_variance)
    assert capacity == pytest.approx(4.077, abs=1e-2)
    r = est.report
    assert math.isfinite(r["heldout_bound_mc"]) and math.isfinite(r["heldout_bound_amortised"])
    assert r["heldout_bound_mc"] > 0.5  # it learned a real bound, so "below" is not trivially true
    assert r["heldout_bound_mc"] + 3 * r["heldout_bound_mc_sem"] < capacity
    values = est.evaluate(StateBatch.from_states(point_mass, point_mass.grid().points))
    assert np.all(np.isfinite(values)) and np.all(values >= 0) and np.all(values < capacity)


def test_training_decreases_the_loss(point_mass_fit):
    # the loss is the negative bound, -(H + E log q), on each step's fresh tuples; it starts near 0 (q = omega)
    h = point_mass_fit[0].loss_history
    assert len(h) == point_mass_fit[0].n_steps == 150
    assert np.mean(h[-10:]) < np.mean(h[:10]) - 0.5


def test_fit_reports_logs_and_counts_transitions(fitted):
    est, ctx, rec, work = fitted
    p = PRESETS["tiny"]
    k = est.scene.horizon
    assert est.report["train_transitions"] == p.steps * p.envs * k
    assert ctx.transitions == (p.steps * p.envs + p.heldout) * k  # training plus the held-out bound
    logged = {name for _, prefix, vals in rec.scalars for name in vals if prefix == "train"}
    assert {"variational/entropy", "variational/e_log_q", "variational/bound"} <= logged
    for _step, _, vals in rec.scalars:
        assert vals["variational/bound"] == pytest.approx(vals["variational/entropy"] + vals["variational/e_log_q"],
                                                          abs=1e-4)
    assert (work / CHECKPOINT).is_file()


def test_pixel_estimator_reads_only_pixels(fitted, pendulum, grid_pixels):
    est = fitted[0]
    batch = StateBatch.from_pixels(pendulum, grid_pixels)
    with pytest.raises(ObservationNotGranted):
        batch.states
    values = est.evaluate(batch)
    assert values.shape == (25,) and np.all(np.isfinite(values)) and np.all(values >= 0)
    h, c = est.terms(batch)
    assert np.allclose(values, np.maximum(h + c, 0))


def test_same_seed_same_result_other_seed_differs(fitted, pendulum, grid_pixels):
    batch = StateBatch.from_pixels(pendulum, grid_pixels)
    again, _ = fit(pendulum)
    assert again.loss_history == fitted[0].loss_history
    assert np.array_equal(again.terms(batch)[0], fitted[0].terms(batch)[0])
    other, _ = fit(pendulum, seed=1)
    assert other.loss_history != fitted[0].loss_history


def test_checkpoint_is_safetensors_and_resume_is_exact(pendulum, tmp_path):
    states = pendulum.grid((4, 4)).points
    batch = StateBatch.from_states(pendulum, states)
    straight, _ = fit(pendulum, observation="state", steps_state=12)
    fit(pendulum, observation="state", steps_state=6, work_dir=tmp_path)
    raw = (tmp_path / CHECKPOINT).read_bytes()
    header = json.loads(raw[8:8 + int.from_bytes(raw[:8], "little")])
    assert header["__metadata__"]["estimator"] == "variational"
    resumed, _ = fit(pendulum, observation="state", steps_state=12, work_dir=tmp_path)
    assert resumed.report["train_steps"] == 12
    assert resumed.loss_history == straight.loss_history
    assert np.array_equal(resumed.terms(batch)[1], straight.terms(batch)[1])
    wrong = VariationalEstimator(pendulum, preset="cpu", observation="state")
    with pytest.raises(ValueError, match="preset"):
        wrong.load_checkpoint(tmp_path / CHECKPOINT)


def test_run_end_to_end_streams_the_bound_to_rerun(tmp_path, data_dir):
    result = run(RunConfig("variational-state", str(data_dir / "pendulum_9x9.xml"), seed=0, preset="tiny",
                           out=tmp_path, progress=False))
    m = result.metrics
    assert m["needs_simulator"] is False and np.isfinite(m["metrics"]["spearman"])
    p = PRESETS["tiny"]
    assert m["cost"]["env_transitions"] == (p.steps_state * p.envs_state + p.heldout) * 5
    rec = read_recording(result.run_dir / "run.rrd")
    for name in ("entropy", "e_log_q"):
        rows = rec[f"train/variational/{name}"]
        assert len(rows) == p.steps_state // p.log_every


def pca_tiny(**overrides):
    """The tiny preset on the pca encoder, fitted to 256 reset-state frames (the cpu-pca form, small)."""
    return dataclasses.replace(PRESETS["tiny"], encoder="pca", pool=4, blur=1.0, pca_frames=256, **overrides)


def test_pca_variant_reads_the_pca_encoder_and_resumes_exactly(pendulum, grid_pixels, tmp_path):
    # the shared fixed embedding in front of omega, q and the critic (preset cpu-pca)
    assert PRESETS["cpu-pca"].encoder == "pca" and PRESETS["cpu-pca"].blur > 0
    batch = StateBatch.from_pixels(pendulum, grid_pixels)
    straight, _ = fit(pendulum, preset=pca_tiny(steps=12))
    assert 0 < straight.report["pca_variance_kept"] <= 1
    assert not any(isinstance(m, torch.nn.Conv2d) for m in straight.model.modules())  # the codes are the encoder's
    assert torch.all(straight.model.end_scale > 0) and not torch.all(straight.model.end_scale == 1)
    values = straight.evaluate(batch)
    assert values.shape == (25,) and np.all(np.isfinite(values)) and np.all(values >= 0)
    fit(pendulum, preset=pca_tiny(steps=6), work_dir=tmp_path)
    resumed, _ = fit(pendulum, preset=pca_tiny(steps=12), work_dir=tmp_path)
    assert resumed.loss_history == straight.loss_history
    assert np.array_equal(resumed.terms(batch)[1], straight.terms(batch)[1])
    loaded = VariationalEstimator(pendulum, preset=pca_tiny(steps=12))  # a checkpoint carries its encoder
    loaded.load_checkpoint(tmp_path / CHECKPOINT)
    assert np.array_equal(loaded.terms(batch)[1], straight.terms(batch)[1])
    cnn = VariationalEstimator(pendulum, preset="tiny")
    with pytest.raises(ValueError, match="encoder"):
        cnn.load_checkpoint(tmp_path / CHECKPOINT)
    with pytest.raises(EmpbenchError, match="encoder 'vit'"):
        VariationalEstimator(pendulum, preset="tiny", encoder="vit")
