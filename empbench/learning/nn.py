"""Torch building blocks shared by the built-in learned estimators (latent and variational), so that no plugin
imports another: MLPs, frame pooling, the paper's CNN frame encoder, a fixed PCA frame embedding, and state
features (cos/sin for wrapped angles). Imports torch: import this module only where torch is needed.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import torch
from torch import nn


class EncoderSpec(Protocol):
    """What the frame encoders read from an estimator's preset."""

    @property
    def d_z(self) -> int: ...  # embedding width

    @property
    def pool(self) -> int: ...  # average-pool factor of the frames

    @property
    def conv(self) -> tuple[int, ...]: ...  # CNN widths (4x4, stride 2)

    @property
    def seed_conv(self) -> bool: ...  # the paper's unpadded convs, z = the flattened conv output

    @property
    def blur(self) -> float: ...  # Gaussian blur std of the frames before the encoder, in pooled pixels


ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "silu": nn.SiLU, "tanh": nn.Tanh, "softplus": nn.Softplus}


def activation(name: str) -> nn.Module:
    """The hidden-layer nonlinearity called ``name`` (one of :data:`ACTIVATIONS`)."""
    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}; got {name!r}")
    return ACTIVATIONS[name]()


def mlp(sizes: list[int], *, last_act: bool = False, act: str = "relu") -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_act:
            layers.append(activation(act))
    return nn.Sequential(*layers)


