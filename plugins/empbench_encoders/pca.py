"""The ``pca`` encoder: a fixed linear embedding of pooled, blurred frames (see the package docstring).

Settings (defaults in :data:`empbench_encoders.PCA_SETTINGS`): ``d_z`` principal directions of frames ``pool`` x
``pool``-averaged and blurred by a Gaussian of std ``blur`` (pooled pixels), fitted to at most ``frames`` frames of

* ``source="trajectories"``: ``trajectories`` random-policy trajectories of ``steps`` control steps from the
  scene's resets (:func:`empbench.sim.collect.collect_shared`: the same data set as an estimator that collects the
  same, once per run), the first ``1 - heldout_fraction`` of them, at the start of every k-step window, evenly spaced
  (no random draws);
* ``source="resets"``: ``frames`` states drawn from the scene's reset distribution with the seed offset by
  :data:`RESETS_SEED_OFFSET`, rendered.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext
from empbench.contract.scene import Scene
from empbench.learning.nn import PCAEncoder
from empbench.sim.collect import collect_shared

SOURCES = ("trajectories", "resets")
RESETS_SEED_OFFSET = 104_729  # the reset frames' own random stream, apart from every other draw of the seed


class PCACodes:
    """A fitted ``pca`` encoder: frames (n, H, W, C) uint8 -> codes (n, d_z) float32 (``(pool(x) - mean) V /
    scale``). ``metric`` is scale^2, the squared pixel length of a unit code step along the embedding."""

    def __init__(self, module: PCAEncoder, frame_shape: tuple[int, int, int], variance_kept: float) -> None:
        self.module = module.eval()
        self.frame_shape = frame_shape
        self.variance_kept = variance_kept
        self.code_dim = int(module.components.shape[1])

    @property
    def metric(self) -> float:
        return float(self.module.scale) ** 2

    @torch.no_grad()
    def encode(self, observations: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(observations))
        return self.module(self.module.prep(x)).numpy()

    @torch.no_grad()
    def prepare(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 frames (B, H, W, C) as the embedding sees them: pooled and blurred (B, C, H/pool, W/pool)."""
        return self.module.to(frames.device).prep(frames)

    @torch.no_grad()
    def decode(self, codes: torch.Tensor) -> torch.Tensor:
        """The exact inverse on the embedding's subspace: codes -> mean + scale * z V^T, as prepared frames."""
        m, (h, w, c) = self.module.to(codes.device), self.frame_shape
        return (m.mean + m.scale * codes @ m.components.T).view(-1, c, h // m.pool, w // m.pool)

    @torch.no_grad()
    def affine_map(self) -> tuple[torch.Tensor, torch.Tensor, int]:
        """(W, bias, pool) with codes = pooled_sums(frames).reshape(n, -1) @ W - bias, up to float rounding: pooling,
        blur and projection are linear, so W is one frame per pooled pixel pushed through the module's own
        ``prep`` (no second copy of the blur). ``pooled_sums`` are the p x p sums of the uint8 frames, as float32."""
        m, (h, w, c), p = self.module, self.frame_shape, self.module.pool
        hp, wp = h // p, w // p
        basis = np.zeros((hp * wp * c, h, w, c), dtype=np.uint8)  # pooled pixel (i, j, k) lit: its cell at 255
        idx = np.arange(hp * wp * c)
        i, j, k = np.unravel_index(idx, (hp, wp, c))
        for di in range(p):
            for dj in range(p):
                basis[idx, i * p + di, j * p + dj, k] = 255
        rows = m.prep(torch.from_numpy(basis)).flatten(1).double()
        comps, scale = m.components.double(), float(m.scale)
        weights = (rows @ comps / (scale * 255.0 * p * p)).float()
        bias = (m.mean.double() @ comps / scale).float()
        return weights, bias, p

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        m = self.module
        arrays = {k: getattr(m, k).detach().cpu().numpy() for k in ("mean", "components", "scale")}
        meta = {"frame_shape": list(self.frame_shape), "pool": m.pool, "blur": m.blur,
                "variance_kept": self.variance_kept}
        return arrays, meta


def _module(settings: dict[str, Any], frame_shape: tuple[int, int, int]) -> PCAEncoder:
    spec = types.SimpleNamespace(d_z=int(settings["d_z"]), pool=int(settings["pool"]), blur=float(settings["blur"]),
                                 conv=(), seed_conv=False)
    return PCAEncoder(spec, frame_shape[2], frame_shape[0])


def frame_shape_of(scene: Scene) -> tuple[int, int, int]:
    from empbench.sim.envs import IMAGE_SIZE

    return IMAGE_SIZE, IMAGE_SIZE, 3 * scene.spec.frames


def fit(scene: Scene, settings: dict[str, Any], seed: int, context: FitContext) -> PCACodes:
    """Fit the embedding to the frames ``settings`` name (see module docstring)."""
    source = settings["source"]
    if source not in SOURCES:
        raise ValueError(f"pca source must be one of {SOURCES}; got {source!r}")
    shape = frame_shape_of(scene)
    module = _module(settings, shape)
    if source == "trajectories":
        data = collect_shared(context, settings["trajectories"], settings["steps"], pixels=True, seed=seed,
                              render_workers=context.threads or 1)
        n_train = data.n_trajectories - max(1, int(round(settings["heldout_fraction"] * data.n_trajectories)))
        if n_train < 1:
            raise ValueError(f"pca: {data.n_trajectories} trajectories are too few to hold some out")
        train = data.windows(scene.horizon, slice(0, n_train))
        idx = np.linspace(0, len(train) - 1, min(len(train), int(settings["frames"]))).astype(np.int64)
        x = module.prep(train.gather(idx)["frames_t"])
    else:
        from empbench.sim.envs import PixelRenderer

        states = scene.sample_reset(np.random.default_rng(seed + RESETS_SEED_OFFSET), int(settings["frames"]))
        with PixelRenderer(scene) as renderer:
            x = module.prep(torch.from_numpy(renderer.render(states)))
    kept = module.fit(x)
    return PCACodes(module, shape, kept)


def load(scene: Scene, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> PCACodes:
    shape = tuple(meta["frame_shape"])
    settings = {"d_z": arrays["components"].shape[1], "pool": meta["pool"], "blur": meta["blur"]}
    module = _module(settings, shape)
    for k in ("mean", "components", "scale"):
        buffer = getattr(module, k)
        buffer.copy_(torch.from_numpy(np.asarray(arrays[k])).reshape(buffer.shape))
    module.fitted.fill_(True)
    return PCACodes(module, shape, float(meta["variance_kept"]))
