"""The latent estimator's evaluation path, made cheap: the fixed PCA embedding folded into one matrix applied to
pooled sums, and the capacity of each A from the compiled kernels of :mod:`empbench_latent.kernels` (numpy where they
are not built).

* :class:`FusedPCAMap`: the PCA encoder with its pooling and blur is linear in the frames, so
  z = pooled_sums @ W - bias exactly (up to float rounding), W built once by pushing one frame per pooled
  pixel through the encoder's own ``prep`` (no second copy of its blur); rebuilt when the encoder's buffers change.
  The pooled sums (:func:`empbench_latent.kernels.pooled_sums`) come as float32 straight from the kernel;
* :func:`channel_capacity`: C = water-filling on the squared singular values of each A, in float64
  (:func:`empbench_latent.kernels.gaussian_capacity`: the meaning of :func:`empbench.maths.channel.gaussian_capacity`).
"""

from __future__ import annotations

import numpy as np
import torch

from empbench_latent import kernels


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
        sums = kernels.pooled_sums(frames, self.encoder.pool)
        return torch.from_numpy(sums.reshape(len(sums), -1)) @ self.W - self.bias


def channel_capacity(A: torch.Tensor, power: float, noise: float) -> np.ndarray:
    """Capacity (nats) of y = A x + n, n ~ N(0, noise I), E|x|^2 <= power, for a batch A (n, m, k) on the CPU."""
    return kernels.gaussian_capacity(A.numpy(), power, noise)
