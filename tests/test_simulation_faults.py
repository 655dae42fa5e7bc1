"""MuJoCo's bad-acceleration reset is detected after stepping; affected samples are dropped and counted.

tests/data/unstable_wall.xml has a wall whose contact is absurdly stiff: rollouts that touch it make MuJoCo warn
"simulation is unstable" and silently reset the state, which would otherwise come back looking like data.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from empbench.contract.registry import get_plugins
from empbench.contract.scene import Scene
from empbench.running.runner import RunConfig, run
from empbench.sim.collect import collect
from empbench.sim.envs import EmpowermentEnv


@pytest.fixture()
def wall(data_dir) -> Scene:
    return Scene.from_xml_path(data_dir / "unstable_wall.xml")


def test_unstable_rollouts_come_back_as_nan_and_are_counted(wall):
    states = np.array([[0.0, 0.0], [1.1, 0.0], [-0.5, 1.0], [1.1, -1.0]])
    actions = np.ones((4, wall.horizon, 1))
    out = wall.rollout(states, actions)
    touching = np.array([False, True, False, True])
    assert np.all(np.isnan(out[touching]))
    assert np.all(np.isfinite(out[~touching]))
    assert wall.faults.rollouts == 4 and wall.faults.unstable == 2
    # the stable rows are the ordinary physics: pushed right by the motor (x grows)
    assert out[0, 0] > 0.0


def test_a_stable_scene_reports_no_faults(data_dir):
    scene = Scene.from_xml_path(data_dir / "point_mass.xml")
    rng = np.random.default_rng(0)
    out = scene.rollout(scene.sample_reset(rng, 50), rng.uniform(-1, 1, (50, scene.horizon, scene.nu)))
    assert np.all(np.isfinite(out))
    assert scene.faults.as_dict() == {"rollouts": 50, "unstable_rollouts": 0}


@pytest.mark.parametrize("estimator", ["analytic", "reference"])
def test_runs_drop_unstable_states_and_count_them(tmp_path, data_dir, estimator):
    result = run(RunConfig(estimator=estimator, env=str(data_dir / "unstable_wall.xml"), out=tmp_path,
                           progress=False))
    metrics = json.loads((result.run_dir / "metrics.json").read_text())
    sim = metrics["simulation"]
    assert sim["unstable_rollouts"] > 0
    grid_states = metrics["grid"]["states"]
    assert 0 < sim["states_dropped"] < grid_states
    assert sim["states_scored"] + sim["states_dropped"] == grid_states
    land = np.load(result.run_dir / "landscape.npz")
    # the dropped states are exactly the ones the wall makes unstable (x = 1.1, in contact from the start)
    x = land["axis_0"][:, None] * np.ones_like(land["mask"], dtype=float)
    dropped = land["mask"] & ~land["scored"]
    assert dropped.sum() == sim["states_dropped"]
    assert np.all(x[dropped] > 1.0)
    assert np.all(np.isfinite(land["reference"][land["scored"]]))
    assert np.all(np.isnan(land["reference"][dropped]) | np.isnan(land["estimate"][dropped]))
    scores = {k: v for k, v in metrics["metrics"].items() if k != "undefined"}
    undefined = metrics["metrics"].get("undefined", {})
    # every score is a finite number, or null with its reason: the dropped states leave no NaN behind
    assert all(np.isfinite(v) if v is not None else k in undefined for k, v in scores.items()), (scores, undefined)


def test_collection_drops_trajectories_that_went_unstable(wall):
    data = collect(wall, 40, 6, seed=3, pixels=False, progress=False)
    assert data.dropped_unstable > 0
    assert data.n_trajectories + data.dropped_unstable == 40
    assert np.all(np.isfinite(data.states))
    assert wall.faults.unstable == data.dropped_unstable  # a dead trajectory is not stepped again


def test_gym_step_flags_an_unstable_step_and_ends_the_episode(wall):
    env = EmpowermentEnv(wall, obs="state")
    try:
        env.reset(seed=0, options={"state": [0.0, 0.0]})
        _, _, _, truncated, info = env.step(np.array([1.0]))
        assert not truncated and "simulation_unstable" not in info
        env.reset(seed=0, options={"state": [1.1, 0.0]})
        _, reward, terminated, truncated, info = env.step(np.array([1.0]))
        assert info.get("simulation_unstable") is True and truncated and not terminated and reward == 0.0
        assert env.unstable_steps == 1
    finally:
        env.close()


def test_the_rl_reward_gives_nothing_for_an_unstable_step(wall):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from empbench.rl.sources import DirectSource
    from empbench.rl.wrapper import EmpowermentReward

    info = get_plugins().estimator("analytic")
    source = DirectSource(info.build(wall), info, wall)
    venv = EmpowermentReward(DummyVecEnv([lambda: EmpowermentEnv(wall, obs="state")] * 2), source, beta=1.0,
                             scene=wall)
    try:
        venv.reset()
        for i, state in enumerate(([0.0, 0.0], [1.1, 0.0])):  # the second env starts pressed into the wall
            venv.env_method("set_state", np.array(state), indices=[i])
        _, rewards, dones, infos = venv.step(np.array([[1.0], [1.0]], dtype=np.float32))
        assert not dones[0] and rewards[0] > 0 and infos[0]["empowerment"] > 0
        assert dones[1] and infos[1]["simulation_unstable"] and rewards[1] == 0.0 and infos[1]["empowerment"] == 0.0
    finally:
        venv.close()
