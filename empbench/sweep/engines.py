"""Choosing an engine by name. Both run each cell in a fresh process and give the same results.

An engine has ``slots() -> int`` (cells it can start now), ``submit(cell, spec) -> dict`` (what the manifest's
``running`` event records), ``wait(timeout) -> [(cell, outcome)]``, ``running() -> [cell]``,
``cancel_all() -> [cell]``, ``describe() -> dict`` and ``close()`` (nothing may be left running after it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from empbench.base.errors import EmpbenchError, UnknownNameError
from empbench.sweep.grid import Resources

ENGINES = ("local", "ray")


def make_engine(name: str, work: Path, *, workers: int | None, resources: Resources, address: str | None = None,
                device: str = "cpu") -> Any:
    """The engine called ``name`` (``local`` or ``ray``), started."""
    if name not in ENGINES:
        raise UnknownNameError("engine", name, ENGINES)
    if workers is not None and workers < 1:
        raise EmpbenchError(f"--workers must be >= 1, got {workers}")
    if name == "local":
        if address:
            raise EmpbenchError("--address is for --engine ray; drop it or pass --engine ray")
        from empbench.sweep.local_engine import LocalEngine

        return LocalEngine(work, workers=workers, resources=resources)
    if device.startswith("cuda") and not resources.gpus:
        raise EmpbenchError(f"--device {device} on the Ray engine needs GPUs declared per cell: pass --gpus 1 "
                            "(Ray hides the GPUs from tasks that declare none)")
    from empbench.sweep.ray_engine import RayEngine

    return RayEngine(work, workers=workers, resources=resources, address=address)
