"""Test hooks for the processes a test starts: a file system that refuses writes (tests/test_write_faults.py), and
figures stubbed (tests/test_leaderboard_lock.py).

:func:`install` makes every write whose path contains one of ``parts`` fail with ``OSError(code)``, at each layer
Python writes through: ``os.open`` for writing (the atomic-write layer's temporary files via tempfile, the sweep
manifest, the lock file), ``open`` / ``io.open`` in a writing mode (a plugin's own files, the writability probe,
``Path.write_text``), ``os.mkdir`` (run, staging and cache folders) and rerun's file sink
(``RecordingStream.save``, which fails as rerun-sdk 0.41 does: a RuntimeError naming the OS error). ``setattr`` is
``monkeypatch.setattr`` in a test's own process.

As ``sitecustomize`` on ``PYTHONPATH``, it does the same in every Python process that starts (a sweep's driver and
its cells) when ``EMPBENCH_TEST_REFUSE`` is ``ERRNO_NAME:part|part...``; and with ``EMPBENCH_TEST_STUB_FIGURES=1``
every landscape and leaderboard figure is a stub PNG (matplotlib takes seconds a figure, and is not what those tests
test).
"""

from __future__ import annotations

import builtins
import errno
import io
import os
from collections.abc import Callable
from typing import Any

WRITING_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND


def install(code: int, parts: tuple[str, ...], setattr: Callable[[Any, str, Any], None] = builtins.setattr,
            hits: list[str] | None = None) -> list[str]:
    """Refuse the writes to paths containing any of ``parts``; returns the list the refused paths are added to."""
    hits = [] if hits is None else hits
    real_os_open, real_open, real_mkdir = os.open, builtins.open, os.mkdir

    def refused(path: Any) -> OSError | None:
        if not isinstance(path, (str, bytes, os.PathLike)):
            return None
        text = os.fsdecode(path)
        if any(part in text for part in parts):
            hits.append(text)
            return OSError(code, os.strerror(code), text)
        return None

    def os_open(path: Any, flags: int, mode: int = 0o777, *, dir_fd: int | None = None) -> int:
        if flags & WRITING_FLAGS and (fault := refused(path)) is not None:
            raise fault
        return real_os_open(path, flags, mode, dir_fd=dir_fd)

    def open_(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if set(mode) & set("wax+") and (fault := refused(file)) is not None:
            raise fault
        return real_open(file, mode, *args, **kwargs)

    def mkdir(path: Any, mode: int = 0o777, *, dir_fd: int | None = None) -> None:
        if (fault := refused(path)) is not None:
            raise fault
        real_mkdir(path, mode, dir_fd=dir_fd)

    setattr(os, "open", os_open)
    setattr(builtins, "open", open_)
    setattr(io, "open", open_)
    setattr(os, "mkdir", mkdir)
    try:
        import rerun
    except ImportError:  # pragma: no cover - rerun is a dependency
        return hits
    real_save = rerun.RecordingStream.save

    def save(stream: Any, path: Any, *args: Any, **kwargs: Any) -> Any:
        if refused(path) is not None:
            raise RuntimeError(f"Failed to encode LogMsg: Failed to write: {os.strerror(code)} (os error {code})")
        return real_save(stream, path, *args, **kwargs)

    setattr(rerun.RecordingStream, "save", save)
    return hits


def stub_figures(setattr: Callable[[Any, str, Any], None] = builtins.setattr) -> None:
    """Every figure of a run and of a leaderboard a stub PNG."""
    import empbench.boards.figures as board_figures
    import empbench.viewing.figures as run_figures

    png = b"\x89PNG\r\n\x1a\n(stub)"
    encoded = {"png": png, "pdf": b"%PDF-1.4 (stub)"}
    setattr(run_figures, "landscape_figure", lambda *a, **k: encoded)
    setattr(board_figures, "accuracy_figure", lambda *a, **k: encoded)
    setattr(board_figures, "gallery_figure", lambda *a, **k: encoded)


_spec = os.environ.get("EMPBENCH_TEST_REFUSE")
if _spec:
    _name, _, _parts = _spec.partition(":")
    install(getattr(errno, _name), tuple(p for p in _parts.split("|") if p))
if os.environ.get("EMPBENCH_TEST_STUB_FIGURES") == "1":
    stub_figures()
