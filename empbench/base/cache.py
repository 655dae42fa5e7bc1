"""A content-addressed on-disk cache of numpy arrays that only trusts files it wrote.

Each entry is ``<key>.npz`` plus ``<key>.json`` holding the npz's SHA-256 and the entry's metadata. An entry
whose digest does not match (truncated, corrupted, or written by someone else) is reported and ignored, and
the caller recomputes. An entry that cannot be written (a full disk, no permission) is a warning, not an error:
the caller has its arrays and goes on, and the next run computes them again. Location: ``$EMPBENCH_CACHE`` or
``~/.cache/empbench``.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.errors import WriteError, is_write_fault


class CacheWriteWarning(UserWarning):
    """A cache entry that could not be written; the result it holds was computed and is used all the same."""


def cache_dir() -> Path:
    root = os.environ.get("EMPBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "empbench")
    return Path(root)


def make_key(*parts: Any) -> str:
    """A stable digest of JSON-serialisable parts."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


class ArrayCache:
    """``get(key)`` -> dict of arrays or None; ``put(key, arrays, meta)``."""

    def __init__(self, namespace: str, root: Path | None = None) -> None:
        self.dir = (root or cache_dir()) / namespace

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.dir / f"{key}.npz", self.dir / f"{key}.json"

    def get(self, key: str) -> dict[str, np.ndarray] | None:
        data_path, meta_path = self._paths(key)
        if not data_path.exists() or not meta_path.exists():
            return None
        try:
            meta = json.loads(meta_path.read_text())
            blob = data_path.read_bytes()
            if hashlib.sha256(blob).hexdigest() != meta.get("sha256"):
                raise ValueError("content digest does not match the one recorded when it was written")
            import io

            with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
                return {k: npz[k] for k in npz.files}
        except Exception as exc:  # noqa: BLE001 - any unreadable entry is recomputed, never trusted
            warnings.warn(f"ignoring cache entry {data_path} ({exc}); it will be recomputed", stacklevel=2)
            return None

    def meta(self, key: str) -> dict[str, Any]:
        """The metadata written with an entry (empty if there is none)."""
        try:
            return dict(json.loads(self._paths(key)[1].read_text()))
        except (OSError, ValueError):
            return {}

    def put(self, key: str, arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None) -> Path | None:
        """Write an entry; the npz path, or None (with a :class:`CacheWriteWarning` naming the path, the cause and the
        fix) when the file system refused it. An entry is never left half-written: without its sidecar it is
        not one."""
        data_path, meta_path = self._paths(key)
        blob = atomic.npz_bytes(**arrays)
        try:
            atomic.write_bytes(data_path, blob)
            atomic.write_json(meta_path, {"sha256": hashlib.sha256(blob).hexdigest(), **(meta or {})})
        except OSError as exc:
            if not is_write_fault(exc):
                raise
            fault = WriteError.of(exc).at("cache", hint="set EMPBENCH_CACHE to a folder on another file system")
            for path in (meta_path, data_path):
                try:
                    path.unlink(missing_ok=True)
                except OSError:
                    pass
            warnings.warn(f"the result was computed but not cached: {fault}", CacheWriteWarning, stacklevel=2)
            return None
        return data_path
