"""Same seed, same machine, same versions: bit-identical landscapes and metrics for every built-in estimator.

Each estimator runs twice end to end through the runner (learned ones with their ``tiny`` preset). The
reference is computed afresh both times (separate caches), so its determinism is tested, not its cache.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from empbench.contract.registry import get_plugins
from empbench.running.runner import RunConfig, run

PENDULUM_9 = Path(__file__).parent / "data" / "pendulum_9x9.xml"
# every estimator shipped in the empbench distribution, with the preset the test runs
BUILTINS = {"analytic": None, "reference": None, "latent": "tiny", "latent-state": "tiny",
            "variational": "tiny", "variational-state": "tiny", "contrastive": "tiny", "contrastive-state": "tiny"}
TIMING = ("seconds", "per_s", "rss", "wall")


def test_every_builtin_estimator_is_covered():
    shipped = {name for name, info in get_plugins().estimators.items()
               if get_plugins().records[info.plugin].distribution == "empbench"}
    assert shipped == set(BUILTINS), "add the new built-in estimator to BUILTINS (with its fastest preset)"


def _deterministic(report: dict) -> dict:
    return {k: v for k, v in report.items() if not any(t in k for t in TIMING)}


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("repro-cache")


@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_two_runs_with_one_seed_are_bit_identical(tmp_path, monkeypatch, shared_cache, name):
    if name not in get_plugins().estimators:
        pytest.skip(f"{name} is not installed")  # test_every_builtin_estimator_is_covered keeps this honest
    results = []
    for attempt in ("first", "second"):
        cache = tmp_path / f"cache-{attempt}" if name == "reference" else shared_cache
        monkeypatch.setenv("EMPBENCH_CACHE", str(cache))
        results.append(run(RunConfig(name, str(PENDULUM_9), seed=3, preset=BUILTINS[name],
                                     out=tmp_path / attempt, progress=False)))
    a, b = results
    if name == "reference":
        assert not a.metrics["reference"]["cached"] and not b.metrics["reference"]["cached"]
    with np.load(a.run_dir / "landscape.npz") as la, np.load(b.run_dir / "landscape.npz") as lb:
        assert sorted(la.files) == sorted(lb.files)
        for key in la.files:
            assert la[key].tobytes() == lb[key].tobytes(), f"{name}: landscape.npz[{key!r}] differs"
    assert a.metrics["metrics"] == b.metrics["metrics"]
    assert a.metrics["region_means"] == b.metrics["region_means"]
    assert _deterministic(a.metrics["estimator_report"]) == _deterministic(b.metrics["estimator_report"])
    assert a.metrics["cost"]["env_transitions"] == b.metrics["cost"]["env_transitions"]
    # and the seed matters where there is randomness: a learned estimator with another seed differs, in its
    # landscape or (a tiny preset may learn a landscape clipped flat at 0) in what it reports about its training
    if BUILTINS[name] == "tiny":
        other = run(RunConfig(name, str(PENDULUM_9), seed=4, preset="tiny", out=tmp_path / "other",
                              progress=False))
        assert (not np.array_equal(other.estimate, a.estimate, equal_nan=True)
                or _deterministic(other.metrics["estimator_report"]) != _deterministic(a.metrics["estimator_report"]))
