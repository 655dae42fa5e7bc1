"""The compiled kernels (empbench_latent.native, through empbench_latent.kernels) give what the numpy paths give: the
pooled sums exactly, the Gaussian-channel capacity to 1e-9 nats of eigvalsh + water-filling (empbench.maths.channel);
and the forced numpy fallback gives the same. Skipped kernel checks say why (the extension is optional: no C
compiler)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from empbench.maths import channel
from empbench_latent import kernels

ROOT = Path(__file__).resolve().parent.parent

needs_native = pytest.mark.skipif(not kernels.AVAILABLE,
                                  reason="empbench_latent.native is not built (no C compiler at install time)")
TOL = 1e-9  # nats


def reference(A: np.ndarray, power: float, noise: float) -> np.ndarray:
    """The core channel maths: eigvalsh of the smaller Gram matrix in float64, clipped, then water-filling."""
    a = A.astype(np.float64)
    gram = np.swapaxes(a, -1, -2) @ a if a.shape[-2] >= a.shape[-1] else a @ np.swapaxes(a, -1, -2)
    sq = np.clip(np.linalg.eigvalsh(gram), 0.0, None)
    return channel.waterfill(sq / noise, power)[1]


def cases() -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(0)
    out = []
    for shape in ((9, 12, 3), (9, 3, 12), (17, 32, 8), (17, 64, 5), (9, 5, 64), (9, 1, 7), (9, 7, 1), (9, 6, 6),
                  (9, 2, 2), (9, 40, 32)):
        out.append((f"random {shape}", rng.normal(size=shape)))
    low = rng.normal(size=(17, 12, 2)) @ rng.normal(size=(17, 2, 6))  # rank 2 of 6
    out.append(("rank-deficient tall", low))
    out.append(("rank-deficient wide", np.swapaxes(low, -1, -2).copy()))
    zero_col = rng.normal(size=(9, 10, 4))
    zero_col[:, :, 1] = 0.0
    out.append(("a zero column", zero_col))
    out.append(("zero", np.zeros((5, 8, 3))))
    u, _, vt = np.linalg.svd(rng.normal(size=(17, 10, 6)), full_matrices=False)
    out.append(("ill-conditioned (singular values 1 .. 1e-4)", u @ (np.logspace(0, -4, 6)[:, None] * vt)))
    out.append(("repeated singular values", u @ (np.array([2.0, 2.0, 2.0, 1.0, 1.0, 0.5])[:, None] * vt)))
    out.append(("ill-conditioned (singular values 1 .. 1e-7)", u @ (np.logspace(0, -7, 6)[:, None] * vt)))
    # one strong direction, the rest weak: at low power only the strongest channel is active (latent-state's case)
    out.append(("one strong channel", u @ (np.array([1.0, 0.3, 0.2, 0.1, 0.05, 0.01])[:, None] * vt)))
    scales = 10.0 ** rng.uniform(-30, 30, size=(17, 1, 1))
    out.append(("large dynamic range across the batch (1e-30 .. 1e30)", rng.normal(size=(17, 8, 4)) * scales))
    out.append(("large dynamic range in one matrix (columns 1e-6 .. 1e6)",
                rng.normal(size=(17, 12, 5)) * np.logspace(-6, 6, 5)))
    return out


@needs_native
@pytest.mark.parametrize("shortcut", [True, False], ids=["shortcut", "jacobi"])
@pytest.mark.parametrize("name,A", cases(), ids=[c[0] for c in cases()])
def test_capacity_kernel_equals_eigvalsh_and_waterfill(name, A, shortcut):
    assert kernels.NATIVE
    # noise relative to the matrices' size (absolute where the batch spans 60 orders of magnitude on purpose)
    size = 1.0 if "across" in name or not np.any(A) else float(np.max(np.abs(A))) ** 2
    values = []
    for power, noise in ((1.7, 0.3), (50.0, 1e-2), (1e-3, 2.0), (0.0, 1.0), (1e6, 1.0)):
        ours = kernels.gaussian_capacity(A, power, noise * size, shortcut=shortcut)
        assert np.max(np.abs(ours - reference(A, power, noise * size))) <= TOL, (power, noise)
        if power == 0.0 or not np.any(A):
            assert np.all(ours == 0.0)
        values.append(ours)
    if np.any(A):
        assert np.ptp(np.concatenate(values)) > 0.1  # not a vacuous comparison


@needs_native
def test_capacity_kernel_float32_input_and_batch_independence():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(37, 32, 8)).astype(np.float32)  # not a multiple of the kernel's 8 lanes
    A[5] *= np.logspace(0, -7, 8).astype(np.float32)  # an ill-conditioned lane among well-conditioned ones
    for power, shortcut in ((1.7, True), (0.05, False)):  # every channel active (the shortcut's case), and few
        ours = kernels.gaussian_capacity(A, power, 0.3, shortcut=shortcut)
        assert np.max(np.abs(ours - reference(A, power, 0.3))) <= TOL
        one_by_one = np.array([kernels.gaussian_capacity(A[i:i + 1], power, 0.3, shortcut=shortcut)[0]
                               for i in range(len(A))])
        assert np.array_equal(ours, one_by_one)  # a lane's result does not depend on its neighbours
    wide = rng.normal(size=(6, 9, 40))
    for view in (np.swapaxes(wide, -1, -2), wide[::-2, 1:, ::3], wide[:, :, 8:]):
        assert not view.flags.c_contiguous  # read in place through its strides
        assert np.max(np.abs(kernels.gaussian_capacity(view, 1.0, 1.0) - reference(view, 1.0, 1.0))) <= TOL


@needs_native
def test_capacity_kernel_refuses_nan_and_inf_like_the_numpy_path():
    A = np.ones((3, 4, 2))
    for bad in (np.nan, np.inf):
        A[1, 2, 1] = bad
        with pytest.raises(ValueError, match="NaN or inf"):
            kernels.gaussian_capacity(A, 1.0, 1.0)
        with kernels.numpy_fallback(), pytest.raises(ValueError, match="NaN or inf"):
            kernels.gaussian_capacity(A, 1.0, 1.0)
    big = np.random.default_rng(3).normal(size=(2, 3, 2)) * 1e200  # finite, but its squares overflow: rescaled
    ours = kernels.gaussian_capacity(big, 1.0, 1e300)
    assert np.max(np.abs(ours - reference(big * 1e-200, 1.0, 1e-100))) <= TOL


def test_numpy_fallback_gives_the_same_capacities():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(40, 12, 5))
    with kernels.numpy_fallback():
        assert not kernels.NATIVE
        fallback = kernels.gaussian_capacity(A, 1.7, 0.3)
    assert kernels.NATIVE == (kernels.AVAILABLE and os.environ.get("EMPBENCH_NATIVE", "1") != "0")
    assert np.max(np.abs(fallback - reference(A, 1.7, 0.3))) <= 1e-12
    assert np.max(np.abs(kernels.gaussian_capacity(A, 1.7, 0.3) - fallback)) <= TOL


def frames(seed: int, shape: tuple[int, ...]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = rng.integers(0, 256, size=shape, dtype=np.uint8)
    f[0] = 255  # the largest sums (16 x 16 x 255 = 65,280 at p = 16) are exact too
    return f


@pytest.mark.parametrize("p,c", [(1, 3), (2, 6), (4, 6), (4, 3), (8, 5), (16, 6)])
def test_pooled_sums_equal_the_numpy_path_exactly(p, c):
    f = frames(p, (5, 32 if p < 16 else 64, 48 if p < 16 else 64, c))
    ours = kernels.pooled_sums(f, p)
    with kernels.numpy_fallback():
        theirs = kernels.pooled_sums(f, p)
    b, h, w, _ = f.shape
    direct = f.reshape(b, h // p, p, w // p, p, c).sum(axis=(2, 4), dtype=np.int64)
    assert ours.dtype == theirs.dtype == np.float32 and ours.shape == (b, h // p, w // p, c)
    assert np.array_equal(ours, theirs) and np.array_equal(ours, direct)


def test_pooled_sums_refuse_bad_input():
    with pytest.raises(ValueError, match="divide the frame size"):
        kernels.pooled_sums(np.zeros((1, 10, 8, 3), np.uint8), 4)
    with pytest.raises(ValueError, match="1..16"):
        kernels.pooled_sums(np.zeros((1, 32, 32, 3), np.uint8), 32)
    with pytest.raises(ValueError, match="uint8"):
        kernels.pooled_sums(np.zeros((1, 8, 8, 3), np.float32), 4)


def test_only_the_kernels_module_imports_the_extension():
    importers = []
    sources = [*(ROOT / "empbench").rglob("*.py"), *(ROOT / "plugins").rglob("*.py"),
               *(ROOT / "benchmarks").glob("*.py")]
    for path in sources:
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import | ast.ImportFrom) else []
            module = node.module if isinstance(node, ast.ImportFrom) else None
            if "empbench_latent.native" in names or module == "empbench_latent.native" or (
                    module == "empbench_latent" and "native" in names):
                importers.append(path.relative_to(ROOT).as_posix())
    assert importers == ["plugins/empbench_latent/kernels.py"]


def test_environment_variable_forces_the_numpy_path():
    code = "from empbench_latent import kernels; print(kernels.NATIVE, kernels.AVAILABLE)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "EMPBENCH_NATIVE": "0"},
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", str(kernels.AVAILABLE)]
