"""Atomic file writes: a temporary file in the target's folder, fsync, then rename over the target.

A reader (or a process killed mid-write) therefore sees the old file or the new one, never half of one. A write the
file system refuses (a full disk, an I/O error, no permission) raises :class:`empbench.base.errors.WriteError`
naming the target, and leaves neither a temporary file nor a half-written target behind.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base.errors import WriteError, is_write_fault


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    path = Path(path)
    try:
        return _write_bytes(path, data)
    except OSError as exc:
        if is_write_fault(exc) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from exc
        raise


def _write_bytes(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    return write_bytes(path, text.encode())


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub types allow_pickle here
    return buf.getvalue()


def write_npz(path: str | os.PathLike[str], **arrays: np.ndarray) -> Path:
    return write_bytes(path, npz_bytes(**arrays))


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
