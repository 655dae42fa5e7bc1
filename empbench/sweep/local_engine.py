"""The local engine: every cell in a fresh subprocess (``python -m empbench.sweep.worker``), N at a time.

Standard library only. Each cell process is started in its own session with its output in
``<sweep>/logs/<cell>.log`` and, on Linux, asks the kernel to SIGKILL it if the driver dies
(``PR_SET_PDEATHSIG``), so a killed driver leaves no orphan running. ``cancel_all`` sends SIGTERM (the run
writes its ``error.json``), waits a few seconds, then SIGKILLs the process group.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from empbench.sweep.grid import Cell, Resources

_PR_SET_PDEATHSIG = 1
GRACE_SECONDS = 5.0


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def _memory_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def default_workers(resources: Resources) -> int:
    """How many cells fit this machine at once: CPUs / cpus per cell, capped by available memory if declared."""
    n = max(1, int((os.cpu_count() or 1) // resources.cpus))
    avail = _memory_available()
    if resources.memory and avail:
        n = max(1, min(n, avail // resources.memory))
    return n


class _Job:
    def __init__(self, cell: Cell, proc: subprocess.Popen[bytes], outcome: Path, log: Path, started: float):
        self.cell, self.proc, self.outcome, self.log, self.started = cell, proc, outcome, log, started


class LocalEngine:
    """Runs cells as subprocesses of this driver, ``workers`` at a time."""

    name = "local"

    def __init__(self, work: Path, *, workers: int | None, resources: Resources) -> None:
        self.workers = workers or default_workers(resources)
        self.resources = resources
        self.logs = work / "logs"
        self.cells_dir = work / "cells"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.cells_dir.mkdir(parents=True, exist_ok=True)
        self.jobs: dict[str, _Job] = {}

    def describe(self) -> dict[str, Any]:
        """What goes into the manifest about this engine."""
        return {"engine": self.name, "workers": self.workers, "python": sys.executable}

    def slots(self) -> int:
        """How many more cells can start now."""
        return self.workers - len(self.jobs)

    def submit(self, cell: Cell, spec: dict[str, Any]) -> dict[str, Any]:
        """Start a cell's process; returns what the manifest's ``running`` event records."""
        stem = f"{cell.file_key}.{time.time_ns()}"
        spec_path = self.cells_dir / f"{stem}.spec.json"
        outcome = self.cells_dir / f"{stem}.outcome.json"
        spec_path.write_text(json.dumps(spec, default=str))
        log = self.logs / f"{cell.file_key}.log"
        env = dict(os.environ)
        threads = str(self.resources.threads)
        env.update(OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads, PYTHONUNBUFFERED="1")
        with open(log, "ab") as fh:
            proc = subprocess.Popen([sys.executable, "-m", "empbench.sweep.worker", str(spec_path), str(outcome)],
                                    stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True, preexec_fn=_die_with_parent)
        self.jobs[cell.key] = _Job(cell, proc, outcome, log, time.time())
        return {"pid": proc.pid, "log": str(log)}

    def running(self) -> list[Cell]:
        return [j.cell for j in self.jobs.values()]

    def wait(self, timeout: float) -> list[tuple[Cell, dict[str, Any]]]:
        """Outcomes of the cells that finished, waiting up to ``timeout`` seconds for the first."""
        deadline = time.monotonic() + timeout
        while True:
            finished = [(key, job) for key, job in self.jobs.items() if job.proc.poll() is not None]
            if finished or time.monotonic() >= deadline or not self.jobs:
                break
            time.sleep(0.05)
        results = []
        for key, job in finished:
            del self.jobs[key]
            results.append((job.cell, self._outcome(job)))
        return results

    def _outcome(self, job: _Job) -> dict[str, Any]:
        try:
            outcome = json.loads(job.outcome.read_text())
            job.outcome.unlink()
        except (OSError, json.JSONDecodeError):
            code = job.proc.returncode
            how = f"was killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with status {code}"
            outcome = {"status": "failed", "error": f"WorkerCrashed: the cell's process {how} before reporting; "
                                                    f"see {job.log}",
                       "traceback": _tail(job.log), "wall_seconds": time.time() - job.started,
                       "pid": job.proc.pid}
        outcome["log"] = str(job.log)
        return outcome

    def cancel_all(self) -> list[Cell]:
        """Stop every running cell (SIGTERM, then SIGKILL after a grace period); returns the cells stopped."""
        jobs = list(self.jobs.values())
        for job in jobs:
            _signal_group(job.proc, signal.SIGTERM)
        deadline = time.monotonic() + GRACE_SECONDS
        for job in jobs:
            try:
                job.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _signal_group(job.proc, signal.SIGKILL)
            job.proc.wait()
        self.jobs.clear()
        return [j.cell for j in jobs]

    def close(self) -> None:
        """Leave nothing running."""
        if self.jobs:
            self.cancel_all()


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _tail(path: Path, n: int = 4000) -> str:
    try:
        return path.read_bytes()[-n:].decode(errors="replace")
    except OSError:
        return ""
