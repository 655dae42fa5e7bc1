"""Types of the compiled kernels (plugins/empbench_latent/native.c); call them through
:mod:`empbench_latent.kernels`."""

from typing import Any

def pooled_sums(frames: Any, p: int, out: Any, /) -> None:
    """uint8 frames (B, H, W, C) -> float32 ``out`` (B, H/p, W/p, C): sums over p x p cells."""

def gaussian_capacity(A: Any, power: float, noise: float, out: Any, shortcut: bool = True, /) -> bool:
    """float64 ``out`` (N,) = capacity in nats of each A (N, m, n); False if A holds NaN or inf. ``shortcut``: the
    closed form where every eigen-channel is active (Cholesky tests), Jacobi eigenvalues elsewhere."""
