"""The sweep driver: schedule every cell on an engine, record everything in the manifest, resume, cancel.

Layout of a sweep folder ``OUT``::

    OUT/manifest.jsonl   append-only, fsync'd event log (see empbench.sweep.manifest)
    OUT/runs/<run-id>/   each cell's run folder, exactly as `empbench run --out OUT/runs` writes it
    OUT/logs/<cell>.log  each cell's output (local engine)
    OUT/ray/             the private Ray instance's temp dir (Ray engine, when the path is short enough)

The driver is the only writer of the manifest, of installed run folders and of leaderboard result files
(the cell's record saved after its run folder is complete; then the ``done`` event), so a SIGKILL at any moment
loses at most the cells in flight, which ``--resume`` redoes. SIGINT / SIGTERM cancel cleanly: running cells
are stopped, recorded as ``cancelled``, the engine is closed (``ray.shutdown()``) in ``finally``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from empbench.base.errors import EmpbenchError, WriteError, writing
from empbench.sweep.engines import make_engine
from empbench.sweep.grid import Cell, GridSpec, Resources
from empbench.sweep.manifest import Manifest, cell_states, read_events
from empbench.sweep.report import CellReport, Progress, primary_metric, summary_table
from empbench.sweep.worker import FORWARDED_ENV

DEFAULT_OUT = Path("empbench-sweep")
POLL_SECONDS = 0.25


@dataclasses.dataclass
class SweepConfig:
    """Everything that defines a sweep (the CLI's flags). ``grid`` may be None only with ``resume``."""

    grid: GridSpec | None
    out: Path = DEFAULT_OUT
    engine: str = "local"
    workers: int | None = None
    address: str | None = None
    resources: Resources = dataclasses.field(default_factory=Resources)
    device: str = "cpu"
    leaderboard: Path | None = None  # record each cell's result there (only when asked, as `empbench run`)
    resume: bool = False
    progress: bool = True
    command: list[str] | None = None


@dataclasses.dataclass
class SweepSummary:
    """What a sweep did: one row per cell, the wall time, and where things are."""

    rows: list[CellReport]
    wall_seconds: float
    out: Path
    manifest: Path
    tables: list[Path]
    cancelled_by: str | None = None
    replaced: list[str] = dataclasses.field(default_factory=list)  # a line per result file whose row was replaced
    refused: list[str] = dataclasses.field(default_factory=list)  # a line per result not recorded (other settings)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.rows)

    def table(self) -> str:
        """The printed summary table, then every replaced and every refused result file."""
        from empbench.running.records import replacement_lines

        extra: dict[str, Any] = {"manifest": self.manifest}
        if self.tables:
            extra["leaderboard tables"] = ", ".join(str(t) for t in self.tables)
        if self.cancelled_by:
            extra["cancelled by"] = f"{self.cancelled_by}; continue with --resume --out {self.out}"
        elif self.count("failed"):
            extra["failed cells"] = f"see their errors in the manifest and logs; redo them with --resume --out " \
                                    f"{self.out}"
        lines = [summary_table(self.rows, wall_seconds=self.wall_seconds, extra=extra)]
        return "\n".join([*lines, *replacement_lines(self.replaced, self.refused)])


class _Stop:
    signum: int | None = None


@contextlib.contextmanager
def _cancel_on_signals() -> Iterator[_Stop]:
    """SIGINT / SIGTERM set a flag the scheduling loop checks; a second one interrupts at once."""
    stop = _Stop()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: Any) -> None:
        if stop.signum is not None:
            raise KeyboardInterrupt
        stop.signum = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_command(cell: Cell, *, device: str, runs: Path, leaderboard: Path | None) -> list[str]:
    """The ``empbench run`` command a cell is equivalent to (recorded as the run's provenance)."""
    cmd = ["empbench", "run", cell.estimator, cell.env, "--preset", cell.preset, "--seed", str(cell.seed)]
    if device != "cpu":
        cmd += ["--device", device]
    if leaderboard is not None:
        cmd += ["--leaderboard", str(leaderboard)]
    return cmd + ["--out", str(runs), "--no-progress"]


def _install(runs: Path, name: str, files: dict[str, bytes]) -> Path:
    """Write a run folder returned by a remote worker into ``runs/`` (staged, then renamed)."""
    final = runs / name
    staging = runs / f".{name}.installing"
    if staging.exists():
        shutil.rmtree(staging)
    for rel, data in files.items():
        target = staging / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise EmpbenchError(f"a worker returned a file outside its run folder: {rel!r}")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    staging.mkdir(parents=True, exist_ok=True)
    if final.exists():
        shutil.rmtree(final)
    os.replace(staging, final)
    return final


def check_rows(cells: list[Cell], board: Path, device: str) -> None:
    """Refuse, before anything runs, a sweep that would replace a result file holding a row of other settings (the
    settings known before a run: scene, grid, reference, channel estimated, device)."""
    from empbench.running.records import RowConflict, RunRecord, check_replaceable
    from empbench.running.runner import RunConfig, plan, planned_row

    refused = []
    for cell in cells:
        config = RunConfig(estimator=cell.estimator, env=cell.env, seed=cell.seed, preset=cell.preset,
                           device=device, leaderboard=board)
        path = board / "results" / f"{cell.key}.json"
        if not path.is_file():
            continue
        info, preset, scene, grid, reference = plan(config)
        planned = planned_row(config, info, preset, scene, grid, reference)
        try:
            check_replaceable(board, RunRecord.from_json(planned).path(board), planned, RunRecord.KIND)
        except RowConflict as exc:
            refused.append(str(exc).split(", so it is not replaced")[0])
    if refused:
        raise RowConflict(f"the sweep would replace {len(refused)} result file(s) holding rows made with other "
                          f"settings: {'; '.join(refused)}. Nothing was run: delete those files to replace them, or "
                          "pass --leaderboard another folder")


def _load_definition(config: SweepConfig, out: Path, events: list[dict[str, Any]]
                     ) -> tuple[GridSpec, Resources, str, Path | None]:
    """The grid and settings of this sweep: the config's, or on --resume the manifest's."""
    manifest = out / "manifest.jsonl"
    if not config.resume:
        if events:
            raise EmpbenchError(f"{str(out)!r} already holds a sweep ({manifest}); continue it with --resume, or pass "
                                "another --out")
        if config.grid is None:
            raise EmpbenchError("no grid: pass --estimators and --envs (and --seeds), or --grid FILE.toml")
        board = Path(config.leaderboard).resolve() if config.leaderboard is not None else None
        return config.grid, config.resources, config.device, board
    starts = [e for e in events if e.get("event") == "sweep"]
    if not starts:
        raise EmpbenchError(f"nothing to resume: {str(manifest)!r} has no sweep in it; start the sweep without "
                            "--resume (and check --out)")
    first = starts[0]
    grid = GridSpec.from_dict(first["grid"])
    if config.grid is not None and [c.key for c in config.grid.cells()] != [c.key for c in grid.cells()]:
        raise EmpbenchError(f"the sweep in {str(out)!r} was started with another grid ({json.dumps(first['grid'])}); "
                            "resume it without grid flags, or start the new grid with another --out")
    board = Path(first["leaderboard"]) if first.get("leaderboard") else None
    return grid, Resources(**first["resources"]), first["device"], board


