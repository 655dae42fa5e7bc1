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
from empbench.base.errors import EmpbenchError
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
