"""The life cycle of a run folder, shared by ``empbench run``, ``empbench rl`` and every sweep cell.

A run stages into ``OUT/.<run-id>.partial`` and renames it to ``OUT/<run-id>`` when it is complete, so a run
folder with a ``metrics.json`` is always a whole result; a run that fails still leaves ``OUT/<run-id>/error.json``
(and whatever its recording had flushed). Run ids are unique across concurrent processes: the staging folder is
claimed with an exclusive ``mkdir``, and a name already taken gets ``.2``, ``.3`` ... after its time stamp.

Also here: the slugs that name run folders and leaderboard result files, where a result file goes, and the
provenance every result records (a command anyone can rerun, the git commit, versions, hardware).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import itertools
import json
import os
import platform
import resource
import subprocess
import sys
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.errors import EmpbenchError
from empbench.base.seeding import seed_torch

DEFAULT_OUT = Path("empbench-runs")
SEED_LIMIT = 2**32 - 1  # numpy's legacy seeding, which stable-baselines3 and gymnasium use, stops here
VERSION_PACKAGES = ("empbench", "numpy", "scipy", "torch", "mujoco", "gymnasium", "dm-control", "rerun-sdk",
                    "pluggy", "stable-baselines3")


def check_seed(seed: Any, flag: str = "--seed") -> None:
    """A seed is a whole number in [0, SEED_LIMIT]; anything else is refused naming the flag."""
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed <= SEED_LIMIT:
        raise EmpbenchError(f"{flag} must be a whole number from 0 to {SEED_LIMIT} (2**32 - 1), got {seed!r}; "
                            "pass a smaller seed, e.g. 0")


def check_whole(flag: str, value: Any, lo: int = 1, *, unit: str = "", hint: str = "") -> None:
    """A count flag is a whole number >= ``lo`` (not a bool); anything else is refused naming the flag."""
    if not isinstance(value, int) or isinstance(value, bool) or value < lo:
        raise EmpbenchError(f"{flag} must be a whole number{f' of {unit}' if unit else ''} >= {lo}, got {value!r}"
                            + (f" ({hint})" if hint else ""))


# ---------------------------------------------------------------------------------------------- slugs
def env_slug(env: str) -> str:
    """A file-system-safe name for an env (``dmc:pendulum-swingup`` -> ``dmc-pendulum-swingup``)."""
    from empbench.sim.scenes import is_path

    if is_path(env):
        return Path(env).stem
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in env)


def beta_label(beta: float) -> str:
    """``0``, ``1/800`` (when 1/beta is a whole number) or the number itself."""
    if beta == 0:
        return "0"
    inv = 1.0 / beta
    if abs(inv - round(inv)) < 1e-6 * inv and round(inv) > 1:
        return f"1/{int(round(inv))}"
    return f"{beta:g}"


def intrinsic_slug(form: str) -> str:
    """The file-name part of an intrinsic-reward form: empty for ``raw`` (older names stay valid), else ``-form``."""
    return "" if form == "raw" else f"-{form}"


def distinct_ppo_seed(seed: int, ppo_seed: int | None) -> int | None:
    """An RL run's PPO seed where it differs from its estimator's seed, else None (one seed for both, the default)."""
    return None if ppo_seed is None or ppo_seed == seed else ppo_seed


def ppo_seed_slug(seed: int, ppo_seed: int | None) -> str:
    """The file-name part of an RL run's own PPO seed: empty when it is the estimator's seed (older names stay
    valid), else ``-ppo<N>``."""
    own = distinct_ppo_seed(seed, ppo_seed)
    return "" if own is None else f"-ppo{own}"


def ppo_changes_slug(changes: dict[str, Any] | None) -> str:
    """The file-name part of an RL run's changes to its task's PPO settings: empty for none (older names stay
    valid), else ``-<field>-<value>`` for each, e.g. ``-train-reset-random``."""
    return "".join(f"-{key.replace('_', '-')}-{value}" for key, value in sorted((changes or {}).items()))


def rl_name(reward_source: str, preset: str, intrinsic: str, changes: dict[str, Any] | None, beta: float, seed: int,
            ppo_seed: int | None) -> str:
    """What names one RL experiment, in its run folder (after ``rl-<estimator>-<env>-``) and its result file:
    ``lookup-<preset>[-<form>][-<changes>]-beta<B>-seed<S>[-ppo<N>]``."""
    return (f"{reward_source}-{preset}{intrinsic_slug(intrinsic)}{ppo_changes_slug(changes)}"
            f"-beta{beta_label(beta).replace('/', 'over')}-seed{seed}{ppo_seed_slug(seed, ppo_seed)}")


def cell_key(env: str, estimator: str, preset: str, seed: int) -> str:
    """``<env-slug>/<estimator>/<preset>-seed<N>``: a sweep cell and the accuracy result file it writes."""
    return f"{env_slug(env)}/{estimator}/{preset}-seed{seed}"


def result_path(root: Path, metrics: dict[str, Any]) -> Path:
    """Where the leaderboard result file of a finished run goes under ``root`` (a leaderboards/ folder)."""
    if metrics.get("kind") != "rl":
        key = cell_key(metrics["env_slug"], metrics["estimator"], metrics["preset"], metrics["seed"])
        return Path(root) / "results" / f"{key}.json"
    name = rl_name(metrics["reward_source"], metrics["preset"], metrics.get("intrinsic") or "raw",
                   metrics.get("ppo_changes"), metrics["beta"], metrics["seed"], metrics.get("ppo_seed"))
    return Path(root) / "results" / "rl" / metrics["env_slug"] / metrics["estimator"] / f"{name}.json"


def read_result_files(paths: list[Path], what: str) -> list[dict[str, Any]]:
    """The parsed JSON of each result file; an unreadable one raises naming it (``what`` says which kind)."""
    results = []
    for path in paths:
        try:
            results.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise EmpbenchError(f"{what} {path} is unreadable ({exc}); delete it or re-run that run") from exc
    return results


# ---------------------------------------------------------------------------------------------- provenance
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


def seed_everything(seed: int) -> None:
    """Seed numpy's global generator and torch (if installed) the way every run does."""
    np.random.seed(seed % (2**32))
    seed_torch(seed)  # now, or when torch is first imported: a run that never needs torch never imports it


