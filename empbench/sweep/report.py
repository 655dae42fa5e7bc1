"""What a sweep shows: a live progress line (done / running / failed, ETA) and the final summary table."""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import IO, Any


def primary_metric() -> str:
    """The metric a sweep's progress and summary show: the first registered one with a direction."""
    from empbench.contract.registry import get_plugins

    return get_plugins().headline(directed=True)[0].name


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


@dataclasses.dataclass
class CellReport:
    """One row of the summary: a cell's final state in this sweep."""

    key: str
    status: str  # done | failed | cancelled | pending
    wall_seconds: float | None = None
    headline: float | None = None
    run_dir: str | None = None
    error: str | None = None
    earlier: bool = False  # done by an earlier session of the sweep (before --resume)


class Progress:
    """Prints ``sweep: 3/8 done, 2 running, 1 failed | 0m42s elapsed, ETA 1m10s`` whenever it changes."""

    def __init__(self, total: int, *, enabled: bool = True, stream: IO[str] | None = None) -> None:
        self.total = total
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.started = time.monotonic()
        self.walls: list[float] = []
        self._last = ""
        self._last_time = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def line(self, done: int, running: int, failed: int, parallel: int) -> str:
        """The progress text; the ETA is the mean cell time of this session times the cells left per slot."""
        left = self.total - done - failed
        eta = None
        if self.walls:
            eta = sum(self.walls) / len(self.walls) * left / max(1, parallel)
        elif left == 0:
            eta = 0.0
        return (f"sweep: {done}/{self.total} done, {running} running, {failed} failed | "
                f"{_duration(time.monotonic() - self.started)} elapsed, ETA {_duration(eta)}")

    def update(self, done: int, running: int, failed: int, parallel: int, *, force: bool = False) -> None:
        if not self.enabled:
            return
        text = self.line(done, running, failed, parallel)
        counts = text.split("|")[0]
        now = time.monotonic()
        if not force and counts == self._last.split("|")[0] and now - self._last_time < 30:
            return
        self._last, self._last_time = text, now
        if self._tty:
            self.stream.write("\r\033[K" + text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled and self._tty and self._last:
            self.stream.write("\n")
            self.stream.flush()


def summary_table(rows: list[CellReport], *, wall_seconds: float, extra: dict[str, Any] | None = None) -> str:
    """The end-of-sweep table: every cell with its status, wall time and headline metric, then the totals."""
    width = max([len("cell")] + [len(r.key) for r in rows])
    lines = [f"{'cell':<{width}}  {'status':<9}  {'wall s':>8}  {primary_metric():>8}",
             f"{'-' * width}  {'-' * 9}  {'-' * 8}  {'-' * 8}"]
    for r in rows:
        status = r.status + ("*" if r.earlier else "")
        wall = f"{r.wall_seconds:.1f}" if r.wall_seconds is not None else "-"
        head = f"{r.headline:.3f}" if r.headline is not None else "-"
        line = f"{r.key:<{width}}  {status:<9}  {wall:>8}  {head:>8}"
        if r.error:
            line += f"  {r.error.splitlines()[0][:120]}"
        lines.append(line)
    counts = {s: sum(r.status == s for r in rows) for s in ("done", "failed", "cancelled", "pending")}
    total = (f"{len(rows)} cells: {counts['done']} done, {counts['failed']} failed"
             + (f", {counts['cancelled']} cancelled" if counts["cancelled"] else "")
             + (f", {counts['pending']} not run" if counts["pending"] else "")
             + f"; wall time {wall_seconds:.1f} s")
    if any(r.earlier for r in rows):
        total += " (* done before this --resume)"
    lines += ["", total]
    for key, value in (extra or {}).items():
        lines.append(f"{key}: {value}")
    return "\n".join(lines)
