"""Advisory locks on folders that several processes write, above all a leaderboard folder.

Every writer of a leaderboard folder (a result file recorded by ``run``, ``rl``, ``sweep`` or ``suite``; the tables and
figures regenerated from them) holds :func:`folder_lock` on it, and regeneration reads the result files inside the
lock: concurrent writers take turns, and the last table written lists every result file written before it.

The lock is an exclusive ``fcntl.flock`` on ``<folder>/.empbench.lock`` (the file stays; the lock is the kernel's).
The kernel drops it when its process exits, however it exits, so a killed writer never leaves a stale lock. It is
re-entrant within a thread (a function that locks may call another that locks the same folder). Waiting for it is
bounded: past ``EMPBENCH_LOCK_TIMEOUT`` seconds (default 300) :class:`LockTimeout` names the folder, the process
holding it and the fix. On a file system without ``flock`` support the write goes on unlocked, with a warning.
"""

from __future__ import annotations

import datetime as dt
import errno
import fcntl
import json
import math
import os
import socket
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from empbench.base.errors import EmpbenchError, writing

LOCK_NAME = ".empbench.lock"
DEFAULT_TIMEOUT = 300.0
TIMEOUT_VARIABLE = "EMPBENCH_LOCK_TIMEOUT"

_held: dict[tuple[str, int], int] = {}  # (lock file, thread id) -> depth, for the locks this process holds
_guard = threading.Lock()


class LockTimeout(EmpbenchError):
    """A folder another process kept locked for longer than the timeout."""


def lock_timeout() -> float:
    """Seconds to wait for a folder lock: ``EMPBENCH_LOCK_TIMEOUT``, else 300."""
    raw = os.environ.get(TIMEOUT_VARIABLE)
    if raw is None or raw == "":
        return DEFAULT_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value >= 0):
        raise EmpbenchError(f"{TIMEOUT_VARIABLE} must be a number of seconds >= 0, got {raw!r}; unset it to wait "
                            f"up to {DEFAULT_TIMEOUT:g} s")
    return value


def holder(folder: str | os.PathLike[str]) -> dict[str, object]:
    """What the lock file says of the process that last took the lock (pid, host, since, purpose); {} if nothing."""
    try:
        return dict(json.loads((Path(folder) / LOCK_NAME).read_text() or "{}"))
    except (OSError, ValueError, TypeError):
        return {}


@contextmanager
def folder_lock(folder: str | os.PathLike[str], *, purpose: str = "write", timeout: float | None = None,
                what: str = "folder") -> Iterator[Path]:
    """Hold the exclusive lock of ``folder`` (created if need be) for the body; yields the folder.

    ``purpose`` is recorded for whoever waits (``LockTimeout`` shows it); ``what`` names the folder in messages
    (``leaderboard folder``)."""
    folder = Path(folder)
    with writing("lock", hint="pass another folder"):
        folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    key = (str(path.resolve()), threading.get_ident())
    with _guard:
        depth = _held.get(key, 0)
        if depth:
            _held[key] = depth + 1
    if depth:
        try:
            yield folder
        finally:
            with _guard:
                _held[key] -= 1
        return
    fd = _acquire(path, folder, purpose=purpose, timeout=lock_timeout() if timeout is None else timeout, what=what)
    with _guard:
        _held[key] = 1
    try:
        yield folder
    finally:
        with _guard:
            del _held[key]
        if fd is not None:
            os.close(fd)  # closing the last descriptor of the open file releases the flock


def _acquire(path: Path, folder: Path, *, purpose: str, timeout: float, what: str) -> int | None:
    """The descriptor holding the lock (None where the file system cannot lock: warned, not locked)."""
    try:
        with writing("lock", hint="pass another folder"):
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:  # another user's lock file, in a folder this one may write: flock needs no write access
        if exc.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            raise exc from None
    deadline = time.monotonic() + timeout
    pause = 0.01
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                raise LockTimeout(_timeout_message(folder, timeout, what)) from None
            time.sleep(pause)
            pause = min(pause * 2, 0.2)
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                os.close(fd)
                raise
            warnings.warn(f"{what} {folder} is on a file system without file locks ({exc.strerror}); writing it "
                          "unlocked, so a concurrent writer may leave a stale table: run `empbench leaderboard "
                          "--dir` on it when the writers are done", stacklevel=4)
            os.close(fd)
            return None
    note = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "purpose": purpose,
                       "since": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")})
    try:  # who holds it, for whoever waits; a full disk must not stop the lock, so this is best effort
        os.ftruncate(fd, 0)
        os.pwrite(fd, note.encode(), 0)
    except OSError:
        pass
    return fd


def _timeout_message(folder: Path, timeout: float, what: str) -> str:
    info = holder(folder)
    who = (f"process {info.get('pid')} on {info.get('host')} ({info.get('purpose')}, since {info.get('since')})"
           if info else "another process")
    return (f"{what} {folder} stayed locked by {who} for more than {timeout:g} s; wait for it to finish and run "
            f"again, or set {TIMEOUT_VARIABLE} to wait longer (the lock goes with its process: a killed writer "
            "never holds it)")
