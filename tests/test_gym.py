"""Gymnasium: the dmc:* scenes as registered ids passing Gymnasium's own checker, and the single-env
EmpowermentReward wrapper on an unmodified Gymnasium MuJoCo env whose MJCF carries a channel block."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import empbench  # noqa: F401  (registers the ids)
from empbench.base.errors import EmpbenchError
from empbench.contract.registry import get_plugins
from empbench.rl.gym_reward import EmpowermentReward, scene_of
from empbench.rl.sources import DirectSource
from empbench.sim.envs import ENV_IDS
from empbench.sim.scenes import DMC_CHANNELS


def test_every_dmc_task_has_a_gymnasium_id():
    for task in DMC_CHANNELS:
        assert ENV_IDS[f"empbench/dmc-{task}-v0"] == f"dmc:{task}"
        assert f"empbench/dmc-{task}-v0" in gymnasium.registry


@pytest.mark.parametrize("obs", ["state", "pixels"])
def test_dmc_cartpole_passes_check_env(obs):
    env = gymnasium.make("empbench/dmc-cartpole-balance-v0", obs=obs)
    try:
        assert env.unwrapped.scene.name == "dmc:cartpole-balance"
        check_env(env.unwrapped, skip_render_check=obs == "pixels")
        first, _ = env.reset(seed=3)
        moved, *_ = env.step(np.ones(1, dtype=np.float32))
        assert not np.array_equal(first, moved)
    finally:
        env.close()


def _analytic(scene):
    info = get_plugins().estimator("analytic")
    return DirectSource(info.build(scene, preset=None, seed=0), info, scene)


def test_empowerment_reward_on_a_gymnasium_mujoco_env(data_dir):
    env = gymnasium.make("InvertedPendulum-v5", xml_file=str(data_dir / "gym_inverted_pendulum.xml"))
    scene = scene_of(env)
    assert scene.state_dim == 4 and scene.name != "dmc:cartpole-balance"
    source = _analytic(scene)
    wrapped = EmpowermentReward(env, source, beta=0.5, offset=1.0)
    plain = gymnasium.make("InvertedPendulum-v5", xml_file=str(data_dir / "gym_inverted_pendulum.xml"))
    wrapped.reset(seed=0)
    plain.reset(seed=0)
    for _ in range(4):
        action = np.array([0.7], dtype=np.float32)
        _, r, *_, info = wrapped.step(action)
        _, r_plain, *_ = plain.step(action)
        reached = scene.read_state(env.unwrapped.data)
        e = float(source.values(states=reached[None])[0])
        assert info["empowerment"] == pytest.approx(e) and e > 0
        assert info["reward_extrinsic"] == r_plain
        assert r == pytest.approx(r_plain + 0.5 * (e - 1.0))
    wrapped.close()
    plain.close()


def test_empowerment_reward_on_an_empbench_id():
    env = gymnasium.make("empbench/dmc-pendulum-swingup-v0")
    scene = scene_of(env)
    wrapped = EmpowermentReward(env.unwrapped, _analytic(scene), beta=0.25)
    with pytest.warns(UserWarning, match="wrapper"):  # it says the checked env is wrapped; nothing fails
        check_env(wrapped)
    wrapped.reset(seed=1)
    _, r, *_, info = wrapped.step(np.zeros(1, dtype=np.float32))
    assert info["empowerment"] > 0 and r == pytest.approx(info["reward_extrinsic"] + 0.25 * info["empowerment"])
    wrapped.close()


def test_a_mujoco_env_without_a_channel_block_is_refused_by_name():
    env = gymnasium.make("InvertedPendulum-v5")
    with pytest.raises(Exception, match="empbench"):
        EmpowermentReward(env, None, beta=1.0)
    with pytest.raises(ValueError, match="beta"):
        EmpowermentReward(env, None, beta=-1.0)
    env.close()
    with pytest.raises(EmpbenchError, match="fullpath"):
        scene_of(gymnasium.make("CartPole-v1"))