def pool_frames(frames: torch.Tensor, p: int) -> torch.Tensor:
    """uint8 (B, H, W, C) frames -> float (B, C, H/p, W/p) in [0, 1], p x p average-pooled."""
    if p == 1:
        return frames.permute(0, 3, 1, 2).float().div_(255.0)
    B, H, W, C = frames.shape
    # pool in int16 before converting to float: ~2x faster than float avg_pool2d on full-size frames
    x = frames.reshape(B, H // p, p, W // p, p * C).to(torch.int16)
    x = x[:, :, 0] + x[:, :, 1] if p == 2 else x.sum(2, dtype=torch.int16)
    x = x.view(B, H // p, W // p, p, C)
    x = x[:, :, :, 0] + x[:, :, :, 1] if p == 2 else x.sum(3, dtype=torch.int16)
    return x.permute(0, 3, 1, 2).float().mul_(1.0 / (255.0 * p * p))


def gaussian_taps(std: float) -> torch.Tensor | None:
    """Normalised 1-D Gaussian taps of standard deviation ``std`` (pooled pixels), radius ceil(4 std); None for 0."""
    if std <= 0:
        return None
    r = max(1, int(math.ceil(4 * std)))
    t = torch.arange(-r, r + 1, dtype=torch.float32)
    g = torch.exp(-0.5 * (t / std) ** 2)
    return g / g.sum()


def blur_frames(x: torch.Tensor, taps: torch.Tensor | None) -> torch.Tensor:
    """Separable Gaussian blur of float (B, C, H, W) images with reflected borders (identity when taps is None)."""
    if taps is None:
        return x
    r = taps.shape[-1] // 2
    x = nn.functional.pad(x, (r, r, r, r), mode="reflect")
    k = taps.to(x.dtype)
    c = x.shape[1]
    x = nn.functional.conv2d(x, k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)   # along width
    x = nn.functional.conv2d(x, k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)   # along height
    return x


@torch.no_grad()
def principal_directions(x: torch.Tensor, d: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """PCA of prepped frames (n, C, H, W): the mean, the top-``d`` directions V (columns), the codes' scale (mean
    std of V^T (x - mean)) and the fraction of the variance they keep (float32 results, float64 maths)."""
    flat = x.flatten(1).double()
    mean = flat.mean(0)
    _, sv, vt = torch.linalg.svd(flat - mean, full_matrices=False)
    comps = vt[:d].T
    scale = ((flat - mean) @ comps).std(0).mean()
    return mean.float(), comps.float(), scale.float(), float((sv[:d] ** 2).sum() / (sv ** 2).sum())


class PixelEncoder(nn.Module):
    """uint8 (B, H, W, C) frames -> z (B, d_z). Seed layout: 4x4 stride-2 convs, no padding, z = flattened output."""

    def __init__(self, p: EncoderSpec, channels: int, size: int) -> None:
        super().__init__()
        self.pool = p.pool
        self.kernel = gaussian_taps(p.blur)  # optional fixed smoothing of the input (a constant, not state)
        layers: list[nn.Module] = []
        c, s = channels, size // p.pool
        for w in p.conv:
            layers += [nn.Conv2d(c, w, 4, 2, 0 if p.seed_conv else 1), nn.ReLU()]
            s = (s - 4) // 2 + 1 if p.seed_conv else s // 2
            c = w
        self.convs = nn.Sequential(*layers)
        flat = c * s * s
        if p.seed_conv and flat == p.d_z:
            self.head: nn.Module = nn.Identity()
        else:
            self.head = nn.Linear(flat, p.d_z)

    def prep(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (B, H, W, C) -> float (B, C, H/pool, W/pool) in [0, 1], blurred when ``blur`` > 0; also the
        reconstruction target."""
        return blur_frames(pool_frames(frames, self.pool), self.kernel)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.convs(x).flatten(1))


class PCAEncoder(nn.Module):
    """A fixed linear embedding: z = (pool(frames) - mean) @ V / scale, V the top-d_z principal directions of the
    training frames (fitted once by :meth:`fit` before training, then frozen; stored as buffers, so checkpoints
    carry it). Its local metric is the (pooled) pixel metric restricted to those directions, the same at every
    state: nothing in training can warp it, which the jointly learned CNN encoder's metric is free to do."""

    mean: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    components: torch.Tensor
    scale: torch.Tensor
    fitted: torch.Tensor

    def __init__(self, p: EncoderSpec, channels: int, size: int) -> None:
        super().__init__()
        self.pool = p.pool
        dim = channels * (size // p.pool) ** 2
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("components", torch.zeros(dim, p.d_z))
        self.register_buffer("scale", torch.tensor(1.0))
        self.register_buffer("fitted", torch.tensor(False))
        self.blur = float(p.blur)
        self.kernel = gaussian_taps(p.blur)  # 1-D Gaussian taps (a constant of the preset, not state)

    def prep(self, frames: torch.Tensor) -> torch.Tensor:
        """The same pooling as the CNN encoder, then the fixed Gaussian blur (``blur`` > 0, a std in pooled pixels):
        a smoother pixel metric, which the leading principal directions capture far better."""
        return blur_frames(pool_frames(frames, self.pool), self.kernel)

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> float:
        """Fit the principal directions to prepped frames (n, C, H, W); returns the variance fraction kept."""
        mean, comps, scale, kept = principal_directions(x, self.components.shape[1])
        self.mean.copy_(mean)
        self.components.copy_(comps)
        self.scale.copy_(scale)
        self.fitted.fill_(True)
        return kept

    @torch.no_grad()
    def variance_kept(self, x: torch.Tensor) -> float:
        """The fraction of the prepped frames' variance about the fitted mean that the embedding keeps."""
        flat = x.flatten(1) - self.mean
        return float((flat @ self.components).pow(2).sum() / flat.pow(2).sum())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x.flatten(1) - self.mean) @ self.components / self.scale


class StateFeatures:
    """Raw states <-> network features: (cos, sin) for wrapped angles, raw/scale otherwise."""

    def __init__(self, scale: np.ndarray, wrap: np.ndarray) -> None:
        self.scale = torch.as_tensor(np.asarray(scale, dtype=np.float32))
        self.wrap = torch.as_tensor(np.asarray(wrap).astype(bool))
        self.dim = int(len(scale) + self.wrap.sum())

    def __call__(self, raw: torch.Tensor) -> torch.Tensor:
        raw = raw.float()
        parts = []
        for i in range(raw.shape[-1]):
            if self.wrap[i]:
                parts += [torch.cos(raw[..., i]), torch.sin(raw[..., i])]
            else:
                parts.append(raw[..., i] / self.scale[i])
        return torch.stack(parts, dim=-1)

    def inverse(self, feat: torch.Tensor) -> torch.Tensor:
        out, j = [], 0
        for i in range(len(self.scale)):
            if self.wrap[i]:
                out.append(torch.atan2(feat[..., j + 1], feat[..., j]))
                j += 2
            else:
                out.append(feat[..., j] * self.scale[i])
                j += 1
        return torch.stack(out, dim=-1)
