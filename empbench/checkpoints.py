"""Checkpoints as safetensors: tensors and string metadata only, never pickle.

:func:`read_tensors` is the one loader every learned estimator uses. A file that is not a well-formed
safetensors file (truncated, corrupted, a pickle renamed ``.safetensors``) raises :class:`CheckpointError`
naming the file; nothing in it is executed, because safetensors is a header of JSON plus raw tensor bytes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from empbench import atomic
from empbench.errors import EmpbenchError


class CheckpointError(EmpbenchError, ValueError):
    """A checkpoint file could not be read as safetensors, or belongs to another estimator or preset."""


def write_tensors(path: str | Path, tensors: dict[str, Any], metadata: dict[str, str] | None = None) -> Path:
    """Write torch tensors (and string metadata) atomically as a safetensors file."""
    from safetensors.torch import save

    return atomic.write_bytes(path, save({k: v.contiguous() for k, v in tensors.items()}, metadata=metadata))


def read_tensors(path: str | Path) -> tuple[dict[str, Any], dict[str, str]]:
    """(tensors, metadata) of a safetensors file on the CPU; :class:`CheckpointError` if it is not one."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for every malformation
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not a readable safetensors file ({type(exc).__name__}: {exc}); it may be "
            "truncated or not written by empbench. empbench never unpickles files; delete it to train afresh"
        ) from exc
    return tensors, metadata
