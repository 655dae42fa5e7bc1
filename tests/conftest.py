"""Shared fixtures: every test gets its own empty empowerment cache (no cross-test or user-cache leakage), and every
figure drawn during the tests is checked (``EMPBENCH_CHECK_FIGURES``: overlapping or unreadable text, data outside
its axes or under a legend; see :func:`empbench.viewing.style.check`)."""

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


@pytest.fixture(autouse=True)
def _checked_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every figure encoded in a test (or in a subprocess it starts, which inherits the variable) is checked, and a
    figure with a problem fails the test."""
    from empbench.viewing.style import CHECK_ENV

    monkeypatch.setenv(CHECK_ENV, "1")


@pytest.fixture(scope="session")
def pendulum():
    from empbench.sim.scenes import load_scene

    return load_scene("pendulum")


@pytest.fixture(scope="session")
def tunnel():
    from empbench.sim.scenes import load_scene

    return load_scene("double_tunnel")


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for a module (request it with ``pytestmark``): the tiny fits are latency-bound, and on a
    shared 2-core machine 2 torch threads only oversubscribe the CPU."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


def _test_hooks():
    """tests/data/sitecustomize_hooks/sitecustomize.py as a module (refused writes, stubbed figures)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("empbench_test_hooks", DATA / "sitecustomize_hooks" /
                                                  "sitecustomize.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


HOOKS = _test_hooks()


@pytest.fixture(scope="session")
def refusing():
    """``with refusing(errno.ENOSPC, "part", ...) as hits:`` makes every write to a path containing a part fail with
    that errno inside (os.open, open, os.mkdir, rerun's file sink); ``hits`` lists the refused paths."""
    from contextlib import contextmanager

    @contextmanager
    def refuse(code, *parts):
        with pytest.MonkeyPatch.context() as mp:
            yield HOOKS.install(code, parts, setattr=mp.setattr)

    return refuse


@pytest.fixture()
def stub_figures(monkeypatch):
    """Every run and leaderboard figure a stub PNG (matplotlib takes seconds a figure)."""
    HOOKS.stub_figures(monkeypatch.setattr)


@pytest.fixture(scope="session")
def warm_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache holding the tests/data/pendulum_9x9.xml reference, computed once for the session (tests that run
    the CLI on that scene point EMPBENCH_CACHE here)."""
    from empbench.running.runner import reference_for
    from empbench.sim.scenes import load_scene

    cache = tmp_path_factory.mktemp("warm-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("EMPBENCH_CACHE", str(cache))
        scene = load_scene(str(Path(__file__).parent / "data" / "pendulum_9x9.xml"))
        reference_for(scene, scene.grid())
    return cache
