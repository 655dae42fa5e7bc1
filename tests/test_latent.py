"""The latent water-filling estimator plugin (tiny presets: seconds)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

import empbench  # noqa: F401
from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import FitContext, ObservationNotGranted, StateBatch
from empbench.contract.registry import get_plugins
from empbench.running.encoders import EncoderService
from empbench.sim.envs import PixelRenderer
from empbench_latent.estimator import CHECKPOINT, FIGURE, LatentEstimator
from empbench_latent.presets import INFO, PRESETS, STATE_PRESETS


class ListRecorder:
    def __init__(self):
        self.scalars, self.images = [], []

    def log_scalars(self, step, values, *, prefix="train"):
        self.scalars.append((step, prefix, dict(values)))

    def log_image(self, path, image):
        self.images.append((path, image))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(**fields):
    """The tiny preset with some fields changed (a preset, not the ``encoder=`` override of the factory)."""
    return dataclasses.replace(PRESETS["tiny"], **fields)


# the fixed pca encoder at tiny sizes, and the learned encoder (joint steps, then frozen) with its warm start
PCA_TINY = dict(encoder="pca", trunk="none", action_code="identity", d_z=4, pool=4)
LEARNED_TINY = dict(encoder="learned", trunk="none", warm_start=True, action_code="identity", d_z=4, pool=4,
                    blur=1.0, iso_weight=10.0, reg_z=False, joint_steps=10, encoder_lr=1e-3)


@pytest.fixture(scope="module")
def grid_pixels(pendulum):
    with PixelRenderer(pendulum) as r:
        return r.render(pendulum.grid((7, 7)).points)


def pixel_batch(scene, pixels):
    return StateBatch.from_pixels(scene, pixels)


def fit(scene, *, seed=0, work_dir=None, observation="pixels", recorder=None, preset=None, encoders=None,
        **overrides):
    est = LatentEstimator(scene, preset=preset or "tiny", seed=seed, observation=observation, **overrides)
    ctx = FitContext(scene=scene, seed=seed, work_dir=work_dir, progress=False, encoders=encoders)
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


def test_plugin_is_registered_with_tiers_and_the_learned_encoder():
    plugins = get_plugins()
    assert "latent" not in plugins.failures
    info = plugins.estimator("latent")
    assert info.observation == "pixels" and not info.needs_simulator and info.takes_encoder
    assert set(info.presets) == set(PRESETS) == set(INFO)
    # the fixed embedding from pixels, the seed's form from the state
    assert info.default_preset == "rollout" and PRESETS[info.default_preset].encoder == "pca"
    assert info.channel("rollout") == "alphabet"  # read out over a held alphabet: scored against that truth
    assert info.preset("tiny").tier == "smoke-test" and info.channel("cpu-pca") == "gaussian"
    assert sum(p.tier == "recommended" for p in info.preset_info) <= 4
    state = plugins.estimator("latent-state")
    assert state.observation == "state" and state.default_preset == "cpu" and set(state.presets) == set(STATE_PRESETS)
    assert plugins.encoder("learned").plugin == "latent" and plugins.encoder("learned").observation == "pixels"


def test_factory_builds_through_plugin_system(pendulum):
    est = get_plugins().estimator("latent").build(pendulum, preset="tiny", seed=1)
    assert isinstance(est, LatentEstimator) and est.observation == "pixels"
    # without a preset the class picks its observation's default, as the registry does
    assert LatentEstimator(pendulum).preset.name == "rollout"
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
    other, _ = fit(pendulum, seed=123)
    batch = pixel_batch(pendulum, grid_pixels)
    assert not np.array_equal(other.evaluate(batch), est.evaluate(batch))
    fresh = LatentEstimator(pendulum, preset="tiny", seed=123)
    with pytest.raises(ValueError, match="not fitted"):
        fresh.evaluate(batch)
    fresh.load_checkpoint(path)
    assert np.array_equal(fresh.evaluate(batch), est.evaluate(batch))
    wrong = LatentEstimator(pendulum, preset="cpu-pca", seed=0)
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
    for name, p in {**PRESETS, **STATE_PRESETS}.items():
        assert p.seconds is None, name
        trains = p.steps > 0 or (p.readout == "alphabet" and p.head_steps > 0)  # a model, or a head on fixed codes
        assert trains and p.threads in (None, 1, 2), name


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


@pytest.mark.parametrize("preset", ["learned-smooth-6400", "cpu-pca"])
def test_fit_is_the_same_on_one_and_two_threads(pendulum, preset):
    # `empbench run --threads 2` is a speed setting: on the fixed-embedding and learned presets (PCA-started
    # encoder, MLP A-network on codes, the Gram term) the whole fit, collection rendered on two threads included,
    # must repeat to the bit. At the presets' own layer widths and batch sizes, where the BLAS splits the work
    # across threads. (The CNN presets' convolutions do not.)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            est = LatentEstimator(pendulum, preset=preset, seed=1, n_trajectories=24, steps=24,
                                  **({"joint_steps": 12} if preset != "cpu-pca" else {}), checkpoint_every=10**6)
            est.fit(FitContext(scene=pendulum, seed=1, progress=False, threads=threads,
                               encoders=EncoderService(use_cache=False)))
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
    assert est.preset.encoder == "identity" and est.preset.trunk == "mlp"
    assert np.isfinite(est.report["heldout_latent_mse"])


def test_paper_preset_builds_and_takes_a_training_step_on_cpu(pendulum):
    # the seed's full-size networks (~300M parameters, ~4 GB with Adam's state): slow (~30 s) but it is the
    # only check that the GPU preset still builds
    est = LatentEstimator(pendulum, preset="paper", seed=0)
    model = est.build()
    assert est.n_parameters > 250_000_000
    px = np.random.default_rng(0).integers(0, 255, size=(2, 64, 64, 6), dtype=np.uint8)
    x = model.prep(torch.from_numpy(px))
    terms = model.losses(x, torch.zeros(2, 5), x)
    terms["loss"].backward()
    est.optimizer.step()
    assert np.isfinite(est.evaluate(pixel_batch(pendulum, px))).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_device(pendulum, grid_pixels):
    est = LatentEstimator(pendulum, preset="tiny", seed=0, device="cuda")
    est.fit(FitContext(scene=pendulum, seed=0, device="cuda", progress=False))
    assert np.isfinite(est.evaluate(pixel_batch(pendulum, grid_pixels))).all()


def test_a_missing_cuda_device_is_one_clear_error(pendulum):
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    with pytest.raises(EmpbenchError, match="--device 'cuda'.*run with --device cpu"):
        LatentEstimator(pendulum, preset="tiny", device="cuda")


# ------------------------------------------------------------------------------ the fixed pca encoder
def test_pca_variant_fits_evaluates_and_round_trips(pendulum, grid_pixels, tmp_path):
    est, ctx = fit(pendulum, work_dir=tmp_path, preset=tiny(**PCA_TINY))
    assert est.preset.d_b == pendulum.action_dim  # identity action code: b is the action sequence
    assert 0 < est.report["pca_variance_kept"] <= 1
    # the encoder's data is the estimator's own (the same spec): collected once, counted once
    assert ctx.transitions == PRESETS["tiny"].n_trajectories * PRESETS["tiny"].steps_per_trajectory
    batch = pixel_batch(pendulum, grid_pixels)
    v = est.evaluate(batch)
    assert np.all(np.isfinite(v)) and np.all(v >= 0) and np.ptp(v) > 0
    assert est.fused_pca_map() is not None  # evaluated through the folded embedding
    fresh = LatentEstimator(pendulum, preset=tiny(**PCA_TINY), seed=0)
    fresh.load_checkpoint(tmp_path / CHECKPOINT)  # the embedding travels in the checkpoint
    assert np.array_equal(fresh.evaluate(batch), v)
    assert est.loss_history[-1] < est.loss_history[0]


def test_the_code_loss_counts_prediction_errors_as_pixel_distances(pendulum, grid_pixels):
    """On frozen codes the predicted-image term is metric * ||z' - pred||^2; for the pca encoder (whose decoder
    is an isometry onto its subspace, scale^2 the metric) that is the pixel distance of the decoded codes."""
    est, _ = fit(pendulum, preset=tiny(**PCA_TINY))
    enc = est.encoder
    g = torch.Generator().manual_seed(0)
    z_t, z_tk = torch.randn(8, 4, generator=g), torch.randn(8, 4, generator=g)
    actions = torch.rand(8, pendulum.action_dim, generator=g) * 2 - 1
    terms = est.model.losses_from_codes(z_t, actions, z_tk, metric=enc.metric)
    A, c = est.model.transition(z_t)
    pred = est.model.predict(A, est.model.encode_actions(actions), c)
    pixels = (enc.decode(pred) - enc.decode(z_tk)).pow(2).flatten(1).sum(1).mean()
    assert float(terms["org"].detach()) == pytest.approx(float(pixels.detach()), rel=1e-4)


def test_bad_encoder_action_code_and_schedule_are_named(pendulum):
    with pytest.raises(EmpbenchError, match="encoder 'vit'"):
        LatentEstimator(pendulum, preset="tiny", encoder="vit")
    with pytest.raises(ValueError, match="action_code"):
        LatentEstimator(pendulum, preset="tiny", action_code="fourier").build()
    with pytest.raises(ValueError, match="lr_schedule"):
        LatentEstimator(pendulum, preset="tiny", lr_schedule="warmup")
    with pytest.raises(ValueError, match="trunk 'cnn'"):
        LatentEstimator(pendulum, preset=tiny(encoder="pca"))


# ----------------------------------------------------------------------------------- the learned encoder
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


def test_the_learned_encoder_trains_end_to_end_then_the_readout_continues_on_its_frozen_codes(pendulum, grid_pixels):
    """The learned encoder's fit is the preset's first ``joint_steps`` (the isometry term in the loss, z's norm
    regulariser not); with ``warm_start`` the readout continues that training on the frozen codes: the encoder
    stops moving while the A-network goes on, and the loss history is one history of ``steps`` steps."""
    rec = ListRecorder()
    est, _ = fit(pendulum, preset=tiny(**LEARNED_TINY), recorder=rec)
    steps = PRESETS["tiny"].steps
    assert len(est.loss_history) == steps and est.report["train_steps"] == steps
    trained = est.model.encoder.proj.weight
    frozen = est.encoder.model.encoder.proj.weight  # the encoder as its fit left it, after joint_steps
    assert torch.equal(trained, frozen)
    joint = [vals for step, prefix, vals in rec.scalars if step <= 10 and "latent/iso" in vals]
    assert joint and all(np.isfinite(v["latent/iso"]) for v in joint)
    for vals in joint:  # the loss has the isometry term and no reg_z
        total = (100 * vals["latent/obs"] + 10 * vals["latent/act"] + vals["latent/lat"] + 100 * vals["latent/org"]
                 + vals["latent/reg_b"] + 10.0 * vals["latent/iso"])
        assert vals["latent/loss"] == pytest.approx(total, rel=1e-5)
    assert not any("latent/iso" in vals for step, _, vals in rec.scalars if step > 10)  # on codes from there
    values = est.evaluate(pixel_batch(pendulum, grid_pixels))
    assert values.shape == (49,) and np.all(np.isfinite(values)) and np.all(values >= 0)


def test_the_learned_encoder_starts_at_the_pca_embedding_as_an_isometry(pendulum, grid_pixels):
    """The learned encoder starts exactly where the fixed pca embedding of the same frames is (codes and
    reconstructions), and its decoder starts as an isometry with c = scale^2, so the isometry term starts at 0."""
    import types

    from empbench.learning.nn import PCAEncoder
    from empbench_latent.model import ISO_STEP, isometry_penalty

    model = LatentEstimator(pendulum, preset=tiny(**LEARNED_TINY)).build()
    x = model.prep(torch.from_numpy(grid_pixels))
    pca = PCAEncoder(types.SimpleNamespace(d_z=4, pool=4, blur=1.0), 6, 64)
    assert model.encoder.fit(x, model.decoder) == pytest.approx(pca.fit(x), rel=1e-9)
    with torch.no_grad():
        z = model.encode(x)
        torch.testing.assert_close(z, pca(x), rtol=1e-4, atol=1e-4)
        exact = (pca.mean + pca.scale * z @ pca.components.T).view(-1, 6, 16, 16)
        torch.testing.assert_close(model.decode(z), exact, rtol=1e-4, atol=1e-5)
        assert model.iso_target() == pytest.approx(float(pca.scale) ** 2)
        v = torch.nn.functional.normalize(torch.randn_like(z), dim=1)
        assert float(isometry_penalty(model.decode(z), model.decode(z + ISO_STEP * v), model.iso_target())) < 1e-6
    assert sum(t.numel() for t in model.encoder.parameters()) > 0  # learned, not fixed


def test_another_estimator_on_the_fitted_learned_encoder_loads_it_instead_of_fitting(pendulum):
    """The learned encoder is a component: fitted once per scene, settings and seed, then loaded (the service
    says so), and the data it was fitted on is counted in the second estimator's transitions."""
    from empbench_latent.presets import LEARNED_FIELDS

    service = EncoderService()
    est, _ = fit(pendulum, preset=tiny(**LEARNED_TINY), encoders=service)
    assert [u["source"] for u in service.used] == ["fit"]
    settings = {f: getattr(est.preset, f) for f in LEARNED_FIELDS}
    second = EncoderService()
    ctx = FitContext(scene=pendulum, seed=0, progress=False, encoders=second)
    codes = second.get("learned", ctx, settings=settings)
    assert [u["source"] for u in second.used] == ["cache"] and second.used[0]["key"] == service.used[0]["key"]
    assert ctx.transitions == PRESETS["tiny"].n_trajectories * PRESETS["tiny"].steps_per_trajectory
    frames = np.zeros((2, 64, 64, 6), dtype=np.uint8)
    assert np.array_equal(codes.encode(frames), est.encoder.encode(frames))


