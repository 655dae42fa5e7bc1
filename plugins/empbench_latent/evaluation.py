"""The latent estimator's evaluation path, made cheap: a frozen encoder affine in pooled pixels (``pca``) folded into
one matrix applied to pooled sums, and the capacity of each A from the compiled kernels of
:mod:`empbench_latent.kernels` (numpy where they are not built).

* :class:`FusedPCAMap`: z = pooled_sums(frames) @ W - bias, with (W, bias, pool) from the encoder's ``affine_map()``;
  the pooled sums (:func:`empbench_latent.kernels.pooled_sums`) come as float32 straight from the kernel;
* :func:`channel_capacity`: C = water-filling on the squared singular values of each A, in float64
  (:func:`empbench_latent.kernels.gaussian_capacity`: the meaning of :func:`empbench.maths.channel.gaussian_capacity`).
"""

from __future__ import annotations

import numpy as np
import torch

from empbench_latent import kernels


class FusedPCAMap:
    """z = pooled_sums(frames) @ W - bias (see module docstring)."""

    def __init__(self, weights: torch.Tensor, bias: torch.Tensor, pool: int) -> None:
        self.W, self.bias, self.pool = weights, bias, int(pool)

    def __call__(self, frames: np.ndarray) -> torch.Tensor:
        sums = kernels.pooled_sums(frames, self.pool)
        return torch.from_numpy(sums.reshape(len(sums), -1)) @ self.W - self.bias


def channel_capacity(A: torch.Tensor, power: float, noise: float) -> np.ndarray:
    """Capacity (nats) of y = A x + n, n ~ N(0, noise I), E|x|^2 <= power, for a batch A (n, m, k) on the CPU."""
    return kernels.gaussian_capacity(A.numpy(), power, noise)
