"""The Ray engine: every cell is a Ray core task with ``max_calls=1`` (a fresh worker process per cell).

Without an address, ``ray.init`` starts a private local instance (no dashboard, its temp dir under the sweep
folder, or a fresh ``empbench-ray-*`` temp dir when that path would be too long for Ray's Unix sockets) and
``close`` shuts it down. A guardian process (:mod:`empbench.sweep.guardian`) kills whatever of the instance
survives a killed driver. With ``--address`` or ``RAY_ADDRESS`` it connects to a running cluster instead.

Cells run into a private folder on whichever node gets them and return their run folder's files, so the driver
alone writes the sweep folder: no shared file system is needed (a scene *file* must exist at the same path on
every node; registered env names need nothing).

Tasks have ``max_retries=0``: a dead worker is recorded as a failed cell (``--resume`` redoes it), never retried
silently. At most as many cells are in flight as the cluster's resources hold, so ``running`` means running.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from empbench.base.errors import EmpbenchError
from empbench.sweep import guardian
from empbench.sweep.grid import Cell, Resources

# Ray's socket paths (<temp>/session_<date>_<pid>/sockets/plasma_store) must fit AF_UNIX's 107 bytes
MAX_TEMP_DIR_CHARS = 40
INSTALL_HINT = "pip install 'empbench[ray]'"


def import_ray() -> Any:
    """``import ray``, or an error saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise EmpbenchError(f"--engine ray needs Ray, which is not installed ({exc}); install it with "
                            f"`{INSTALL_HINT}`, or use --engine local") from exc
    return ray


def _session_dir(ray: Any) -> Path | None:
    """The running local instance's session folder (unique to it), if Ray tells."""
    try:
        return Path(ray._private.worker._global_node.get_session_dir_path())
    except Exception:  # noqa: BLE001 - private API; the temp dir is the fallback
        return None


def ray_temp_dir(work: Path) -> tuple[Path, bool]:
    """Where a local Ray instance keeps its files, and whether it is a fresh temp dir to delete afterwards."""
    candidate = (work / "ray").resolve()
    if len(str(candidate)) <= MAX_TEMP_DIR_CHARS:
        candidate.mkdir(parents=True, exist_ok=True)
        return candidate, False
    return Path(tempfile.mkdtemp(prefix="empbench-ray-")), True


class RayEngine:
    """Runs cells as Ray tasks on a private local instance or on a cluster."""

    name = "ray"

    def __init__(self, work: Path, *, workers: int | None, resources: Resources, address: str | None = None
                 ) -> None:
        ray = import_ray()
        self.ray = ray
        self.resources = resources
        self.workers = workers
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.temp_dir: Path | None = None
        self.session_dir: Path | None = None
        self._guard = None
        self._delete_temp = False
        if ray.is_initialized():
            raise EmpbenchError("Ray is already initialised in this process; call ray.shutdown() first, or pass "
                                "the cluster's address with --address")
        if self.address:
            ray.init(address=self.address, log_to_driver=False)
        else:
            self.temp_dir, self._delete_temp = ray_temp_dir(work)
            num_cpus = int(workers * resources.cpus + 0.999) if workers else None
            ray.init(num_cpus=num_cpus, include_dashboard=False, _temp_dir=str(self.temp_dir), log_to_driver=False)
            self.session_dir = _session_dir(ray) or self.temp_dir
            self._guard = guardian.start(self.session_dir)
        from empbench.sweep.worker import execute_packed

        self._remote = ray.remote(max_calls=1, max_retries=0)(execute_packed)
        self.inflight: dict[Any, Cell] = {}

    def describe(self) -> dict[str, Any]:
        """What goes into the manifest about this engine."""
        ctx = self.ray.get_runtime_context()
        resources = self.ray.cluster_resources()
        return {"engine": self.name, "address": self.address, "ray": self.ray.__version__, "workers": self.workers,
                "temp_dir": str(self.temp_dir) if self.temp_dir else None,
                "session_dir": str(self.session_dir) if self.session_dir else None, "job_id": ctx.get_job_id(),
                "cluster_resources": {k: v for k, v in resources.items() if k in ("CPU", "GPU", "memory")}}

    def capacity(self) -> int:
        """Cells the cluster's resources hold at once (re-read every time: nodes may join or leave)."""
        total = self.ray.cluster_resources()
        fits = [total.get("CPU", 0.0) / self.resources.cpus]
        if self.resources.gpus:
            fits.append(total.get("GPU", 0.0) / self.resources.gpus)
        if self.resources.memory:
            fits.append(total.get("memory", 0.0) / self.resources.memory)
        n = max(1, int(min(fits) + 1e-9))
        return min(n, self.workers) if self.workers else n

    def slots(self) -> int:
        """How many more cells can start now."""
        return self.capacity() - len(self.inflight)

    def submit(self, cell: Cell, spec: dict[str, Any]) -> dict[str, Any]:
        """Submit a cell's task; returns what the manifest's ``running`` event records."""
        options: dict[str, Any] = {"num_cpus": self.resources.cpus, "num_gpus": self.resources.gpus}
        if self.resources.memory:
            options["memory"] = self.resources.memory
        ref = self._remote.options(**options).remote(spec)
        self.inflight[ref] = cell
        return {"task": ref.hex()}

    def running(self) -> list[Cell]:
        return list(self.inflight.values())

    def wait(self, timeout: float) -> list[tuple[Cell, dict[str, Any]]]:
        """Outcomes of the tasks that finished, waiting up to ``timeout`` seconds for the first."""
        if not self.inflight:
            return []
        ready, _ = self.ray.wait(list(self.inflight), num_returns=1, timeout=timeout)
        if ready:  # collect whatever else is already finished too
            ready, _ = self.ray.wait(list(self.inflight), num_returns=len(self.inflight), timeout=0)
        results = []
        for ref in ready:
            cell = self.inflight.pop(ref)
            try:
                outcome = self.ray.get(ref)
            except self.ray.exceptions.RayError as exc:  # RayTaskError, WorkerCrashedError, OutOfMemoryError...
                outcome = {"status": "failed", "error": f"{type(exc).__name__}: {str(exc).splitlines()[0]}",
                           "traceback": str(exc)[-4000:]}
            results.append((cell, outcome))
        return results

    def cancel_all(self) -> list[Cell]:
        """Force-cancel every task in flight; returns their cells."""
        cells = list(self.inflight.values())
        for ref in list(self.inflight):
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - best effort; shutdown follows
                pass
        self.inflight.clear()
        return cells

    def close(self) -> None:
        """Cancel what is left and shut Ray down (the local instance's processes go with it)."""
        try:
            if self.inflight:
                self.cancel_all()
        finally:
            self.ray.shutdown()
            guardian.release(self._guard)  # sweeps up any straggler of the private instance
            if self._delete_temp and self.temp_dir is not None:
                shutil.rmtree(self.temp_dir, ignore_errors=True)