def check_writable(folder: Path, flag: str) -> None:
    """Create ``folder`` if needed and prove it writable, or raise naming the flag that chose it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}-{id(folder)}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise EmpbenchError(f"{flag} folder {str(folder)!r} is not writable ({exc.strerror}); pass {flag} with a "
                            "folder you can write to") from exc


# ---------------------------------------------------------------------------------------------- staging
@dataclasses.dataclass
class StagedRun:
    """A run in progress: ``dir`` is the staging folder until the run ends, then the final one."""

    run_id: str
    dir: Path
    recording: Any
    stage: str = "setup"  # what the run is doing; error.json records it


def claim_run_id(out: Path, name: str) -> tuple[str, Path]:
    """A run id no other process holds, and its staging folder, created exclusively."""
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S")
    for n in itertools.count(1):
        run_id = f"{stamp}{'' if n == 1 else f'.{n}'}-{name}"
        staging = out / f".{run_id}.partial"
        try:
            staging.mkdir()
        except FileExistsError:
            continue
        if not (out / run_id).exists():  # a finished run of the same name renamed its staging folder away
            return run_id, staging
        staging.rmdir()
    raise AssertionError("unreachable")


@contextmanager
def staged(out: Path, name: str, *, description: str, error_fields: dict[str, Any], layout: str = "run",
           command: list[str]) -> Iterator[StagedRun]:
    """Stage a run folder ``OUT/<stamp>-<name>`` with a recording; rename it on success, else write error.json.

    The body writes its files into ``run.dir``; after a clean exit ``run.dir`` is the final folder."""
    from empbench.viewing.recording import Recording  # the only module that imports rerun

    out = Path(out)
    check_writable(out, "--out")
    run_id, staging = claim_run_id(out, name)
    recording = Recording(staging / "run.rrd", run_id=run_id, description=description, layout=layout)
    run = StagedRun(run_id, staging, recording)
    try:
        yield run
        run.recording.close()
    except BaseException as exc:
        run.recording.log_text(f"run failed: {type(exc).__name__}: {exc}", level="ERROR")
        run.recording.close()
        atomic.write_json(staging / "error.json", {
            "run_id": run_id, **error_fields, "stage": run.stage, "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(), "command": command})
        os.replace(staging, out / run_id)
        run.dir = out / run_id
        raise
    os.replace(staging, out / run_id)
    run.dir = out / run_id
