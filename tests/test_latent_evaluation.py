"""The latent estimator's fast evaluation path gives what the model's own forward and the core channel maths give."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from empbench.contract.estimator import FitContext, StateBatch
from empbench.maths.channel import gaussian_capacity
from empbench.sim.envs import PixelRenderer
from empbench_latent import kernels
from empbench_latent.estimator import LatentEstimator
from empbench_latent.evaluation import channel_capacity
from empbench_latent.model import pool_frames
from empbench_latent.presets import PRESETS

pytestmark = pytest.mark.usefixtures("one_torch_thread")
PCA_BLUR = {"encoder": "pca", "trunk": "none", "action_code": "identity", "d_z": 6, "pool": 4, "blur": 1.0}


@pytest.fixture(scope="module")
def frames(pendulum):
    r = PixelRenderer(pendulum)
    try:
        return r.render(pendulum.grid((6, 6)).points)
    finally:
        r.close()


def test_pooled_sums_equal_the_training_pooling(frames):
    for p in (1, 2, 4):
        ours = kernels.pooled_sums(frames, p).astype(np.float64) / (255.0 * p * p)
        theirs = pool_frames(torch.from_numpy(frames), p).permute(0, 2, 3, 1).double().numpy()
        assert np.allclose(ours, theirs, atol=1e-6)
    assert kernels.pooled_sums(frames, 4).max() > 0


def test_channel_capacity_equals_the_core_water_filling():
    rng = np.random.default_rng(0)
    for shape in ((7, 12, 3), (7, 3, 12)):  # tall and wide
        A = rng.normal(size=shape)
        ours = channel_capacity(torch.from_numpy(A), 1.7, 0.3)
        assert np.allclose(ours, gaussian_capacity(A, 1.7, 0.3), atol=1e-12)


def test_fused_pca_evaluation_equals_the_encoders_own_forward(pendulum, frames):
    est = LatentEstimator(pendulum, preset=dataclasses.replace(PRESETS["tiny"], **PCA_BLUR), seed=0)
    est.fit(FitContext(scene=pendulum, seed=0, progress=False))
    assert est.fused_pca_map() is not None  # the fast path is the one taken
    fast = est.evaluate(StateBatch.from_pixels(pendulum, frames))
    with kernels.numpy_fallback():  # the compiled kernels (where built) and numpy give the same evaluation
        assert np.allclose(est.evaluate(StateBatch.from_pixels(pendulum, frames)), fast, rtol=0, atol=1e-9)
    with torch.no_grad():  # through the encoder's own torch forward instead of the folded matrix
        A = est.model.channel(torch.from_numpy(est.encoder.encode(frames))).double().numpy()
    slow = gaussian_capacity(A, est.power(), est.preset.noise)
    assert np.ptp(fast) > 1e-3
    assert np.allclose(fast, slow, rtol=1e-4, atol=1e-5)
