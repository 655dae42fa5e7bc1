"""Error types shared by the CLI and library, the 'did you mean' helper for unknown names, and write failures
(:class:`WriteError`: a full disk, an I/O error or a refused permission, as one line with the fix)."""

from __future__ import annotations

import difflib
import errno
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any


class EmpbenchError(Exception):
    """An error with a message meant for the user: it names the thing at fault and how to fix it."""


class UnknownNameError(EmpbenchError, KeyError):
    """An estimator, env, metric or preset name that is not registered."""

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        known = sorted(known)
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        listing = ", ".join(known) if known else "(none installed)"
        self.message = f"unknown {kind} {name!r}.{hint} Known {kind}s: {listing}."
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


# ------------------------------------------------------------------------------------------ write failures
#: the errors of a file system that refuses a write, and what the user can do about each
WRITE_FAULTS: dict[int, str] = {
    errno.ENOSPC: "free space on that file system",
    errno.EDQUOT: "free space within your disk quota",
    errno.EFBIG: "the file is over the file system's size limit",
    errno.EIO: "the device reported an input/output error: check the disk (dmesg)",
    errno.EACCES: "make that folder writable (check its permissions and owner)",
    errno.EPERM: "make that folder writable (check its permissions and owner)",
    errno.EROFS: "the file system is read-only",
}


def is_write_fault(exc: BaseException) -> bool:
    """Whether ``exc`` is a file system refusing a write (full disk, quota, I/O error, permissions, read-only)."""
    return isinstance(exc, OSError) and exc.errno in WRITE_FAULTS


class WriteError(EmpbenchError, OSError):
    """A file empbench could not write: one line naming the path, what empbench was doing (the stage), the cause, the
    fix and what was kept. An :class:`OSError` too (``errno``, ``strerror``, ``filename``), so code that handles
    file-system errors handles it.

    The atomic-write layer raises it with the path; the layers above fill in the ``stage`` (:meth:`at`), a ``hint``
    (another place to write to: ``--out``, ``--leaderboard``) and a ``note`` (what survived, e.g. the error.json)."""

    def __init__(self, path: Any, cause: OSError, *, stage: str | None = None, hint: str | None = None,
                 note: str | None = None) -> None:
        code = cause.errno if cause.errno is not None else errno.EIO
        OSError.__init__(self, code, cause.strerror or os.strerror(code), str(path))
        self.path = str(path)
        self.stage, self.hint, self.note = stage, hint, note

    @classmethod
    def of(cls, exc: OSError, path: Any = None) -> WriteError:
        """``exc`` as a WriteError (itself when it is one), naming ``path`` or the file the error names."""
        if isinstance(exc, WriteError):
            return exc
        where = path if path is not None else (exc.filename if exc.filename is not None else "(unknown file)")
        return cls(where, exc)

    def at(self, stage: str, *, hint: str | None = None, note: str | None = None) -> WriteError:
        """Fill in the stage (and a hint or note) where the layer that raised did not know them; returns self."""
        self.stage = self.stage or stage
        self.hint = self.hint or hint
        self.note = self.note or note
        return self

    def __str__(self) -> str:
        code = errno.errorcode.get(self.errno, str(self.errno)) if self.errno is not None else "?"
        fix = WRITE_FAULTS.get(self.errno or 0, "check that file system")
        stage = f" (stage: {self.stage})" if self.stage else ""
        hint = f", or {self.hint}" if self.hint else ""
        note = f"; {self.note}" if self.note else ""
        return f"could not write {self.path}{stage}: {self.strerror} [{code}]; {fix}{hint}{note}"


@contextmanager
def writing(stage: str, *, hint: str | None = None, note: str | None = None) -> Iterator[None]:
    """Turn a write fault raised inside into a :class:`WriteError` with this stage (and hint and note), where the
    code that raised did not set them."""
    try:
        yield
    except OSError as exc:
        if not is_write_fault(exc):
            raise
        if isinstance(exc, WriteError):
            exc.at(stage, hint=hint, note=note)
            raise
        raise WriteError.of(exc).at(stage, hint=hint, note=note) from exc
