"""Running the suite: the tasks as a sweep (``empbench.sweep``: manifest, engines, resume), then each finished run
scored against its task's truth and, with a leaderboard, written as a suite result and tabled."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from empbench.base.errors import writing
from empbench.base.locks import folder_lock
from empbench.maths.metrics import UNDEFINED, across_channels
from empbench.running.records import RowConflict, SuiteRecord, record_into, replacement_lines
from empbench.suite.tasks import Task, select


@dataclasses.dataclass
class SuiteConfig:
    estimators: str
    pattern: str | None = None
    preset: str | None = None
    seeds: str = "0"
    engine: str = "local"
    workers: int | None = None
    out: Path = Path("empbench-suite")
    leaderboard: Path | None = None
    resume: bool = False
    progress: bool = True
    command: list[str] | None = None


@dataclasses.dataclass
class SuiteReport:
    results: list[SuiteRecord]
    failed: list[str]
    written: list[Path]
    manifest: Path
    replaced: list[str] = dataclasses.field(default_factory=list)  # a line per result file whose row was replaced
    refused: list[str] = dataclasses.field(default_factory=list)  # a line per result not recorded (other settings)

    def table(self) -> str:
        lines = [result_table(self.results, failed=self.failed, written=self.written, manifest=self.manifest)]
        return "\n".join([*lines, *replacement_lines(self.replaced, self.refused)])


def _fmt(x: Any, digits: int = 6) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    x = float(x)
    return f"{x:.2e}" if x != 0 and abs(x) < 1e-3 else f"{x:.{digits}f}"


def _score(scores: dict[str, Any], name: str, digits: int = 6) -> str:
    """A score's cell: ``·`` for an absolute error across channels, ``undefined`` where it does not exist."""
    why = (scores.get(UNDEFINED) or {}).get(name)
    if across_channels(why) or (why is None and name not in scores):
        return "·"
    return "undefined" if scores.get(name) is None else _fmt(scores[name], digits)


def result_table(results: list[SuiteRecord], *, failed: tuple[str, ...] | list[str] = (),
                 written: tuple[Path, ...] | list[Path] = (),
                 manifest: Path | None = None) -> str:
    """The printed table: one row per run (nats; errors only where the estimator estimates the truth's channel)."""
    head = ["task", "estimator", "seed", "truth", "estimate", "error", "log-ratio", "spearman", "in-bracket",
            "top10-iou", "fit s"]
    rows = [head]
    for r in results:
        s = r.scores
        truth = r.truth["value"] if r.truth["flat"] else None
        rows.append([r.task, r.estimator + (" (collapsed)" if s.get("collapsed") else ""), str(r.seed), _fmt(truth),
                     _fmt(s["estimate_mean"]), _score(s, "error_nats"), _score(s, "log_ratio"),
                     _score(s, "spearman", 3) if not r.truth["flat"] else "",
                     _score(s, "inside_bracket", 3) if not r.truth["flat"] else "",
                     _score(s, "top10_iou", 3) if not r.truth["flat"] else "",
                     _fmt((r.cost or {}).get("fit_seconds"), 2)])
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    lines.append("(empowerment in nats; error = estimate - truth and in-bracket = the fraction of states inside the "
                 "reference's certified bracket, shown only where the estimator estimates the truth's channel, '·' "
                 "elsewhere; 'undefined' where a score does not exist: `empbench metrics`)")
    for key in failed:
        lines.append(f"FAILED: {key} (see the manifest and its log)")
    if manifest is not None:
        lines.append(f"manifest: {manifest}")
    for path in written:
        lines.append(f"wrote {path}")
    return "\n".join(lines)


def truth_text(t: Task) -> str:
    """A task's truth as ``suite --list`` prints it: the value in nats (flat tasks), or what it is (landscapes)."""
    if t.truth_value is None:
        return "landscape: the reference (certified bracket)"
    return f"{t.truth_value():.6f}"


def task_listing(pattern: str | None = None) -> str:
    """``empbench suite --list``: every task with its family, dimensions, horizon, truth channel, truth (nats) and
    where the truth comes from."""
    rows = [["task", "family", "state", "k", "nu", "channel", "truth (nats)", "source"]]
    for t in select(pattern):
        rows.append([t.name, t.family, str(t.state_dim), str(t.horizon), str(t.actuators), t.truth_kind,
                     truth_text(t), t.truth_source])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def run_suite(config: SuiteConfig) -> SuiteReport:
    """Run the estimators on the selected tasks through the sweep machinery and score every finished run."""
    from empbench.running.records import suite_results as suite_results_root
    from empbench.running.runs import check_writable
    from empbench.suite import results as suite_results
    from empbench.suite.board import regenerate_suite
    from empbench.suite.tasks import task as get_task
    from empbench.sweep.driver import SweepConfig, run_sweep
    from empbench.sweep.grid import Resources, build_grid

    tasks = select(config.pattern)
    grid = build_grid(estimators=config.estimators, envs=[t.name for t in tasks], seeds=config.seeds,
                      preset=config.preset)
    cells = {c.key: c for c in grid.cells()}  # names checked before anything runs
    if config.leaderboard is not None:
        check_writable(suite_results_root(config.leaderboard), "--leaderboard")
    summary = run_sweep(SweepConfig(grid=grid, out=config.out, engine=config.engine, workers=config.workers,
                                    resources=Resources(), leaderboard=None, resume=config.resume,
                                    progress=config.progress,
                                    command=config.command))
    scored, failed, written, replaced, refused = [], [], [], [], []
    for row in summary.rows:
        if row.status != "done" or row.run_dir is None:
            failed.append(row.key)
            continue
        cell = cells[row.key]
        t = get_task(cell.env)
        scored.append(suite_results.build_result(t, Path(row.run_dir), command=config.command))
    if config.leaderboard is not None and scored:
        board = Path(config.leaderboard)
        with folder_lock(board, purpose="record suite results", what="leaderboard folder"):
            for result in scored:
                try:
                    with writing("record", hint="pass --leaderboard a folder on another file system",
                                 note=f"every run is complete in {config.out}"):
                        recorded = record_into(board, result)
                except RowConflict as exc:
                    refused.append(str(exc))
                    continue
                if recorded.replaced is not None:
                    replaced.append(recorded.describe())
            with writing("leaderboard", note=f"the result files are written; regenerate the tables with `empbench "
                                             f"leaderboard --dir {board}`"):
                written = regenerate_suite(board)  # reads the results inside the lock
    return SuiteReport(scored, failed, written, summary.manifest, replaced, refused)
