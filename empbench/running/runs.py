"""The life cycle of a run folder, shared by ``empbench run``, ``empbench rl`` and every sweep cell.

A run stages into ``OUT/.<run-id>.partial`` and renames it to ``OUT/<run-id>`` when it is complete, so a run
folder with a ``metrics.json`` is always a whole result; a run that fails still leaves ``OUT/<run-id>/error.json``
(and whatever its recording had flushed). Run ids are unique across concurrent processes: the staging folder is
claimed with an exclusive ``mkdir``, and a name already taken gets ``.2``, ``.3`` ... after its time stamp.

Also here: the checks of a run's seed and counts, and how every run seeds numpy's and torch's generators. What names
run folders and result files is :mod:`empbench.running.names`'; what a result records of how it was made,
:mod:`empbench.running.provenance`'.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import itertools
import os
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.errors import EmpbenchError, WriteError, is_write_fault, writing
from empbench.base.seeding import seed_torch

DEFAULT_OUT = Path("empbench-runs")
SEED_LIMIT = 2**32 - 1  # numpy's legacy seeding, which stable-baselines3 and gymnasium use, stops here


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
        if is_write_fault(exc):
            raise WriteError(folder, exc, stage="setup", hint=f"pass {flag} a folder you can write to") from exc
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


#: what a finished run folder holds and a failed one must not (it would look like a result): removed on failure
RESULT_FILES = ("metrics.json", "landscape.npz", "landscape.png", "trajectories.npz", "rl.png")
OUT_HINT = "pass --out a folder on another file system"


@contextmanager
def staged(out: Path, name: str, *, description: str, error_fields: dict[str, Any], layout: str = "run",
           command: list[str]) -> Iterator[StagedRun]:
    """Stage a run folder ``OUT/<stamp>-<name>`` with a recording; rename it on success, else write error.json.

    The body writes its files into ``run.dir``; after a clean exit ``run.dir`` is the final folder. A write the file
    system refuses, anywhere in the body (the run's own files, a plugin's files in its work folder, the recording),
    leaves as a :class:`~empbench.base.errors.WriteError` naming the path, the stage and the fix, and saying where the
    error.json is, or that it could not be written either (then the ``.partial`` folder stays, holding no result)."""
    from empbench.viewing.recording import Recording  # the only module that imports rerun

    out = Path(out)
    check_writable(out, "--out")
    with writing("setup", hint=OUT_HINT):
        run_id, staging = claim_run_id(out, name)
        try:
            recording = Recording(staging / "run.rrd", run_id=run_id, description=description, layout=layout)
        except BaseException:
            _remove_empty(staging)
            raise
    run = StagedRun(run_id, staging, recording)
    try:
        yield run
        run.recording.close()
        os.replace(staging, out / run_id)
    except BaseException as exc:
        fault = WriteError.of(exc).at(run.stage, hint=OUT_HINT) if isinstance(exc, OSError) and is_write_fault(exc) \
            else None
        reported = fault if fault is not None else exc
        kept = _fail(run, out, {"run_id": run_id, **error_fields, "stage": run.stage,
                                "error": f"{type(reported).__name__}: {reported}", "traceback": traceback.format_exc(),
                                "command": command})
        if fault is None:
            raise
        fault.note = fault.note or kept
        if fault is exc:
            raise
        raise fault from exc
    run.dir = out / run_id


def _fail(run: StagedRun, out: Path, error: dict[str, Any]) -> str:
    """Close the failed run's recording, remove what would look like a result, write error.json and rename the
    folder, as far as the file system lets; returns what was kept, for the error's message."""
    staging, final = run.dir, out / run.run_id
    try:  # a recording on a full disk takes no more
        run.recording.log_text(f"run failed: {error['error']}", level="ERROR")
        run.recording.close()
    except Exception:  # noqa: BLE001 - the run's own error is the one to report
        pass
    for name in RESULT_FILES:
        try:
            (staging / name).unlink(missing_ok=True)
        except OSError:
            pass
    try:
        atomic.write_json(staging / "error.json", error)
        os.replace(staging, final)
    except OSError as exc:
        return (f"its error.json could not be written either ({exc.strerror}); what the run wrote is in {staging}, "
                "which holds no result")
    run.dir = final
    return f"the failed run's error.json is in {final}"


def _remove_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass
