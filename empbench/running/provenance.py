"""What every result records about how it was made: a command anyone can rerun, the git commit, package versions,
hardware, time, and the process's peak memory."""

from __future__ import annotations

import datetime as dt
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path
from typing import Any

VERSION_PACKAGES = ("empbench", "numpy", "scipy", "torch", "mujoco", "gymnasium", "dm-control", "rerun-sdk",
                    "pluggy", "stable-baselines3")


def rerunnable(command: list[str]) -> list[str]:
    """A recorded command without what only one machine has: no ``--out`` or ``--estimator-from`` (neither changes
    a result: a reused fit is the one a fresh fit of the same seed gives) and a ``--leaderboard`` folder by its name
    alone."""
    out: list[str] = []
    args = iter(command)
    for arg in args:
        flag, eq, value = arg.partition("=")
        if flag in ("--out", "--leaderboard", "--estimator-from"):
            value = value if eq else next(args, "")
            out += ["--leaderboard", Path(value).name] if flag == "--leaderboard" else []
            continue
        out.append(arg)
    return out


def package_versions(extra: tuple[str, ...] = ()) -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for name in VERSION_PACKAGES + extra:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = platform.python_version()
    return out


# what a run's result cannot depend on: the result files runs write, and prose (the docs, the research record and
# the top level's Markdown); a change to anything else marks the commit ``-dirty``
NOT_CODE = ("leaderboards", "docs", "research", "*.md")


def git_commit(src: Path | None = None) -> str | None:
    """HEAD of the checkout that holds ``src`` (default: this package's), ``-dirty`` where a tracked file outside
    :data:`NOT_CODE` differs from it; None outside a git checkout."""
    src = src or Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "--", ":/",
                                *(f":(exclude,top){path}" for path in NOT_CODE)],
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


#: Vector instruction sets that decide how MKL and oneDNN round: two CPUs sold under one name (an "AMD EPYC" of two
#: generations) can differ here, and a learned estimator's seed then gives another result.
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def hardware() -> dict[str, Any]:
    """The machine a result ran on: the CPU's name, count and vector instruction sets (:data:`SIMD_FLAGS` it has,
    Linux only: an empty list elsewhere), the GPU if any, and the platform."""
    cpu = platform.processor() or platform.machine()
    simd: list[str] = []
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        cpu = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), cpu)
        flags = set(next((ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")), []))
        simd = [f for f in SIMD_FLAGS if f in flags]
    except OSError:
        pass
    gpu = None
    try:
        if "torch" in sys.modules:  # the run used torch: ask it; else do not pay torch's import to find out
            torch = sys.modules["torch"]
            if torch.cuda.is_available():
                gpu = torch.cuda.get_device_name(0)
        else:  # the NVIDIA driver's own record, if any
            for info in sorted(Path("/proc/driver/nvidia/gpus").glob("*/information")):
                gpu = next((ln.split(":", 1)[1].strip() for ln in info.read_text().splitlines()
                            if ln.startswith("Model:")), None)
                break
    except Exception:  # noqa: BLE001 - provenance only
        pass
    return {"cpu": cpu, "cpu_count": os.cpu_count(), "simd": simd, "gpu": gpu, "platform": platform.platform()}


def provenance(command: list[str], **extra: Any) -> dict[str, Any]:
    """The provenance block of a result: the rerunnable command, git commit, versions, hardware, time."""
    return {"command": rerunnable(command), "git_commit": git_commit(), "versions": package_versions(),
            "hardware": hardware(), **extra, "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")}


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
