"""The sweep manifest: an append-only, fsync'd JSON-lines log of what happened to every cell.

One event per line, each with ``event`` and ``time`` (UTC); cell events carry ``cell`` (the cell key).
Events: ``sweep`` (start or resume, with grid and provenance), ``scheduled``, ``running``, ``done``, ``failed``,
``cancelled``, ``repaired`` (a torn last line was cut off) and ``end``. A cell's state is its last event.

Every line is written with one ``write`` and fsync'd before the driver goes on, so a SIGKILL can at most tear
the line being written; :meth:`Manifest.open` cuts such a torn tail off (and says so in a ``repaired`` event)
before appending, and :func:`read_events` skips it.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
from pathlib import Path
from typing import Any

from empbench.base.errors import EmpbenchError, WriteError, is_write_fault, writing

CELL_STATES = ("scheduled", "running", "done", "failed", "cancelled")
OUT_HINT = "pass --out a folder on another file system"


class ManifestError(EmpbenchError):
    """A manifest that cannot be read (other than a torn last line, which is tolerated)."""


def now_utc() -> str:
    """The current UTC time, ISO 8601 to the millisecond."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def _complete_length(data: bytes) -> int:
    """Length of the part of ``data`` made of whole lines (up to and including the last newline)."""
    return data.rfind(b"\n") + 1


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """Every event of a manifest; a torn (unterminated) last line is skipped, any other bad line is an error."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    events = []
    whole = data[:_complete_length(data)]
    for number, line in enumerate(whole.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            event = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ManifestError(f"manifest {str(path)!r} line {number} is not JSON ({exc.msg}); the file was edited "
                                "or corrupted: fix or delete that line, or start a new sweep with another --out") \
                from exc
        if not isinstance(event, dict) or "event" not in event:
            raise ManifestError(f"manifest {str(path)!r} line {number} is not a sweep event")
        events.append(event)
    return events


def cell_states(events: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The last event of every cell, by cell key."""
    states: dict[str, dict[str, Any]] = {}
    for event in events:
        if event.get("event") in CELL_STATES and "cell" in event:
            states[event["cell"]] = event
    return states


class Manifest:
    """An open manifest: :meth:`append` writes one fsync'd line."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd = fd
        self.fault: WriteError | None = None  # the write the file system refused; nothing is appended after it

    @classmethod
    def open(cls, path: str | Path) -> Manifest:
        """Open (creating) a manifest for appending, cutting off a torn last line first."""
        path = Path(path)
        with writing("sweep manifest", hint=OUT_HINT):
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        manifest = cls(path, fd)
        size = os.fstat(fd).st_size
        if size:
            data = path.read_bytes()
            keep = _complete_length(data)
            if keep < len(data):
                with writing("sweep manifest", hint=OUT_HINT):
                    os.ftruncate(fd, keep)
                    os.fsync(fd)
                manifest.append("repaired", dropped_bytes=len(data) - keep,
                                note="a torn last line (the driver was killed mid-write) was cut off")
        return manifest

    def append(self, event: str, **fields: Any) -> dict[str, Any]:
        """Append one event (``time`` added) and fsync it; returns the event written. A write the file system refuses
        raises :class:`~empbench.base.errors.WriteError`; the line is cut off again (a torn line would make the next
        one unreadable), and every later append raises the same error."""
        if self.fault is not None:
            raise self.fault
        record = {"event": event, "time": now_utc(), **fields}
        line = (json.dumps(record, sort_keys=True, default=str) + "\n").encode()
        before = os.fstat(self._fd).st_size
        try:
            written = os.write(self._fd, line)
            if written != len(line):  # a full disk takes part of a line
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            os.fsync(self._fd)
        except OSError as exc:
            if not is_write_fault(exc):
                raise
            try:
                os.ftruncate(self._fd, before)
            except OSError:
                pass
            self.fault = WriteError(self.path, exc, stage="sweep manifest", hint=OUT_HINT)
            raise self.fault from exc
        return record

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> Manifest:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
