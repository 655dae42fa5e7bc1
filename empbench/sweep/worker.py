"""One sweep cell in its own process: exactly ``empbench run`` (``empbench.running.runner.run`` with a ``RunConfig``).

``execute(spec)`` runs a cell and returns its outcome (never raises for a failing run: the error and traceback
are in the outcome, the run folder keeps its ``error.json``). ``execute_packed(spec)`` does the same into a
private folder and returns the run folder's files in the outcome, for engines whose workers may not share the
driver's file system (Ray). ``python -m empbench.sweep.worker SPEC.json OUTCOME.json`` is the local engine's
entry point: it writes the outcome atomically.

A spec is a dict: ``estimator, env, preset, seed, device, out, threads, command, env_vars``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from empbench.base.errors import WriteError, is_write_fault

#: environment variables the driver forwards to every cell (when set), so cells see what the driver sees
#: (read at run time; MUJOCO_GL is not among them: empbench picks it at import, before a cell starts)
FORWARDED_ENV = ("EMPBENCH_CACHE", "EMPBENCH_DISABLE_PLUGIN_AUTOLOAD")


def _run_folder_of(out: Path, spec: dict[str, Any], before: set[str]) -> Path | None:
    """The run folder a failed run left (its name ends with estimator-env-preset-seed)."""
    from empbench.running.names import env_slug

    suffix = f"-{spec['estimator']}-{env_slug(spec['env'])}-{spec['preset']}-seed{spec['seed']}"
    new = sorted(p for p in out.iterdir() if p.name not in before and p.name.endswith(suffix) and p.is_dir())
    return new[-1] if new else None


def execute(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one cell in this process and return its outcome (``status`` is ``done`` or ``failed``)."""
    os.environ.update({k: str(v) for k, v in (spec.get("env_vars") or {}).items()})
    started = time.time()
    outcome: dict[str, Any] = {"status": "failed", "host": socket.gethostname(), "pid": os.getpid(),
                               "started_unix": started, "threads": int(spec.get("threads", 1))}
    out = Path(spec["out"])
    before: set[str] = set()
    try:
        import torch

        torch.set_num_threads(int(spec.get("threads", 1)))
        from empbench.running.runner import RunConfig, run

        out.mkdir(parents=True, exist_ok=True)
        before = {p.name for p in out.iterdir()}
        result = run(RunConfig(estimator=spec["estimator"], env=spec["env"], seed=int(spec["seed"]),
                               preset=spec["preset"], out=out, device=spec.get("device", "cpu"), progress=False,
                               leaderboard=None, command=list(spec.get("command") or [])))
        outcome.update(status="done", run_dir=str(result.run_dir), metrics=result.metrics)
    except BaseException as exc:  # noqa: BLE001 - a cell's failure is data, not a crash of the sweep
        outcome.update(error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc()[-4000:])
        if isinstance(exc, OSError) and is_write_fault(exc):  # a full disk or a failing one: the sweep stops on it
            fault = WriteError.of(exc).at("setup")  # before the run: the cell's --out folder
            outcome["write_fault"] = {"path": fault.path, "errno": fault.errno, "stage": fault.stage,
                                      "message": str(fault)}
        try:
            folder = _run_folder_of(out, spec, before) if out.is_dir() else None
        except OSError:
            folder = None
        outcome["run_dir"] = str(folder) if folder else None
        if isinstance(exc, KeyboardInterrupt):
            outcome["interrupted"] = True
    outcome["wall_seconds"] = time.time() - started
    return outcome


def _pack(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def exit_when_orphaned(interval: float = 0.5) -> threading.Thread | None:
    """Kill this process as soon as its parent (a Ray worker's raylet) dies: its result could not be returned."""
    parent = os.getppid()
    if parent <= 1:
        return None

    def watch() -> None:
        while True:
            time.sleep(interval)
            if os.getppid() != parent:
                os.kill(os.getpid(), signal.SIGKILL)

    thread = threading.Thread(target=watch, name="empbench-orphan-watch", daemon=True)
    thread.start()
    return thread


def execute_packed(spec: dict[str, Any]) -> dict[str, Any]:
    """``execute`` into a private temporary folder; the run folder comes back as ``files`` and ``run_name``.

    Runs in a Ray worker (a fresh process per cell, ``max_calls=1``), which it kills if its raylet dies.
    """
    exit_when_orphaned()
    node_id, root = None, None
    try:
        import ray

        node_id = ray.get_runtime_context().get_node_id()
        # the node's Ray session folder: a killed cell's leftovers stay with the instance, not in /tmp
        root = Path(ray._private.worker._global_node.get_session_dir_path()) / "empbench-cells"  # type: ignore[attr-defined]
        root.mkdir(parents=True, exist_ok=True)
    except Exception:  # noqa: BLE001 - provenance and tidiness only
        root = None
    scratch = Path(tempfile.mkdtemp(prefix="empbench-cell-", dir=root))
    try:
        outcome = execute({**spec, "out": str(scratch)})
        folder = outcome.get("run_dir")
        if folder:
            outcome["run_name"] = Path(folder).name
            outcome["files"] = _pack(Path(folder))
        outcome["run_dir"] = None
        outcome["node_id"] = node_id
        return outcome
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"cancelled by signal {signal.Signals(signum).name}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the local engine's cell processes: ``SPEC.json OUTCOME.json``."""
    import json

    from empbench.base import atomic

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m empbench.sweep.worker SPEC.json OUTCOME.json", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _interrupt)  # the run records error.json instead of vanishing
    spec = json.loads(Path(args[0]).read_text())
    outcome = execute(spec)
    try:
        atomic.write_json(args[1], outcome)
    except WriteError as exc:  # the driver reports the cell as crashed, its log holds this line
        print(f"error: {exc.at('report the cell outcome')}", file=sys.stderr)
        return 2
    if outcome["status"] != "done":
        print(outcome.get("traceback") or outcome.get("error"), file=sys.stderr)
    return 0 if outcome["status"] == "done" else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
