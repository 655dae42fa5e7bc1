"""The intrinsic reward for one Gymnasium env: ``r = r_ext + beta * (E(s_{t+1}) - offset)``.

:class:`EmpowermentReward` wraps any Gymnasium MuJoCo env whose MJCF carries an empbench channel block (the
``<custom><numeric name="empbench:..."/>`` elements of docs/scenes.md): Gymnasium's own ``MujocoEnv`` subclasses
built from such a file, or :class:`empbench.sim.envs.EmpowermentEnv` (``gymnasium.make("empbench/...")``). The scene
is read from the env (its ``scene``, else the MJCF at ``env.unwrapped.fullpath``); after each step the reached
state is read from the simulator and the source (:mod:`empbench.rl.sources`) gives its empowerment in nats.

The reward rule and the ``info`` keys (``reward_extrinsic``, ``reward_intrinsic``, ``empowerment``,
``empowerment_offset``) are those of the SB3 vector-env wrapper :class:`empbench.rl.wrapper.EmpowermentReward`;
a step MuJoCo found unstable earns no intrinsic reward here too. ::

    env = EmpowermentReward(gymnasium.make("empbench/dmc-cartpole-balance-v0"), source, beta=1 / 800)
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.scene import Scene
from empbench.contract.spec import ChannelSpecError
from empbench.rl.wrapper import check_weights, intrinsic_rewards, step_info

BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


def scene_of(env: gymnasium.Env) -> Scene:
    """The empbench scene of a Gymnasium env: its own ``scene``, or the channel block of its MJCF file."""
    base = env.unwrapped
    scene = getattr(base, "scene", None)
    if isinstance(scene, Scene):
        return scene
    path = getattr(base, "fullpath", None)
    if path is None:
        raise EmpbenchError(f"{type(base).__name__} is not a MuJoCo env with an MJCF file (no .fullpath); pass "
                            "scene= (an empbench Scene of the same model)")
    try:
        return Scene.from_xml_path(path)
    except ChannelSpecError as exc:
        env_id = env.spec.id if env.spec is not None else None
        if env_id is None:
            raise
        raise ChannelSpecError(f"{exc}\n{env_id}'s model has no empowerment channel of its own; draft one and pass "
                               f"it as scene=: scene = empbench.load_scene('gymnasium:{env_id}') (or write it to a "
                               f"file to read and edit: empbench scene draft gymnasium:{env_id} -o FILE.xml)") from exc


class EmpowermentReward(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Adds ``beta * (E - offset)`` at the reached state to every reward of one Gymnasium MuJoCo env.

    Args:
        env: a Gymnasium env over a MuJoCo model with an empbench channel block.
        source: a :class:`~empbench.rl.sources.DirectSource` or :class:`~empbench.rl.sources.LookupSource` built
            for ``scene`` (``make_source("lookup", estimator, info, scene)``).
        beta: the weight of the intrinsic reward (>= 0).
        offset: nats subtracted from E before weighting (0 = the paper's raw bonus, E_max = the penalty form).
        scene: the scene (default: :func:`scene_of` the env); its model must match the env's.
    """

    def __init__(self, env: gymnasium.Env, source: Any, *, beta: float, offset: float = 0.0,
                 scene: Scene | None = None) -> None:
        check_weights(beta, offset)
        # recorded so that env.spec can rebuild the wrapped env (gymnasium's check_env does)
        gymnasium.utils.RecordConstructorArgs.__init__(self, source=source, beta=beta, offset=offset, scene=scene)
        gymnasium.Wrapper.__init__(self, env)
        self.scene = scene if scene is not None else scene_of(env)
        self.source = source
        self.beta = float(beta)
        self.offset = float(offset)
        self._renderer: Any = None  # an empbench.sim.envs.PixelRenderer, made on the first pixel reward
        base = env.unwrapped
        self._data = None if hasattr(base, "get_state") else getattr(base, "data", None)
        model = getattr(base, "model", None)
        if model is not None and isinstance(model, mujoco.MjModel):
            mine = self.scene.model
            if (model.nq, model.nv, model.nu) != (mine.nq, mine.nv, mine.nu):
                raise EmpbenchError(f"the env's model (nq={model.nq}, nv={model.nv}, nu={model.nu}) is not the "
                                    f"scene's {self.scene.name!r} (nq={mine.nq}, nv={mine.nv}, nu={mine.nu})")
        if self._data is None and not hasattr(base, "get_state"):
            raise EmpbenchError(f"{type(base).__name__} exposes neither get_state() nor MuJoCo .data, so the "
                                "reached state cannot be read")

    def _state(self) -> np.ndarray:
        base = self.env.unwrapped
        if self._data is None:
            return np.asarray(base.get_state(), dtype=np.float64)  # type: ignore[attr-defined]
        return self.scene.read_state(self._data)

    def _values(self, state: np.ndarray) -> np.ndarray:
        states = state[None, :]
        if self.source.needs != "pixels":
            return self.source.values(states=states)
        if self._renderer is None:
            from empbench.sim.envs import PixelRenderer

            self._renderer = PixelRenderer(self.scene)
        return self.source.values(pixels=self._renderer.render(states))

    def step(self, action: Any):
        warnings_before = int(self._data.warning[BAD_QACC].number) if self._data is not None else 0
        obs, reward, terminated, truncated, info = self.env.step(action)
        state = self._state()
        unstable = bool(info.get("simulation_unstable")) or not np.all(np.isfinite(state)) or (
            self._data is not None and int(self._data.warning[BAD_QACC].number) > warnings_before)
        values, intrinsic = intrinsic_rewards(self._values(np.nan_to_num(state)), np.array([unstable]), self.beta,
                                              self.offset)
        info = dict(info)
        info.update(step_info(float(reward), intrinsic[0], values[0], self.offset))
        return obs, float(reward) + float(intrinsic[0]), terminated, truncated, info

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
