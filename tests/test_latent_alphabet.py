"""The latent estimator's alphabet readout (readout="alphabet"): a head nonlinear in the actions on the frozen codes,
read out by Blahut-Arimoto over the scene's action alphabet (tiny sizes: seconds)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import empbench  # noqa: F401
from empbench.contract.estimator import FitContext, StateBatch
from empbench.learning.checkpoints import CheckpointError
from empbench.maths.alphabets import AlphabetTooLarge
from empbench.maths.channel import gaussian_mixture_capacity
from empbench.sim.envs import PixelRenderer
from empbench.suite import truth
from empbench_latent.alphabet import (
    AlphabetHead,
    ControlAffineHead,
    OneStepHead,
    alphabet_capacity,
    alphabet_information,
    fit_head,
    readout_alphabet,
)
from empbench_latent.estimator import CHECKPOINT, LatentEstimator

pytestmark = pytest.mark.usefixtures("one_torch_thread")
HEAD = {"readout": "alphabet", "head_steps": 60, "head_hidden": (32,), "head_batch": 64, "alphabet_levels": 2}


@pytest.fixture(scope="module")
def grid_pixels(pendulum):
    with PixelRenderer(pendulum) as r:
        return r.render(pendulum.grid((5, 5)).points)


class ListRecorder:
    def __init__(self):
        self.scalars = []

    def log_scalars(self, step, values, *, prefix="train"):
        self.scalars.append((step, dict(values)))

    def log_image(self, path, image):
        pass


@pytest.fixture(scope="module")
def fitted(pendulum, tmp_path_factory):
    work = tmp_path_factory.mktemp("alphabet")
    est = LatentEstimator(pendulum, preset="tiny", **HEAD)
    rec = ListRecorder()
    est.fit(FitContext(scene=pendulum, seed=0, work_dir=work, progress=False, recorder=rec))
    return est, work, rec


def test_the_head_trains_after_the_seeds_model_and_leaves_it_as_it_was(fitted, pendulum):
    est, _, rec = fitted
    plain = LatentEstimator(pendulum, preset="tiny")
    plain.fit(FitContext(scene=pendulum, seed=0, progress=False))
    # the seed's networks, and their training, are the same to the bit with or without the head
    mine = {k: v for k, v in est.model.state_dict().items() if not k.startswith("alphabet_head.")}
    theirs = plain.model.state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)
    assert est.loss_history == plain.loss_history
    head_losses = [v["latent/alphabet_head"] for step, v in rec.scalars if "latent/alphabet_head" in v]
    assert len(head_losses) >= 5 and np.mean(head_losses[-2:]) < head_losses[0]  # it learned something
    assert int(est.model.alphabet_head.steps_done) == HEAD["head_steps"]
    r = est.report
    assert r["alphabet_sequences"] == 2**5
    assert np.isfinite(r["alphabet_head_heldout_rel_mse"]) and r["alphabet_head_seconds"] >= 0


def test_evaluate_is_the_lower_bound_of_the_heads_alphabet_channel(fitted, pendulum, grid_pixels):
    est, _, _ = fitted
    values = est.evaluate(StateBatch.from_pixels(pendulum, grid_pixels))
    lower, upper = est.alphabet_bounds(grid_pixels)
    assert np.array_equal(values, lower) and np.all(lower <= upper + 1e-12)
    assert np.all(values >= 0) and np.all(values <= math.log(32) + 1e-9)
    # by hand: the head's predicted codes of every sequence, and their mixture capacity with unit noise
    m = est.model
    with torch.no_grad():
        z = m.encode(m.prep(torch.from_numpy(grid_pixels[:3])))
        a = m.scale_actions(torch.from_numpy(est.alphabet.astype(np.float32)))
        means = torch.stack([m.alphabet_head(zi.expand(len(a), -1), a) for zi in z]).double().numpy()
    res = gaussian_mixture_capacity(means, 1.0, tol=est.preset.alphabet_tol, mc_samples=None)
    assert np.allclose(values[:3], res.lower, atol=1e-9)


def test_a_checkpoint_restores_the_head_and_a_water_filling_one_is_refused(fitted, pendulum, grid_pixels):
    est, work, _ = fitted
    again = LatentEstimator(pendulum, preset="tiny", **HEAD)
    again.load_checkpoint(work / CHECKPOINT)
    batch = StateBatch.from_pixels(pendulum, grid_pixels)
    assert np.array_equal(again.evaluate(batch), est.evaluate(batch))
    # resumed from its work folder, the fit trains nothing more and gives the same landscape
    resumed = LatentEstimator(pendulum, preset="tiny", **HEAD)
    resumed.fit(FitContext(scene=pendulum, seed=0, work_dir=work, progress=False))
    assert np.array_equal(resumed.evaluate(batch), est.evaluate(batch))
    plain = LatentEstimator(pendulum, preset="tiny")
    with pytest.raises(CheckpointError, match="readout"):
        plain.load_checkpoint(work / CHECKPOINT)


class ShiftHead(AlphabetHead):
    """A head whose prediction is z + gain * (the scaled actions, zero-padded to d_z): a known channel."""

    def __init__(self, d_z: int, action_dim: int, gain: float) -> None:
        super().__init__(d_z, action_dim, (4,))
        self.gain = gain

    def forward(self, z, a):
        return z + self.gain * torch.nn.functional.pad(a, (0, z.shape[1] - a.shape[1]))


def test_the_readout_takes_the_noise_as_a_variance_and_counts_distinguishable_outcomes():
    alphabet = torch.tensor([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
    z = torch.zeros(2, 3)
    # outcomes 2 apart along each axis: with noise variance 4 (std 2) the channel is that of std 2, not of std 4
    # (a variance taken for a std) nor of std 1/2 (1/sigma where sigma^2 is right)
    head = ShiftHead(3, 2, 1.0)
    lower, upper = alphabet_capacity(head, z, alphabet, 4.0, tol=1e-6)
    means = (z[:1, None, :] + torch.nn.functional.pad(alphabet, (0, 1))[None]).double().numpy()
    for sigma, same in ((2.0, True), (4.0, False), (0.5, False)):
        ref = gaussian_mixture_capacity(means, sigma, tol=1e-6, mc_samples=None)
        assert np.allclose(lower, ref.lower[0], atol=1e-9) == same, sigma
    # far-apart outcomes: every sequence is distinguishable, ln 4; actions without effect: nothing
    far, _ = alphabet_capacity(ShiftHead(3, 2, 1e3), z, alphabet, 1.0, tol=1e-6)
    none, _ = alphabet_capacity(ShiftHead(3, 2, 0.0), z, alphabet, 1.0, tol=1e-6)
    assert np.allclose(far, math.log(4), atol=1e-6) and np.allclose(none, 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="variance"):
        alphabet_capacity(head, z, alphabet, 0.0, tol=1e-6)


def test_the_mc_readout_is_the_channels_information_where_the_lower_bound_is_loose():
    """Four outcomes 2 apart in a plane at noise variance 1, half overlapping: the channel's capacity by quadrature
    (empbench.suite.truth) lies above the pairwise lower bound, and I(q) by Monte Carlo finds it."""
    alphabet = torch.tensor([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
    z = torch.zeros(3, 2)
    head = ShiftHead(2, 2, 1.0)
    lower, upper = alphabet_capacity(head, z, alphabet, 1.0, tol=1e-6)
    value = alphabet_information(head, z, alphabet, 1.0, tol=1e-6, mc_samples=4096)
    exact, _ = truth.alphabet_capacity(alphabet.double().numpy(), 1.0)
    assert np.all(lower <= value + 1e-12) and np.all(value <= upper + 1e-12)
    assert exact - lower[0] > 0.1  # the bound is loose here ...
    assert np.allclose(value, exact, atol=0.02)  # ... and the estimate is not
    assert np.array_equal(value, alphabet_information(head, z, alphabet, 1.0, tol=1e-6, mc_samples=4096))
    with pytest.raises(ValueError, match="mc_samples"):
        alphabet_information(head, z, alphabet, 1.0, tol=1e-6, mc_samples=0)


def test_fit_head_lowers_its_loss_on_a_nonlinear_outcome():
    """A clipped outcome, the tunnel's kind: z' = z + clip(2 a, -1, 1), which no channel linear in a fits."""
    rng = np.random.default_rng(0)
    z = torch.from_numpy(rng.normal(size=(2000, 2)).astype(np.float32))
    a = torch.from_numpy(rng.uniform(-1, 1, size=(2000, 2)).astype(np.float32))
    z_next = z + torch.clamp(2 * a, -1, 1)
    torch.manual_seed(0)
    head = AlphabetHead(2, 2, (32, 32))
    losses = fit_head(head, z, a, z_next, steps=300, batch=128, lr=3e-3, rng=np.random.default_rng(1))
    assert np.mean(losses[-20:]) < 0.2 * np.mean(losses[:20])
    assert head.relative_error(z, a, z_next) < 0.1 and int(head.steps_done) == 300
    with pytest.raises(ValueError, match="steps"):
        fit_head(head, z, a, z_next, steps=0, batch=8, lr=1e-3, rng=np.random.default_rng(1))


def test_bad_readouts_are_named_before_anything_is_fitted(pendulum, tunnel):
    with pytest.raises(ValueError, match="readout must be one of 'water-filling', 'alphabet'"):
        LatentEstimator(pendulum, preset="tiny", readout="bracket")
    with pytest.raises(ValueError, match="alphabet_value must be one of 'lower', 'mc'"):
        LatentEstimator(pendulum, preset="tiny", readout="alphabet", alphabet_value="upper")
    with pytest.raises(AlphabetTooLarge, match="alphabet_hold"):  # 3 levels over 5 steps x 2 actuators: 59,049
        LatentEstimator(tunnel, preset="tiny", readout="alphabet", alphabet_levels=3)
    untrained = LatentEstimator(pendulum, preset="tiny", **HEAD)
    untrained.build()
    with pytest.raises(ValueError, match="untrained"):
        untrained.alphabet_bounds(np.zeros((1, 64, 64, 3), dtype=np.uint8))
    plain = LatentEstimator(pendulum, preset="tiny")
    plain.build()
    with pytest.raises(ValueError, match="not 'alphabet'"):
        plain.alphabet_bounds(np.zeros((1, 64, 64, 3), dtype=np.uint8))


def test_a_fit_cut_short_by_its_seconds_cap_still_trains_the_head(pendulum, grid_pixels):
    est = LatentEstimator(pendulum, preset="tiny", seconds=1e-9, **HEAD)
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert int(est.model.steps_done) < est.preset.steps
    assert int(est.model.alphabet_head.steps_done) == HEAD["head_steps"]
    assert np.all(np.isfinite(est.evaluate(StateBatch.from_pixels(pendulum, grid_pixels))))


def test_the_one_step_head_composes_one_step_and_reads_every_prefix_once():
    """forward steps one control step k times; predict_alphabet gives the same end codes for every (code, sequence)
    pair while stepping each distinct prefix of a held alphabet once."""
    torch.manual_seed(0)
    head = OneStepHead(3, 6, (16,), nu=2)  # k = 3 steps of 2 actuators
    z = torch.randn(5, 3)
    a = torch.rand(4, 6) * 2 - 1
    manual = z[:4]
    for t in range(3):
        manual = head.step(manual, a[:, 2 * t:2 * t + 2])
    assert torch.allclose(head(z[:4], a), manual)
    levels = (-1.0, 1.0)
    held = torch.tensor([[x, y, x, y, u, v] for x in levels for y in levels for u in levels
                         for v in levels])  # the first two steps share their action: 16 sequences, 4 + 4 + 16 prefixes
    every = head.predict_alphabet(z, held)
    pairs = head(z.repeat_interleave(len(held), 0), held.repeat(len(z), 1)).reshape(len(z), len(held), 3)
    assert every.shape == (5, 16, 3) and torch.allclose(every, pairs, atol=1e-6)
    # the readout takes the same bounds through either path
    lo_fast, hi_fast = alphabet_capacity(head, z, held, 0.01, tol=1e-6)
    lo_slow, hi_slow = alphabet_capacity(lambda zz, aa: head(zz, aa), z, held, 0.01, tol=1e-6)
    assert np.allclose(lo_fast, lo_slow, atol=1e-6) and np.allclose(hi_fast, hi_slow, atol=1e-6)
    with pytest.raises(ValueError, match="whole steps"):
        OneStepHead(3, 5, (16,), nu=2)


def test_the_control_affine_head_is_affine_in_each_steps_action_but_not_in_the_sequence():
    """rollout-affine's head: one step's change is f(z) + G(z) a exactly (so the midpoint of two actions lands at the
    midpoint of their codes), while k steps composed are not affine in the sequence; it reads out through the same
    prefix tree."""
    torch.manual_seed(0)
    head = ControlAffineHead(3, 6, (16,), nu=2)
    head.scale.fill_(2.0)
    z = torch.randn(5, 3)
    a1, a2 = torch.rand(5, 2) * 2 - 1, torch.rand(5, 2) * 2 - 1
    mid = head.step(z, (a1 + a2) / 2)
    assert torch.allclose(mid, (head.step(z, a1) + head.step(z, a2)) / 2, atol=1e-6)
    s1, s2 = torch.rand(5, 6) * 2 - 1, torch.rand(5, 6) * 2 - 1
    assert not torch.allclose(head(z, (s1 + s2) / 2), (head(z, s1) + head(z, s2)) / 2, atol=1e-3)
    held = torch.tensor([[x, y, x, y, u, v] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for u in (-1.0, 1.0)
                         for v in (-1.0, 1.0)])
    pairs = head(z.repeat_interleave(len(held), 0), held.repeat(len(z), 1)).reshape(len(z), len(held), 3)
    assert torch.allclose(head.predict_alphabet(z, held), pairs, atol=1e-6)


def test_the_readout_alphabet_holds_actions_to_fit_its_sequence_cap(pendulum, tunnel):
    from empbench.maths.alphabets import action_alphabet, default_levels

    # the pendulum: 3 levels over 5 steps is 243 sequences; held 2 steps it is 27
    full = readout_alphabet(pendulum, default_levels(pendulum), None)
    assert full.shape == action_alphabet(pendulum, default_levels(pendulum)).reshape(-1, pendulum.action_dim).shape
    held = readout_alphabet(pendulum, 3, 64)
    assert len(full) == 243 and held.shape == (27, pendulum.action_dim)
    assert np.array_equal(held[:, 0], held[:, 1])  # each action held two steps
    # the tunnel: 2 levels x 2 actuators over 5 steps is 1024; held 2 steps, 64
    assert len(readout_alphabet(tunnel, 2, 64)) == 64
    assert len(readout_alphabet(pendulum, 3, 1000)) == 243  # the scene's alphabet where it fits


def test_the_rollout_preset_fits_only_its_one_step_head_on_the_pca_codes(pendulum, grid_pixels):
    """The default from pixels at toy sizes: no A-network steps, the head on the fixed PCA codes, read out."""
    est = LatentEstimator(pendulum, preset="rollout", n_trajectories=24, head_steps=40, head_hidden=(32,),
                          head_batch=64, d_z=8, readout_sequences=8, alphabet_levels=2)
    assert len(est.alphabet) == 8  # 2 levels over 5 steps (32 sequences), each held 2 steps: 2^3
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert isinstance(est.model.alphabet_head, OneStepHead)
    assert int(est.model.steps_done) == 0 and int(est.model.alphabet_head.steps_done) == 40
    values = est.evaluate(StateBatch.from_pixels(pendulum, grid_pixels))
    assert values.shape == (25,) and np.all(np.isfinite(values)) and np.all(values >= 0)
    with pytest.raises(ValueError, match="head must be one of"):
        LatentEstimator(pendulum, preset="tiny", head="two-step")
    affine = LatentEstimator(pendulum, preset="rollout-affine", head_hidden=(32,), d_z=8)
    assert isinstance(affine.build(8).alphabet_head, ControlAffineHead)
