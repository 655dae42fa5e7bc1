"""A content-addressed on-disk cache of numpy arrays that only trusts files it wrote.

Each entry is ``<key>.npz`` plus ``<key>.json`` holding the npz's SHA-256 and the entry's metadata. An entry
whose digest does not match (truncated, corrupted, or written by someone else) is reported and ignored, and
the caller recomputes. Location: ``$EMPBENCH_CACHE`` or ``~/.cache/empbench``.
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

    def put(self, key: str, arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None) -> Path:
        data_path, meta_path = self._paths(key)
        blob = atomic.npz_bytes(**arrays)
        atomic.write_bytes(data_path, blob)
        atomic.write_json(meta_path, {"sha256": hashlib.sha256(blob).hexdigest(), **(meta or {})})
        return data_path
