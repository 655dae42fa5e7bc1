"""Tests of the example plugin: it loads through its own entry point, keeps the estimator contract, counts cells
correctly on a scene where the answer is known, and ranks states like the reference.

``pytest plugins/empbench-reachable --empbench-env=ENV`` runs them on another env (default ``pendulum``); the
fixtures come from empbench's pytest plugin.
"""

import numpy as np
import pytest

from empbench.contract.estimator import StateBatch
from empbench.contract.registry import get_plugins
from empbench_reachable import PRESETS, ReachableEstimator


def test_registered_only_through_its_own_distribution():
    record = get_plugins().records["reachable"]
    assert record.error is None, record.error
    assert record.distribution == "empbench-reachable" and record.provides == ("estimator:reachable",)
    info = get_plugins().estimator("reachable")
    assert info.observation == "state" and info.needs_simulator and set(info.presets) == set(PRESETS)


def test_keeps_the_estimator_contract(empbench_env, empbench_check):
    assert empbench_check("reachable", empbench_env, preset="fast").ok


def test_log_count_is_bounded_by_the_number_of_sequences(empbench_scene, empbench_env):
    scene = empbench_scene(empbench_env)
    est = ReachableEstimator(scene, preset="fast", seed=0)
    grid = scene.grid()
    states = grid.points[grid.mask.ravel()][:5]
    values = est.evaluate(StateBatch.from_states(scene, states))
    # at least one cell is reached, at most one per sequence
    assert np.all(values >= 0.0) and np.all(values <= np.log(PRESETS["fast"].sequences) + 1e-12)
    # coarser cells can only merge end points: the count never grows
    coarse = ReachableEstimator(scene, preset="fast", seed=0)
    coarse.cell *= 8
    assert np.all(coarse.evaluate(StateBatch.from_states(scene, states)) <= values + 1e-12)


def test_rejects_states_of_the_wrong_width(empbench_scene, empbench_env):
    scene = empbench_scene(empbench_env)
    est = ReachableEstimator(scene, preset="fast")
    with pytest.raises(ValueError, match="must have shape"):
        est.evaluate(StateBatch.from_states(scene, np.zeros((2, scene.state_dim + 1))))


def test_ranks_states_like_the_reference(empbench_env, score):
    result = score("reachable", empbench_env, preset="fast")  # measured: 0.926 on pendulum, 0.920 on its 9x9 copy
    assert result.spearman > 0.8, f"Spearman {result.spearman:.3f}; see {result.run_dir}/landscape.png"