def test_joint_steps_beyond_the_budget_is_refused(pendulum):
    with pytest.raises(ValueError, match="joint_steps"):
        LatentEstimator(pendulum, preset=tiny(**{**LEARNED_TINY, "joint_steps": 10_000}))
    with pytest.raises(ValueError, match="warm_start"):
        LatentEstimator(pendulum, preset=tiny(**{**PCA_TINY, "warm_start": True}))


@pytest.mark.parametrize("fields", [{}, LEARNED_TINY], ids=["cnn", "learned"])
def test_frames_prepared_once_train_exactly_as_frames_prepared_per_batch(pendulum, monkeypatch, fields):
    """End-to-end training from pixels pools and blurs every frame once instead of once per batch: the same loss
    at every step and the same landscape, to the bit (the prepared frames are the same floats)."""
    from empbench_latent import learned

    def run(budget):
        monkeypatch.setattr(learned, "PREPARED_FRAMES_BUDGET", budget)
        return fit(pendulum, preset=tiny(**fields), encoders=EncoderService(use_cache=False))[0]

    per_batch = run(0)
    once = run(learned.PREPARED_FRAMES_BUDGET)
    assert once.loss_history == per_batch.loss_history
    for a, b in zip(once.model.state_dict().values(), per_batch.model.state_dict().values()):
        assert torch.equal(a, b)


