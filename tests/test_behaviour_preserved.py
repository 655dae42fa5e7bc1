"""Behaviour preserved across the rebuild of the house into encoders, readouts and typed records: every built-in
estimator's landscape (its ``tiny`` preset where it has one; seed 0, one thread) on two scenes equals, to 1e-9 nats, the
one the code before the change gave (``tests/data/tiny_landscapes.json``, with the commit and CPU it was recorded on).

Floating point is only bit-repeatable on the same kind of CPU; on another one the comparison is at 1e-4 nats, far
below what any change of the computation moves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from empbench.contract.registry import get_plugins
from empbench.running.provenance import hardware
from empbench.running.runner import RunConfig, run

DATA = Path(__file__).parent / "data"
RECORDED = json.loads((DATA / "tiny_landscapes.json").read_text())
SCENES = {"pendulum_9x9": str(DATA / "pendulum_9x9.xml"), "double_tunnel": "double_tunnel"}
TOLERANCE = 1e-9 if hardware()["cpu"] == RECORDED["cpu"] else 1e-4


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("preserved-cache")  # each scene's reference is computed once for the module


def test_the_recording_covers_every_estimator_shipped():
    shipped = {name for name, info in get_plugins().estimators.items()
               if get_plugins().records[info.plugin].distribution in ("empbench", "empbench-reachable")}
    assert {key.split("@")[0] for key in RECORDED["landscapes"]} == shipped


@pytest.mark.parametrize("key", sorted(RECORDED["landscapes"]))
def test_the_landscape_is_the_one_recorded_before_the_change(key, tmp_path, monkeypatch, shared_cache):
    name, scene = key.split("@")
    if name not in get_plugins().estimators:
        pytest.skip(f"{name} is not installed")
    monkeypatch.setenv("EMPBENCH_CACHE", str(shared_cache))
    recorded = RECORDED["landscapes"][key]
    result = run(RunConfig(name, SCENES[scene], seed=0, preset=recorded["preset"], out=tmp_path, progress=False,
                           threads=RECORDED["threads"]))
    before = np.array([np.nan if v is None else v for v in recorded["estimate"]])
    assert np.array_equal(np.isnan(before), np.isnan(result.estimate)), f"{key}: the masked states differ"
    gap = float(np.nanmax(np.abs(result.estimate - before)))
    assert gap <= TOLERANCE, f"{key}: the landscape moved by {gap:.3g} nats from the one recorded at " \
                             f"{RECORDED['recorded_at_commit'][:12]}"
