"""The latent estimator's evaluation path, made cheap: pooled sums in numpy, the fixed PCA embedding folded into
one matrix, and water-filling on the eigenvalues of the small Gram matrix.

* :func:`pooled_sums`: p x p sums of uint8 frames (B, H, W, C) as uint16 (B, H/p, W/p, C), two passes of
  cache-sized slices (about 3x faster than the training path's torch pooling on one thread);
* :class:`FusedPCAMap`: the PCA encoder with its pooling and blur is linear in the frames, so
  z = pooled_sums @ W - bias exactly (up to float rounding), W built once by pushing one frame per pooled
  pixel through the encoder's own ``prep`` (no second copy of its blur); rebuilt when the encoder's buffers change;
* :func:`channel_capacity`: C = water-filling (:func:`empbench.channel.waterfill`) on the eigenvalues of
  A^T A (or A A^T, the smaller), i.e. the squared singular values, in float64.
"""

from __future__ import annotations

import numpy as np
import torch

from empbench.channel import waterfill

#: Frames pooled per numpy call: their working set stays in cache (256 ran ~3x faster than 8,192).
POOL_CHUNK = 256


def pooled_sums(frames: np.ndarray, p: int) -> np.ndarray:
    """uint8 frames (B, H, W, C) -> uint16 sums over p x p cells (B, H/p, W/p, C) (p <= 16, so no overflow)."""
    b, h, w, c = frames.shape
    if p == 1:
        return frames.astype(np.uint16)
    out = np.empty((b, h // p, w // p, c), dtype=np.uint16)
    for lo in range(0, b, POOL_CHUNK):
        x = frames[lo: lo + POOL_CHUNK]
        rows = x.reshape(len(x), h // p, p, w * c)
        acc = np.add(rows[:, :, 0], rows[:, :, 1], dtype=np.uint16)
        for i in range(2, p):
            acc += rows[:, :, i]
        cols = acc.reshape(len(x), h // p, w // p, p, c)
        res = out[lo: lo + len(x)]
        np.add(cols[:, :, :, 0], cols[:, :, :, 1], out=res)
        for i in range(2, p):
            res += cols[:, :, :, i]
    return out


class FusedPCAMap:
    """z = pooled_sums(frames) @ W - bias for a fitted :class:`~empbench_latent.model.PCAEncoder`."""

    def __init__(self, encoder: torch.nn.Module, frame_shape: tuple[int, int, int]) -> None:
        self.encoder = encoder
        self.frame_shape = frame_shape
        self.key: tuple[int, ...] | None = None
        self.W = self.bias = torch.empty(0)

    def _buffers_key(self) -> tuple[int, ...]:
        e = self.encoder
        return tuple(int(t._version) for t in (e.mean, e.components, e.scale)) + (id(e.components),)

    def refresh(self) -> None:
        if self.key == self._buffers_key():
            return
        e, (h, w, c), p = self.encoder, self.frame_shape, self.encoder.pool
        hp, wp = h // p, w // p
        # one frame per pooled pixel (h', w', c'): that p x p cell at 255, so its pooled value is exactly 1
        basis = np.zeros((hp * wp * c, h, w, c), dtype=np.uint8)
        idx = np.arange(hp * wp * c)
        i, j, k = np.unravel_index(idx, (hp, wp, c))
        for di in range(p):
            for dj in range(p):
                basis[idx, i * p + di, j * p + dj, k] = 255
        with torch.inference_mode():
            rows = e.prep(torch.from_numpy(basis)).flatten(1).double()  # prep of each unit pooled pixel
            comps = e.components.double()
            scale = float(e.scale)
            self.W = (rows @ comps / (scale * 255.0 * p * p)).float()
            self.bias = (e.mean.double() @ comps / scale).float()
        self.key = self._buffers_key()

    def __call__(self, frames: np.ndarray) -> torch.Tensor:
        sums = pooled_sums(frames, self.encoder.pool)
        return torch.from_numpy(sums.reshape(len(sums), -1)).float() @ self.W - self.bias


def channel_capacity(A: torch.Tensor, power: float, noise: float) -> np.ndarray:
    """Capacity (nats) of y = A x + n, n ~ N(0, noise I), E|x|^2 <= power, for a batch A (n, m, k)."""
    A = A.double()
    gram = A.transpose(-1, -2) @ A if A.shape[-2] >= A.shape[-1] else A @ A.transpose(-1, -2)
    sq = torch.linalg.eigvalsh(gram).clamp_min(0.0).numpy()  # squared singular values
    return waterfill(sq / noise, power)[1]