def test_a_checkpoint_from_before_an_architecture_field_loads_as_its_default(pendulum):
    """A checkpoint written before an architecture field existed carries no such field: it means the field's
    default, so it loads into a preset with the default and is refused by one without."""
    from empbench.learning.checkpoints import CheckpointError, check_identity

    est = LatentEstimator(pendulum, preset="tiny")
    stored = dataclasses.asdict(est.preset)
    del stored["offset"]
    meta = {"estimator": "latent", "observation": "pixels", "preset": json.dumps(stored)}
    check_identity("old.safetensors", meta, estimator="latent", observation="pixels", preset=est.preset,
                   arch_fields=LatentEstimator.arch_fields)
    other = LatentEstimator(pendulum, preset="tiny", offset=False).preset
    with pytest.raises(CheckpointError, match="offset"):
        check_identity("old.safetensors", meta, estimator="latent", observation="pixels", preset=other,
                       arch_fields=LatentEstimator.arch_fields)


# -------------------------------------------------------------------------------------- the Gram-smoothness term
def test_gram_batch_takes_the_term_over_the_batch_first_samples(pendulum):
    from empbench_latent.model import gram_roughness

    est = LatentEstimator(pendulum, preset=tiny(**PCA_TINY, gram_smooth_weight=1.0))
    model = est.build(4)
    g = torch.Generator().manual_seed(1)
    z_t, z_tk, nxt = (torch.randn(16, 4, generator=g) for _ in range(3))
    actions = torch.rand(16, pendulum.action_dim, generator=g) * 2 - 1
    whole = model.losses_from_codes(z_t, actions, z_tk, metric=1.0, next_codes=nxt)
    first = model.losses_from_codes(z_t, actions, z_tk, metric=1.0, next_codes=nxt[:6])
    expected = gram_roughness(model.transition(z_t)[0][:6], model.transition(nxt[:6])[0])
    assert torch.allclose(first["smooth"], expected) and not torch.allclose(first["smooth"], whole["smooth"])
    assert torch.equal(first["lat"], whole["lat"])  # the other terms still see the whole batch


