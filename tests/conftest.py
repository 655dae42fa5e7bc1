"""Shared fixtures: every test gets its own empty empowerment cache (no cross-test or user-cache leakage)."""

from __future__ import annotations

from pathlib import Path

import pytest

import empbench  # noqa: F401  (selects the GL backend before mujoco is imported)

DATA = Path(__file__).parent / "data"


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    cache = tmp_path_factory.mktemp("empbench-cache")
    monkeypatch.setenv("EMPBENCH_CACHE", str(cache))
    return cache


@pytest.fixture(scope="session")
def pendulum():
    from empbench.scenes import load_scene

    return load_scene("pendulum")


@pytest.fixture(scope="session")
def tunnel():
    from empbench.scenes import load_scene

    return load_scene("double_tunnel")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA
