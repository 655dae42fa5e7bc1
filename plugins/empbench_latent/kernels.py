"""Two hot loops of the latent evaluation path, compiled where possible, numpy where not.

* :func:`pooled_sums`: p x p sums of uint8 frames (B, H, W, C) as float32 (B, H/p, W/p, C) (integers, exact);
* :func:`gaussian_capacity`: the capacity (nats) of a batch of Gaussian channels A (N, m, n), the meaning of
  :func:`empbench.maths.channel.gaussian_capacity` (water-filling on the squared singular values divided by the noise
  VARIANCE).

The compiled path is the optional C extension :mod:`empbench_latent.native` (built by ``pip install -e .`` where a C
compiler exists; this is the only module that imports it). Without it, or with ``EMPBENCH_NATIVE=0`` in the
environment, or inside :func:`numpy_fallback`, the numpy path runs: the pooling below and
:func:`empbench.maths.channel.gaussian_capacity` (the one home of the channel maths, which the compiled kernel is tested
against). :data:`NATIVE` says which path is active; :data:`AVAILABLE` whether the extension could be imported.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike

from empbench.maths import channel

native: ModuleType | None
try:
    from empbench_latent import native
except ImportError:  # no C compiler at install time: the numpy path
    native = None

#: Whether the compiled extension was importable.
AVAILABLE: bool = native is not None
#: Whether the compiled kernels are the active path (``EMPBENCH_NATIVE=0`` turns them off).
NATIVE: bool = AVAILABLE and os.environ.get("EMPBENCH_NATIVE", "1") != "0"
#: Largest pool factor: the numpy path sums in uint16 (16 x 16 x 255 < 65,536).
MAX_POOL = 16
#: Frames pooled per numpy call: their working set stays in cache (256 ran ~3x faster than 8,192).
POOL_CHUNK = 256


@contextmanager
def numpy_fallback() -> Iterator[None]:
    """Run the numpy path inside the block, whether or not the extension is there (tests, benchmarks)."""
    global NATIVE
    before = NATIVE
    NATIVE = False
    try:
        yield
    finally:
        NATIVE = before


def pooled_sums(frames: np.ndarray, p: int) -> np.ndarray:
    """uint8 frames (B, H, W, C) -> float32 sums over p x p cells (B, H/p, W/p, C); 1 <= p <= 16, H and W multiples
    of p. The sums are integers below 2^16, so both paths give the same floats exactly."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4:
        raise ValueError(f"frames must be uint8 of shape (B, H, W, C); got {frames.dtype} {frames.shape}")
    b, h, w, c = frames.shape
    if not 1 <= p <= MAX_POOL or h % p or w % p:
        raise ValueError(f"pool factor p = {p} must be in 1..{MAX_POOL} and divide the frame size {h} x {w}")
    if NATIVE and native is not None:
        out = np.empty((b, h // p, w // p, c), dtype=np.float32)
        native.pooled_sums(np.ascontiguousarray(frames), p, out)
        return out
    return _numpy_pooled_sums(frames, p).astype(np.float32)


def _numpy_pooled_sums(frames: np.ndarray, p: int) -> np.ndarray:
    """The numpy path: uint16 sums, two passes of cache-sized slices (rows, then columns)."""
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


def gaussian_capacity(A: ArrayLike, power: float, noise: float, *, shortcut: bool = True) -> np.ndarray:
    """(N,) capacity in nats of y = A_i x + e, e ~ N(0, noise I) (``noise`` a VARIANCE), E|x|^2 <= ``power``,
    for A (N, m, n) float32 or float64: :func:`empbench.maths.channel.gaussian_capacity` for a scalar power and noise.

    Compiled: the smaller Gram matrix G in float64; where G and nu G / noise - I are both positive definite
    (Cholesky), with nu = (power + tr (G / noise)^-1) / k, every eigen-channel is active and water-filling's
    capacity is 1/2 (k ln nu + ln det (G / noise)) (the ``shortcut``); elsewhere the eigenvalues of G by cyclic
    Jacobi rotations to convergence (exact to rounding), clipped at 0, then the closed-form water-filling of
    :func:`empbench.maths.channel.waterfill`. ``shortcut=False`` takes the eigenvalue path everywhere (for tests).
    """
    a = np.asarray(A)
    if a.ndim != 3:
        raise ValueError(f"A must have shape (N, m, n); got shape {a.shape}")
    if not NATIVE or native is None or a.dtype not in (np.float32, np.float64):
        return channel.gaussian_capacity(a, power, noise)
    out = np.empty(len(a))
    if not native.gaussian_capacity(a, float(power), float(noise), out, shortcut):  # any strides: no copy
        channel.gaussian_capacity(a, power, noise)  # raises the channel maths' own error on NaN or inf
        raise ValueError("A contains NaN or inf")  # (not reached: the line above raises first)
    return out