def test_gram_batch_of_the_whole_batch_is_the_default_and_bad_sizes_are_refused(pendulum):
    runs = [fit(pendulum, preset=tiny(**PCA_TINY, gram_smooth_weight=1.0, gram_batch=g))[0] for g in (None, 16)]
    assert runs[0].loss_history == runs[1].loss_history
    for bad in (0, 17):
        with pytest.raises(ValueError, match="gram_batch must be in"):
            LatentEstimator(pendulum, preset="tiny", gram_smooth_weight=1.0, gram_batch=bad)


def test_gram_roughness_is_rotation_invariant_decreases_when_trained_and_joins_the_code_loss(pendulum):
    """``gram_smooth_weight``: the change of A^T A over one control step. Zero for channels that differ by a
    rotation of the latent space; training the A-network on it lowers it; in a fit on frozen codes it is logged
    and in the loss."""
    from empbench_latent.model import gram_roughness

    g = torch.Generator().manual_seed(0)
    A = torch.randn(6, 8, 3, generator=g, dtype=torch.float64)
    Q = torch.linalg.qr(torch.randn(8, 8, generator=g, dtype=torch.float64))[0]
    assert float(gram_roughness(A, Q @ A)) < 1e-20
    assert float(gram_roughness(A, 2 * A)) > 1.0

    est = LatentEstimator(pendulum, preset=tiny(**PCA_TINY, gram_smooth_weight=1.0))
    model = est.build(4)
    z, z_next = torch.randn(64, 4, generator=g), torch.randn(64, 4, generator=g)
    opt = torch.optim.Adam(model.a_net.parameters(), lr=1e-2)
    first = None
    for _ in range(50):
        loss = gram_roughness(model.transition(z)[0], model.transition(z_next)[0])
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.5 * first

    rec = ListRecorder()
    est, _ = fit(pendulum, preset=tiny(**PCA_TINY, gram_smooth_weight=1.0), recorder=rec)
    logged = [vals for _, _, vals in rec.scalars if "latent/smooth" in vals]
    assert logged and all(np.isfinite(v["latent/smooth"]) for v in logged)
    for vals in logged:
        total = (100 * vals["latent/obs"] + 10 * vals["latent/act"] + vals["latent/lat"] + 100 * vals["latent/org"]
                 + vals["latent/reg_b"] + vals["latent/reg_z"] + 1.0 * vals["latent/smooth"])
        assert vals["latent/loss"] == pytest.approx(total, rel=1e-5)
    plain, _ = fit(pendulum, preset=tiny(**PCA_TINY))
    assert plain.loss_history != est.loss_history
