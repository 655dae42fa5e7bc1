"""The latent water-filling estimator plugin (tiny preset: seconds)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

import empbench  # noqa: F401
from empbench.contract.estimator import FitContext, ObservationNotGranted, StateBatch
from empbench.contract.registry import get_plugins
from empbench.sim.envs import PixelRenderer
from empbench_latent.estimator import CHECKPOINT, FIGURE, LatentEstimator
from empbench_latent.presets import PRESETS


class ListRecorder:
    def __init__(self):
        self.scalars, self.images = [], []

    def log_scalars(self, step, values, *, prefix="train"):
        self.scalars.append((step, prefix, dict(values)))

    def log_image(self, path, image):
        self.images.append((path, image))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def grid_pixels(pendulum):
    with PixelRenderer(pendulum) as r:
        return r.render(pendulum.grid((7, 7)).points)


def pixel_batch(scene, pixels):
    return StateBatch.from_pixels(scene, pixels)


def fit(scene, *, seed=0, work_dir=None, observation="pixels", recorder=None, **overrides):
    est = LatentEstimator(scene, preset="tiny", seed=seed, observation=observation, **overrides)
    ctx = FitContext(scene=scene, seed=seed, work_dir=work_dir, progress=False)
    if recorder is not None:
        ctx.recorder = recorder
    est.fit(ctx)
    return est, ctx


@pytest.fixture(scope="module")
def fitted(pendulum, tmp_path_factory):
    rec = ListRecorder()
    work = tmp_path_factory.mktemp("latent")
    est, ctx = fit(pendulum, work_dir=work, recorder=rec)
    return est, ctx, rec, work


def test_plugin_is_registered():
    plugins = get_plugins()
    assert "latent" not in plugins.failures
    info = plugins.estimator("latent")
    assert info.observation == "pixels" and not info.needs_simulator
    assert {"paper", "cpu", "cpu-pca", "tiny"} <= set(info.presets)
    # each observation has its own default: the fixed embedding from pixels, the seed's form from the state
    assert info.default_preset == "cpu-pca" and PRESETS[info.default_preset].encoder == "pca"
    state = plugins.estimator("latent-state")
    assert state.observation == "state" and state.default_preset == "cpu"


def test_factory_builds_through_plugin_system(pendulum):
    est = get_plugins().estimator("latent").build(pendulum, preset="tiny", seed=1)
    assert isinstance(est, LatentEstimator) and est.observation == "pixels"
    # without a preset the class picks its observation's default, as the registry does
    assert LatentEstimator(pendulum).preset.name == "cpu-pca"
    assert LatentEstimator(pendulum, observation="state").preset.name == "cpu"
    # the runner treats an estimator with a ``landscape`` attribute as self-scoring (the reference's path)
    assert not hasattr(est, "landscape")


def test_fit_shapes_report_and_logging(fitted, pendulum, grid_pixels):
    est, ctx, rec, work = fitted
    values = est.evaluate(pixel_batch(pendulum, grid_pixels))
    assert values.shape == (49,) and values.dtype == np.float64
    assert np.all(np.isfinite(values)) and np.all(values >= 0)
    assert ctx.transitions == PRESETS["tiny"].n_trajectories * PRESETS["tiny"].steps_per_trajectory
    for key in ("heldout_latent_mse", "heldout_image_mse", "train_steps", "train_seconds"):
        assert np.isfinite(est.report[key])
    assert est.report["train_steps"] == PRESETS["tiny"].steps
    logged = {k for _, prefix, vals in rec.scalars for k in vals if prefix == "train"}
    assert {"latent/obs", "latent/act", "latent/lat", "latent/org", "latent/reg_z", "latent/reg_b"} <= logged
    assert rec.images and rec.images[0][0] == "latent/predictions" and rec.images[0][1].ndim == 3
    assert (work / FIGURE).is_file() and (work / FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (work / CHECKPOINT).is_file()


def test_pixel_estimator_reads_only_pixels(fitted, pendulum, grid_pixels):
    est = fitted[0]
    batch = pixel_batch(pendulum, grid_pixels)
    with pytest.raises(ObservationNotGranted):
        batch.states
    assert len(est.evaluate(batch)) == len(grid_pixels)


def test_auto_space_is_output_for_pixels(fitted, pendulum, grid_pixels):
    est = fitted[0]
    batch = pixel_batch(pendulum, grid_pixels)
    assert PRESETS["cpu"].space == "auto"
    assert np.array_equal(est.evaluate(batch, space="auto"), est.evaluate(batch, space="output"))


def test_same_seed_bit_identical_landscape(fitted, pendulum, grid_pixels):
    again, _ = fit(pendulum)
    batch = pixel_batch(pendulum, grid_pixels)
    assert np.array_equal(fitted[0].evaluate(batch), again.evaluate(batch))
    assert fitted[0].loss_history == again.loss_history


def test_loss_decreases(fitted):
    h = fitted[0].loss_history
    assert len(h) == PRESETS["tiny"].steps
    assert np.mean(h[-5:]) < np.mean(h[:5])


def test_checkpoint_round_trip_safetensors_only(fitted, pendulum, grid_pixels, tmp_path):
    est = fitted[0]
    path = est.save_checkpoint(tmp_path / "c.safetensors")
    raw = path.read_bytes()
    header_len = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + header_len])  # a safetensors file: a JSON header then raw tensor bytes
    assert header["__metadata__"]["estimator"] == "latent"
    fresh = LatentEstimator(pendulum, preset="tiny", seed=123)
    batch = pixel_batch(pendulum, grid_pixels)
    assert not np.array_equal(fresh.evaluate(batch), est.evaluate(batch))
    fresh.load_checkpoint(path)
    assert np.array_equal(fresh.evaluate(batch), est.evaluate(batch))
    wrong = LatentEstimator(pendulum, preset="cpu", seed=0)
    with pytest.raises(ValueError, match="preset"):
        wrong.load_checkpoint(path)


def test_fit_resumes_from_work_dir(pendulum, grid_pixels, tmp_path):
    straight, _ = fit(pendulum, steps=12)
    fit(pendulum, work_dir=tmp_path, steps=6)
    resumed, _ = fit(pendulum, work_dir=tmp_path, steps=12)
    assert resumed.report["train_steps"] == 12
    batch = pixel_batch(pendulum, grid_pixels)
    assert np.array_equal(resumed.evaluate(batch), straight.evaluate(batch))


def test_presets_are_step_budgeted():
    # a wall-clock cap would make results depend on machine load; every preset stops on a fixed step count
    for name, p in PRESETS.items():
        assert p.seconds is None, name
        assert p.steps > 0 and p.threads in (None, 1, 2), name


def test_threads_only_when_the_preset_asks(pendulum):
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        fit(pendulum, steps=2)
        assert torch.get_num_threads() == 2  # threads=None: torch's setting untouched
        fit(pendulum, steps=2, threads=1)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_fit_context_threads_override_the_preset(pendulum):
    before = torch.get_num_threads()
    try:
        est = LatentEstimator(pendulum, preset="tiny", seed=0, steps=2, threads=1)
        est.fit(FitContext(scene=pendulum, seed=0, progress=False, threads=2))
        assert torch.get_num_threads() == 2 and est.report["fit_threads"] == 2
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("preset", ["learned-smooth", "cpu-pca"])
def test_fit_is_the_same_on_one_and_two_threads(pendulum, preset):
    # `empbench run --threads 2` is a speed setting: on the fixed-embedding and learned presets (PCA-started
    # encoder, MLP A-network on codes, the Gram term) the whole fit, collection rendered on two threads included,
    # must repeat to the bit. At the presets' own layer widths and batch sizes, where the BLAS splits the work
    # across threads. (The CNN presets' convolutions do not: `cpu` differed from its 9th step on.)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            est = LatentEstimator(pendulum, preset=preset, seed=1, n_trajectories=24, steps=24,
                                  **({"joint_steps": 12} if preset != "cpu-pca" else {}), checkpoint_every=10**6)
            est.fit(FitContext(scene=pendulum, seed=1, progress=False, threads=threads))
            assert est.report["fit_threads"] == threads
            runs.append(est)
    finally:
        torch.set_num_threads(before)
    one, two = runs
    assert len(one.loss_history) == 24 and one.loss_history == two.loss_history
    with PixelRenderer(pendulum) as r:
        batch = pixel_batch(pendulum, r.render(pendulum.grid((5, 5)).points))
    assert np.array_equal(one.evaluate(batch), two.evaluate(batch))


def test_state_variant(pendulum):
    est = get_plugins().estimator("latent-state").build(pendulum, preset="tiny", seed=0)
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    states = pendulum.grid((5, 5)).points
    v = est.evaluate(StateBatch.from_states(pendulum, states))
    assert v.shape == (25,) and np.all(np.isfinite(v)) and np.all(v >= 0)
    assert "heldout_state_mse" in est.report


@pytest.mark.parametrize("preset", ["seed-cpu", "cpu-whiten"])
def test_variant_presets_take_a_step(pendulum, preset):
    est = LatentEstimator(pendulum, preset=preset, seed=0)
    px = np.random.default_rng(0).integers(0, 255, size=(4, 64, 64, 6), dtype=np.uint8)
    terms = est.model.losses(torch.from_numpy(px), torch.zeros(4, 5), torch.from_numpy(px))
    terms["loss"].backward()
    est.optimizer.step()
    assert np.isfinite(est.evaluate(pixel_batch(pendulum, px))).all()


def test_paper_preset_builds_and_takes_a_training_step_on_cpu(pendulum):
    # the seed's full-size networks (~300M parameters, ~4 GB with Adam's state): slow (~30 s) but it is the
    # only check that the GPU preset still builds
    est = LatentEstimator(pendulum, preset="paper", seed=0)
    assert est.n_parameters > 250_000_000
    px = np.random.default_rng(0).integers(0, 255, size=(2, 64, 64, 6), dtype=np.uint8)
    terms = est.model.losses(torch.from_numpy(px), torch.zeros(2, 5), torch.from_numpy(px))
    terms["loss"].backward()
    est.optimizer.step()
    assert np.isfinite(est.evaluate(pixel_batch(pendulum, px))).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_device(pendulum, grid_pixels):
    est = LatentEstimator(pendulum, preset="tiny", seed=0, device="cuda")
    est.fit(FitContext(scene=pendulum, seed=0, device="cuda", progress=False))
    assert np.isfinite(est.evaluate(pixel_batch(pendulum, grid_pixels))).all()


# ------------------------------------------------------------------------------ the fixed PCA embedding variant
PCA_TINY = {"encoder": "pca", "action_code": "identity", "d_z": 4, "pool": 4}


def test_pca_code_losses_equal_the_pixel_losses(pendulum):
    # training on precomputed codes must optimise exactly the seed's loss on the frames
    est = LatentEstimator(pendulum, preset="tiny", seed=0, **PCA_TINY)
    rng = np.random.default_rng(0)
    with PixelRenderer(pendulum) as r:
        frames = r.render(np.column_stack([rng.uniform(-np.pi, np.pi, 64), rng.uniform(-8, 8, 64)]))
    m = est.model
    kept = m.encoder.fit(m.prep(torch.from_numpy(frames)))
    assert 0 < kept <= 1
    f_t, f_tk = torch.from_numpy(frames[:32]), torch.from_numpy(frames[32:])
    actions = torch.from_numpy(rng.uniform(-1, 1, (32, 5)).astype(np.float32))
    on_frames = m.losses(f_t, actions, f_tk)
    on_codes = m.losses_from_codes(m.codes(f_t), actions, m.codes(f_tk))
    for name in ("obs", "act", "lat", "org", "reg_z", "reg_b", "loss"):
        a, b = float(on_frames[name].detach()), float(on_codes[name].detach())
        assert abs(a - b) <= 1e-3 * max(1.0, abs(a)), (name, a, b)


def test_pca_variant_fits_evaluates_and_round_trips(pendulum, grid_pixels, tmp_path):
    est, _ = fit(pendulum, work_dir=tmp_path, **PCA_TINY)
    assert est.preset.d_b == pendulum.action_dim  # identity action code: b is the action sequence
    assert 0 < est.report["pca_variance_kept"] <= 1
    batch = pixel_batch(pendulum, grid_pixels)
    v = est.evaluate(batch)
    assert np.all(np.isfinite(v)) and np.all(v >= 0) and np.ptp(v) > 0
    fresh = LatentEstimator(pendulum, preset="tiny", seed=0, **PCA_TINY)
    assert not bool(fresh.model.encoder.fitted)
    fresh.load_checkpoint(tmp_path / CHECKPOINT)  # the embedding travels in the checkpoint
    assert np.array_equal(fresh.evaluate(batch), v)
    assert est.loss_history[-1] < est.loss_history[0]


def test_bad_encoder_and_action_code_are_named(pendulum):
    with pytest.raises(ValueError, match="encoder"):
        LatentEstimator(pendulum, preset="tiny", encoder="vit")
    with pytest.raises(ValueError, match="action_code"):
        LatentEstimator(pendulum, preset="tiny", action_code="fourier")
    with pytest.raises(ValueError, match="lr_schedule"):
        LatentEstimator(pendulum, preset="tiny", lr_schedule="warmup")


# ----------------------------------------------------------------------------------- the `learned` preset's terms
def test_isometry_penalty_is_zero_for_an_isometric_map_and_not_otherwise():
    from empbench_latent.model import ISO_STEP, isometry_penalty

    g = torch.Generator().manual_seed(0)
    q, _ = torch.linalg.qr(torch.randn(40, 6, generator=g, dtype=torch.float64))  # orthonormal columns
    z = torch.randn(64, 6, generator=g, dtype=torch.float64)
    v = torch.randn(64, 6, generator=g, dtype=torch.float64)
    v = v / v.norm(dim=1, keepdim=True)
    for c in (1.0, 0.25, 9.0):
        iso = c ** 0.5 * q  # J^T J = c I
        assert float(isometry_penalty(z @ iso.T, (z + ISO_STEP * v) @ iso.T, c)) < 1e-20
        doubled = 2 * iso  # J^T J = 4c I: (4c - c)^2 / c^2 = 9 along every direction
        assert float(isometry_penalty(z @ doubled.T, (z + ISO_STEP * v) @ doubled.T, c)) == pytest.approx(9.0, rel=1e-9)
    squash = torch.diag(torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0, 0.1], dtype=torch.float64))
    aniso = squash @ q.T  # one direction shrunk: not an isometry
    assert float(isometry_penalty(z @ aniso, (z + ISO_STEP * v) @ aniso, 1.0)) > 1e-3


def test_isometry_term_decreases_when_trained(pendulum):
    torch.manual_seed(0)
    est = LatentEstimator(pendulum, preset="tiny", iso_weight=1.0)
    model = est.model
    z = torch.randn(256, model.d_z)
    opt = torch.optim.Adam(model.decoder.parameters(), lr=3e-3)

    def penalty() -> float:
        torch.manual_seed(1)  # the same probe directions before and after
        with torch.no_grad():
            return float(model.isometry_loss(z))

    before = penalty()
    for _ in range(60):
        opt.zero_grad()
        model.isometry_loss(z).backward()
        opt.step()
    assert penalty() < 0.5 * before


def test_learned_preset_terms_and_staged_training(pendulum, grid_pixels):
    """The `learned` form at tiny sizes: the isometry term is in the loss, z's norm regulariser is not, and after
    ``joint_steps`` the encoder and decoder are frozen while the A-network keeps training on their codes."""
    rec = ListRecorder()
    snapshots = {}
    est = LatentEstimator(pendulum, preset="tiny", iso_weight=10.0, reg_z=False, joint_steps=10, blur=1.0,
                          action_code="identity")
    enc = lambda: torch.cat([p.detach().flatten().clone() for p in est.model.encoder.parameters()])  # noqa: E731
    a_net = lambda: torch.cat([p.detach().flatten().clone() for p in est.model.a_net.parameters()])  # noqa: E731
    est.on_step = lambda step: snapshots.setdefault(step, (enc(), a_net()))
    ctx = FitContext(scene=pendulum, seed=0, progress=False, recorder=rec)
    est.fit(ctx)
    steps = PRESETS["tiny"].steps
    assert len(est.loss_history) == steps and set(snapshots) == set(range(1, steps + 1))
    assert not torch.equal(snapshots[1][0], snapshots[10][0])            # trained end to end first
    assert torch.equal(snapshots[10][0], snapshots[steps][0])            # then frozen
    assert not torch.equal(snapshots[10][1], snapshots[steps][1])        # while the A-network goes on
    joint = [vals for step, prefix, vals in rec.scalars if step <= 10 and "latent/iso" in vals]
    assert joint and all(np.isfinite(v["latent/iso"]) for v in joint)
    for vals in joint:  # the loss has the isometry term and no reg_z
        total = (100 * vals["latent/obs"] + 10 * vals["latent/act"] + vals["latent/lat"] + 100 * vals["latent/org"]
                 + vals["latent/reg_b"] + 10.0 * vals["latent/iso"])
        assert vals["latent/loss"] == pytest.approx(total, rel=1e-5)
    values = est.evaluate(pixel_batch(pendulum, grid_pixels))
    assert values.shape == (49,) and np.all(np.isfinite(values)) and np.all(values >= 0)


def test_stochastic_encoder_draws_only_in_training_and_its_loss_decreases(pendulum, grid_pixels):
    """posterior_std > 0: in training the transition sees z + std * eps (a fresh draw per call, so two evaluations of
    the same batch differ), in evaluation the mean (deterministic, and equal to the deterministic model's channel);
    a tiny fit with it still lowers the loss; posterior_std = 0 draws no random number at all."""
    est = LatentEstimator(pendulum, preset="tiny", posterior_std=1.0, encoder="pca-init", iso_weight=1.0,
                          reg_z=False, action_code="identity", joint_steps=10, blur=1.0, steps=60)
    model = est.model
    z = torch.randn(32, model.d_z, generator=torch.Generator().manual_seed(0))
    model.train()
    a, b = model.sample_posterior(z), model.sample_posterior(z)
    assert not torch.equal(a, b)
    assert float((a - z).std()) == pytest.approx(1.0, rel=0.2)  # the fixed posterior's std
    model.eval()
    assert torch.equal(model.sample_posterior(z), z)
    deterministic = LatentEstimator(pendulum, preset="tiny", posterior_std=0.0).model
    deterministic.train()
    state = torch.get_rng_state()
    assert torch.equal(deterministic.sample_posterior(z), z)
    assert torch.equal(torch.get_rng_state(), state)  # no draw: deterministic presets keep their random streams
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    first, last = np.mean(est.loss_history[:5]), np.mean(est.loss_history[-5:])
    assert last < first
    batch = pixel_batch(pendulum, grid_pixels)
    v = est.evaluate(batch)
    assert np.array_equal(v, est.evaluate(batch)) and np.all(np.isfinite(v))


def test_a_network_weight_decay_shrinks_only_the_a_network(pendulum):
    """a_weight_decay > 0 shrinks the A-network's weight matrices relative to the same fit without it (same seed,
    same data, same steps), and with 0 two fits are identical."""
    def fit(wd: float) -> LatentEstimator:
        est = LatentEstimator(pendulum, preset="tiny", observation="state", a_weight_decay=wd, steps=30)
        est.fit(FitContext(scene=pendulum, seed=0, progress=False))
        return est

    def norm(est: LatentEstimator) -> float:
        return float(sum(w.pow(2).sum() for w in est.model.a_net.parameters() if w.ndim > 1))

    plain, again, decayed = fit(0.0), fit(0.0), fit(50.0)
    assert plain.loss_history == again.loss_history
    assert norm(decayed) < 0.9 * norm(plain)
    assert np.all(np.isfinite(decayed.loss_history))


def test_joint_steps_beyond_the_budget_is_refused(pendulum):
    with pytest.raises(ValueError, match="joint_steps"):
        LatentEstimator(pendulum, preset="tiny", joint_steps=10_000)


def test_pca_init_starts_at_the_fixed_embedding_as_an_isometry(pendulum, grid_pixels):
    """encoder="pca-init" starts exactly where the fixed PCA embedding is (codes and reconstructions), and its
    decoder starts as an isometry with c = scale^2, so the isometry term starts at zero; training then moves it."""
    learned = LatentEstimator(pendulum, preset="tiny", encoder="pca-init", d_z=4, iso_weight=1.0)
    fixed = LatentEstimator(pendulum, preset="tiny", encoder="pca", d_z=4)
    frames = torch.from_numpy(grid_pixels)
    x = learned.model.prep(frames)
    assert learned.model.encoder.fit(x, learned.model.decoder) == pytest.approx(fixed.model.encoder.fit(x), rel=1e-9)
    with torch.no_grad():
        z = learned.model.encode(x)
        torch.testing.assert_close(z, fixed.model.encode(x), rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(learned.model.decode(z), fixed.model.decode(z), rtol=1e-4, atol=1e-5)
        assert learned.model.iso_target() == pytest.approx(float(fixed.model.encoder.scale) ** 2)
        assert float(learned.model.isometry_loss(z)) < 1e-6
    assert sum(t.numel() for t in learned.model.encoder.parameters()) > 0  # learned, not fixed


@pytest.mark.parametrize("overrides", [{}, {"encoder": "pca-init", "blur": 1.0, "iso_weight": 10.0, "d_z": 4}],
                         ids=["cnn", "pca-init"])
def test_frames_prepared_once_train_exactly_as_frames_prepared_per_batch(pendulum, monkeypatch, overrides):
    """End-to-end training from pixels pools and blurs every frame once instead of once per batch: the same loss
    at every step and the same landscape, to the bit (the prepared frames are the same floats)."""
    import empbench_latent.estimator as latent_estimator

    def run(budget):
        monkeypatch.setattr(latent_estimator, "PREPARED_FRAMES_BUDGET", budget)
        est = LatentEstimator(pendulum, preset="tiny", **overrides)
        data = {}
        real = est._prepared_frames
        est._prepared_frames = lambda d: data.setdefault("prepared", real(d))  # type: ignore[method-assign]
        est.fit(FitContext(scene=pendulum, seed=0, progress=False))
        return est, "prepared" in data

    budget = latent_estimator.PREPARED_FRAMES_BUDGET
    per_batch, used = run(0)
    assert not used
    once, used = run(budget)
    assert used
    assert once.loss_history == per_batch.loss_history
    for a, b in zip(once.model.state_dict().values(), per_batch.model.state_dict().values()):
        assert torch.equal(a, b)


def test_a_network_ensemble_heads_train_apart_and_the_channel_is_their_mean(pendulum, grid_pixels):
    """``a_heads``: independently initialised A-networks trained on the same batches, each on its own loss; the
    channel evaluated is their mean A(z) (checked against the heads computed one by one), and one head is the
    plain A-network (the same parameters and losses as without the option)."""
    from empbench.learning.nn import HeadsMLP

    heads = LatentEstimator(pendulum, preset="tiny", a_heads=3, a_net=(8,))
    assert isinstance(heads.model.a_net, HeadsMLP)
    w0 = heads.model.a_net.weights[0].detach()
    assert not torch.equal(w0[0], w0[1])  # own initialisations
    heads.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert heads.loss_history[-1] < heads.loss_history[0]
    x = heads.model.prep(torch.from_numpy(grid_pixels[:5]))
    with torch.no_grad():
        z = heads.model.encode(x)
        A_mean = heads.model.transition(z)[0]
        A_heads = heads.model.head_transitions(z)[0].view(3, 5, *A_mean.shape[1:])
        torch.testing.assert_close(A_mean, A_heads.mean(0))
        assert float((A_heads[0] - A_heads[1]).abs().max()) > 1e-3  # still apart after training
        # each head on its own: head 0's A from its own weights, as a plain MLP would compute it
        h = z
        for i, (w, b) in enumerate(zip(heads.model.a_net.weights, heads.model.a_net.biases)):
            h = h @ w[0] + b[0]
            h = torch.relu(h) if i < len(heads.model.a_net.weights) - 1 else h
        torch.testing.assert_close(h[:, :A_mean.shape[1] * A_mean.shape[2]].reshape(A_heads[0].shape), A_heads[0])
    one = LatentEstimator(pendulum, preset="tiny")
    plain = LatentEstimator(pendulum, preset="tiny", a_heads=1)
    assert [t.shape for t in one.model.parameters()] == [t.shape for t in plain.model.parameters()]
    with pytest.raises(ValueError, match="a_heads"):
        LatentEstimator(pendulum, preset="tiny", a_heads=2, cov="diag")


def test_a_checkpoint_from_before_an_architecture_field_loads_as_its_default(pendulum):
    """Checkpoints written before ``a_heads`` existed (the committed runs' estimators) carry no such field: it means
    the field's default, one head, so they load into a one-head preset and are refused by an ensemble."""
    from empbench.learning.checkpoints import CheckpointError, check_identity

    est = LatentEstimator(pendulum, preset="tiny")
    stored = dataclasses.asdict(est.preset)
    del stored["a_heads"]
    meta = {"estimator": "latent", "observation": "pixels", "preset": json.dumps(stored)}
    check_identity("old.safetensors", meta, estimator="latent", observation="pixels", preset=est.preset,
                   arch_fields=LatentEstimator.arch_fields)
    ensemble = LatentEstimator(pendulum, preset="tiny", a_heads=2).preset
    with pytest.raises(CheckpointError, match="a_heads"):
        check_identity("old.safetensors", meta, estimator="latent", observation="pixels", preset=ensemble,
                       arch_fields=LatentEstimator.arch_fields)


@pytest.mark.parametrize("heads", [1, 2])
def test_a_network_activation_is_the_presets(pendulum, heads):
    """``a_activation``: the A-network's hidden nonlinearity, for one head and for an ensemble (a smooth one makes
    A(z) smooth in z; ReLU's is piecewise linear); it trains; an unknown name is refused with the choices."""
    est = LatentEstimator(pendulum, preset="tiny", a_activation="silu", a_heads=heads)
    assert any(isinstance(m, torch.nn.SiLU) for m in est.model.a_net.modules())
    assert not any(isinstance(m, torch.nn.ReLU) for m in est.model.a_net.modules())
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert est.loss_history[-1] < est.loss_history[0]
    with pytest.raises(ValueError, match="activation must be one of"):
        LatentEstimator(pendulum, preset="tiny", a_activation="gelu6")


def test_collection_starts_from_the_presets_reset_box(pendulum):
    """``reset_low`` / ``reset_high`` widen (or narrow) where collection starts, here the velocity beyond the
    grid's edge; a box of the wrong size is refused by name."""
    from empbench.sim.collect import collect

    est = LatentEstimator(pendulum, preset="tiny", reset_low=(-3.1416, -10.0), reset_high=(3.1416, 10.0))
    box = est._reset_box()
    data = collect(pendulum, 400, 1, seed=0, pixels=False, progress=False, reset=box)
    starts = data.states[:, 0]
    assert np.all(np.abs(starts[:, 1]) <= 10.0) and np.mean(np.abs(starts[:, 1]) > 8.0) > 0.1
    assert LatentEstimator(pendulum, preset="tiny")._reset_box() is None
    from empbench.contract.spec import Box
    with pytest.raises(ValueError, match="reset must be a box of 2 components"):
        collect(pendulum, 4, 1, pixels=False, progress=False, reset=Box(np.zeros(3), np.ones(3)))


@pytest.mark.parametrize("heads", [1, 2])
def test_gram_batch_takes_the_term_over_the_batch_first_samples(pendulum, heads):
    from empbench_latent.model import gram_roughness

    est = LatentEstimator(pendulum, preset="tiny", encoder="pca", d_z=4, gram_smooth_weight=1.0, a_heads=heads)
    g = torch.Generator().manual_seed(1)
    codes_t, codes_tk, nxt = (torch.randn(16, 5, generator=g) for _ in range(3))
    actions = torch.rand(16, pendulum.action_dim, generator=g) * 2 - 1
    whole = est.model.losses_from_codes(codes_t, actions, codes_tk, next_codes=nxt)
    first = est.model.losses_from_codes(codes_t, actions, codes_tk, next_codes=nxt[:6])
    A = est.model.head_transitions(codes_t[:, :-1])[0].view(heads, 16, 4, -1)
    A_next = est.model.head_transitions(nxt[:6, :-1])[0]
    expected = gram_roughness(A[:, :6].flatten(0, 1), A_next)
    assert torch.allclose(first["smooth"], expected) and not torch.allclose(first["smooth"], whole["smooth"])
    assert torch.equal(first["lat"], whole["lat"])  # the other terms still see the whole batch


def test_gram_batch_of_the_whole_batch_is_the_default_and_bad_sizes_are_refused(pendulum):
    runs = [LatentEstimator(pendulum, preset="tiny", encoder="pca", d_z=4, gram_smooth_weight=1.0, gram_batch=g)
            for g in (None, 16)]
    for est in runs:
        est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert runs[0].loss_history == runs[1].loss_history
    for bad in (0, 17):
        with pytest.raises(ValueError, match="gram_batch must be in"):
            LatentEstimator(pendulum, preset="tiny", gram_smooth_weight=1.0, gram_batch=bad)


def test_gram_roughness_is_rotation_invariant_decreases_when_trained_and_joins_the_code_loss(pendulum):
    """``gram_smooth_weight``: the change of A^T A over one control step. Zero for channels that differ by a
    rotation of the latent space; training the A-network on it lowers it; in a fit it is logged, and in the loss,
    only once training runs on frozen codes."""
    from empbench_latent.model import gram_roughness

    g = torch.Generator().manual_seed(0)
    A = torch.randn(6, 8, 3, generator=g, dtype=torch.float64)
    Q = torch.linalg.qr(torch.randn(8, 8, generator=g, dtype=torch.float64))[0]
    assert float(gram_roughness(A, Q @ A)) < 1e-20
    assert float(gram_roughness(A, 2 * A)) > 1.0

    est = LatentEstimator(pendulum, preset="tiny", encoder="pca", d_z=4, gram_smooth_weight=1.0)
    z, z_next = torch.randn(64, 4, generator=g), torch.randn(64, 4, generator=g)
    opt = torch.optim.Adam(est.model.a_net.parameters(), lr=1e-2)
    first = None
    for _ in range(50):
        loss = gram_roughness(est.model.transition(z)[0], est.model.transition(z_next)[0])
        first = float(loss) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss) < 0.5 * first

    rec = ListRecorder()
    est.fit(FitContext(scene=pendulum, seed=0, progress=False, recorder=rec))
    logged = [vals for _, _, vals in rec.scalars if "latent/smooth" in vals]
    assert logged and all(np.isfinite(v["latent/smooth"]) for v in logged)
    for vals in logged:
        total = (100 * vals["latent/obs"] + 10 * vals["latent/act"] + vals["latent/lat"] + 100 * vals["latent/org"]
                 + vals["latent/reg_b"] + vals["latent/reg_z"] + 1.0 * vals["latent/smooth"])
        assert vals["latent/loss"] == pytest.approx(total, rel=1e-5)
    plain = LatentEstimator(pendulum, preset="tiny", encoder="pca", d_z=4)
    plain.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert plain.loss_history != est.loss_history
