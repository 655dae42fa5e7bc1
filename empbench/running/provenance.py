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


def git_commit() -> str | None:
    src = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
        # result files written by runs (leaderboards/) do not make the code dirty
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "--",
                                ":/", ":(exclude,top)leaderboards"],
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def hardware() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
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
    return {"cpu": cpu, "cpu_count": os.cpu_count(), "gpu": gpu, "platform": platform.platform()}


def provenance(command: list[str], **extra: Any) -> dict[str, Any]:
    """The provenance block of a result: the rerunnable command, git commit, versions, hardware, time."""
    return {"command": rerunnable(command), "git_commit": git_commit(), "versions": package_versions(),
            "hardware": hardware(), **extra, "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")}


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