def run_sweep(config: SweepConfig) -> SweepSummary:
    """Run (or resume) a sweep to the end, or until SIGINT / SIGTERM; see the module docstring.

    A write the file system refuses (the manifest, a result file, a table, or a cell's own run folder: a full disk,
    an I/O error, no permission) stops the sweep: no more cells start, running ones are cancelled, and it raises a
    :class:`~empbench.base.errors.WriteError` naming the path, the stage and the fix (``--resume`` continues)."""
    from empbench.boards.leaderboard import regenerate
    from empbench.contract.registry import get_plugins
    from empbench.running.provenance import git_commit, hardware, package_versions
    from empbench.running.records import RowConflict, RunRecord, record_into
    from empbench.running.runs import check_writable

    started = time.monotonic()
    primary = primary_metric()
    out = Path(config.out).resolve()
    manifest_path = out / "manifest.jsonl"
    events = read_events(manifest_path)
    grid, resources, device, board = _load_definition(config, out, events)
    cells = grid.cells()  # names checked before anything is written
    states = cell_states(events)
    runs = out / "runs"
    resume_hint = f"continue with `empbench sweep --resume --out {out}`"

    rows: dict[str, CellReport] = {c.key: CellReport(c.key, "pending") for c in cells}
    todo: deque[Cell] = deque()
    for cell in cells:
        last = states.get(cell.key)
        run_dir = Path(last["run_dir"]) if last and last.get("run_dir") else None
        if last and last["event"] == "done" and run_dir and (run_dir / "metrics.json").is_file():
            rows[cell.key] = CellReport(cell.key, "done", last.get("wall_seconds"),
                                        (last.get("headline") or {}).get(primary), str(run_dir),
                                        earlier=True)
        else:
            todo.append(cell)
    if board is not None:  # before anything runs: a folder that takes files, and no row of other settings replaced
        check_writable(board / "results", "--leaderboard")
        check_rows(list(todo), board, device)
        for cell in cells:
            row = rows[cell.key]
            if row.earlier and row.run_dir is not None:
                earlier = RunRecord.read(Path(row.run_dir) / "metrics.json")
                if not earlier.path(board).is_file():  # restore a deleted result from its run folder
                    with writing("record", hint="pass --leaderboard a folder on another file system"):
                        record_into(board, earlier)

    with writing("sweep setup", hint="pass --out a folder on another file system"):
        engine = make_engine(config.engine, out, workers=config.workers, resources=resources,
                             address=config.address, device=device)
    env_vars = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
    progress = Progress(len(cells), enabled=config.progress)
    cancelled_by = None
    manifest = None
    replaced: list[str] = []
    refused: list[str] = []
    fault: list[WriteError] = []  # the first write the file system refused; the sweep stops on it
    resumable = bool(events)  # the manifest holds the sweep, so --resume can continue it
    try:
        manifest = Manifest.open(manifest_path)
        manifest.append("sweep", resume=config.resume, grid=grid.as_dict(), cells=[c.key for c in cells],
                        todo=[c.key for c in todo], resources=resources.as_dict(), device=device,
                        leaderboard=str(board) if board else None, out=str(out), engine=engine.describe(),
                        command=config.command, git_commit=git_commit(), versions=package_versions(),
                        hardware=hardware(), pid=os.getpid())
        resumable = True
        if not config.resume:
            for cell in cells:
                manifest.append("scheduled", cell=cell.key, **cell.as_dict())
        attempts = {c.key: sum(1 for e in events if e.get("event") == "running" and e.get("cell") == c.key)
                    for c in cells}

        def record_cell(metrics: dict[str, Any], run_dir: str | None) -> str | None:
            """Record a done cell's row into the leaderboard; the result file, or None (refused: other settings)."""
            if board is None:
                return None
            source = Path(run_dir) if run_dir else None
            try:
                with writing("record", hint="pass --leaderboard a folder on another file system"):
                    recorded = record_into(board, RunRecord.from_json(metrics, source=source))
            except RowConflict as exc:
                refused.append(f"{exc}; the run is complete in {run_dir}")
                return None
            if recorded.replaced is not None:
                replaced.append(recorded.describe())
            return str(recorded.path)

        def handle(cell: Cell, outcome: dict[str, Any]) -> None:
            assert manifest is not None
            files = outcome.pop("files", None)
            run_dir = outcome.get("run_dir")
            if files:
                with writing("install a cell's run folder", hint="pass --out a folder on another file system"):
                    run_dir = str(_install(runs, outcome["run_name"], files))
            common = {"cell": cell.key, "run_dir": run_dir, "wall_seconds": outcome.get("wall_seconds"),
                      "host": outcome.get("host"), "pid": outcome.get("pid"), "node_id": outcome.get("node_id"),
                      "log": outcome.get("log")}
            if outcome.get("status") == "done":
                metrics = outcome["metrics"]
                result = record_cell(metrics, run_dir)
                headline = {m.name: metrics["metrics"].get(m.name) for m in get_plugins().headline()}
                manifest.append("done", result=result, run_id=metrics.get("run_id"), headline=headline, **common)
                progress.walls.append(float(outcome.get("wall_seconds") or 0.0))
                rows[cell.key] = CellReport(cell.key, "done", outcome.get("wall_seconds"),
                                            headline.get(primary), run_dir)
            else:
                error = outcome.get("error") or "unknown error"
                rows[cell.key] = CellReport(cell.key, "failed", outcome.get("wall_seconds"), None, run_dir, error)
                if outcome.get("write_fault") and not fault:  # its disk is full (or failing): so are the next cells'
                    fault.append(WriteError(outcome["write_fault"]["path"],
                                            OSError(outcome["write_fault"]["errno"],
                                                    os.strerror(outcome["write_fault"]["errno"])),
                                            stage=f"{outcome['write_fault'].get('stage')} of cell {cell.key}",
                                            hint="pass --out a folder on another file system"))
                manifest.append("failed", error=error, traceback=outcome.get("traceback"), **common)

        def counts() -> tuple[int, int, int]:
            done = sum(r.status == "done" for r in rows.values())
            failed = sum(r.status == "failed" for r in rows.values())
            return done, len(engine.running()), failed

        with _cancel_on_signals() as stop:
            progress.update(*counts(), parallel=max(1, engine.slots()), force=True)
            while (todo or engine.running()) and stop.signum is None and not fault:
                free = engine.slots()
                while free > 0 and todo and stop.signum is None:
                    cell = todo.popleft()
                    attempts[cell.key] += 1
                    spec = {**cell.as_dict(), "device": device, "out": str(runs), "threads": resources.threads,
                            "env_vars": env_vars, "command": run_command(cell, device=device, runs=runs,
                                                                         leaderboard=board)}
                    info = engine.submit(cell, spec)
                    manifest.append("running", cell=cell.key, attempt=attempts[cell.key], engine=engine.name,
                                    **info)
                    free -= 1
                for cell, outcome in engine.wait(POLL_SECONDS):
                    try:
                        handle(cell, outcome)
                    except WriteError as exc:
                        fault.append(exc)
                        break
                progress.update(*counts(), parallel=len(engine.running()) + max(0, engine.slots()))
            if stop.signum is not None or fault:
                cancelled_by = signal.Signals(stop.signum).name if stop.signum is not None else None
                for cell in engine.cancel_all():
                    rows[cell.key] = CellReport(cell.key, "cancelled")
                    if manifest.fault is None:
                        manifest.append("cancelled", cell=cell.key, signal=cancelled_by,
                                        reason=str(fault[0]) if fault else None)
        progress.finish()
    except WriteError as exc:
        fault.append(exc)
    finally:
        try:
            engine.close()
        finally:
            if manifest is not None:
                final = [rows[c.key].status for c in cells]
                if manifest.fault is None:
                    try:
                        manifest.append("end", done=final.count("done"), failed=final.count("failed"),
                                        cancelled=final.count("cancelled"), pending=final.count("pending"),
                                        signal=cancelled_by, wall_seconds=time.monotonic() - started)
                    except WriteError as exc:
                        fault.append(exc)
                manifest.close()
    if fault:
        first = fault[0]
        again = resume_hint if resumable else "run the sweep again"
        first.note = first.note or (f"the sweep stopped; {sum(r.status == 'done' for r in rows.values())} of "
                                    f"{len(cells)} cells are done; {again} once the file system takes writes")
        raise first

    tables: list[Path] = []
    if board is not None and any(r.status == "done" for r in rows.values()):
        try:
            with writing("leaderboard", note=f"every result file is written; {resume_hint} (or run `empbench "
                                             f"leaderboard --dir {board}`) once there is space"):
                tables = [path for path in regenerate(board) if path.suffix == ".md"]  # the figures beside them too
        except WriteError:
            raise
        except EmpbenchError as exc:
            raise EmpbenchError(f"the sweep finished but the leaderboard tables could not be regenerated: {exc}") \
                from exc
    return SweepSummary([rows[c.key] for c in cells], time.monotonic() - started, out, manifest_path, tables,
                        cancelled_by, replaced, refused)
