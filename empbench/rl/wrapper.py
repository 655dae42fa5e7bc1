"""The intrinsic-reward wrapper: r_t = r_ext + beta * (E(s_{t+1}) - offset), batched across an SB3 vector env.

``offset`` is 0 for the paper's raw bonus (``--intrinsic raw``) and the landscape's maximum E_max for the safety
penalty (``--intrinsic penalty``, r_int = beta * (E - E_max) <= 0 on the lookup source); see :data:`INTRINSIC_FORMS`.

Wrap the ``VecEnv`` of :class:`empbench.sim.envs.EmpowermentEnv` instances (each may be inside a
``stable_baselines3.common.monitor.Monitor``, which then keeps logging the *extrinsic* episode return)::

    venv = EmpowermentReward(DummyVecEnv([...]), source, beta=1 / 800)

After each ``step`` the empowerment of the state every env *reached* is evaluated in one batch. For an env whose
episode just ended, the vector env has already reset it and returned the new episode's first observation, so
the reached state is read from ``info["terminal_observation"]`` instead (never the reset state). What the
source is given:

* raw states: decoded from ``"state"`` observations (``obs * state_scale``; angles stay wrapped) or, when the
  policy sees ``"circular"`` states or pixels, taken from ``info["state"]`` (the step's own info, i.e. the terminal
  state on a terminal step);
* pixels: the observation itself when the policy sees pixels, else rendered from the raw states
  (:class:`empbench.sim.envs.PixelRenderer`).

A step the env flags ``info["simulation_unstable"]`` (MuJoCo reset the state) earns no intrinsic reward (0, in
either form). Each step's ``info`` gains ``reward_extrinsic``, ``reward_intrinsic`` (the reward actually added,
beta * (E - offset)), ``empowerment`` (E, nats) and ``empowerment_offset`` (the offset, nats); at the end of an
episode ``info["episode_intrinsic"] = {"r": sum of the intrinsic rewards, "l": length, "e_mean": mean E}``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from empbench.contract.scene import Scene

#: The forms of the intrinsic reward (``empbench rl --intrinsic``): ``raw`` = beta * E(s') (the paper's, a
#: non-negative bonus), ``penalty`` = beta * (E(s') - E_max), a non-positive cost for low-empowerment states.
INTRINSIC_FORMS = ("raw", "penalty")


def check_weights(beta: float, offset: float) -> None:
    """Raise naming the argument unless ``beta`` is a finite number >= 0 and ``offset`` a finite number of nats."""
    if not isinstance(beta, (int, float, np.floating, np.integer)) or isinstance(beta, bool) \
            or not np.isfinite(beta) or beta < 0:
        raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
    if not isinstance(offset, (int, float, np.floating, np.integer)) or isinstance(offset, bool) \
            or not np.isfinite(offset):
        raise ValueError(f"offset must be a finite number of nats (0 for the raw bonus, E_max for the "
                         f"penalty form), got {offset!r}")


def intrinsic_rewards(values: np.ndarray, unstable: np.ndarray, beta: float,
                      offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(E, beta * (E - offset)) per reached state; both 0 where the step was unstable."""
    values = np.asarray(values, dtype=np.float64)
    # a step MuJoCo found unstable reset the simulator: its "reached state" is not one, so it earns nothing
    values = np.where(unstable, 0.0, values)
    return values, np.where(unstable, 0.0, float(beta) * (values - float(offset)))


def step_info(extrinsic: float, intrinsic: float, value: float, offset: float) -> dict[str, float]:
    """The reward keys every intrinsic-reward wrapper adds to a step's ``info``."""
    return {"reward_extrinsic": float(extrinsic), "reward_intrinsic": float(intrinsic),
            "empowerment": float(value), "empowerment_offset": float(offset)}


class EmpowermentReward(VecEnvWrapper):
    """Adds ``beta * (E - offset)`` at the reached state to every reward (see module docstring).

    Args:
        venv: a vector env of EmpowermentEnv instances over ``scene``.
        source: a :class:`~empbench.rl.sources.DirectSource` or :class:`~empbench.rl.sources.LookupSource`.
        beta: the weight of the intrinsic reward (>= 0).
        scene: the scene of the envs (for decoding observations and rendering).
        obs: what the envs observe, one of :data:`empbench.sim.envs.OBSERVATIONS` (``"state"``: normalised states).
        offset: nats subtracted from E before weighting (finite; 0 = the raw bonus, E_max = the penalty form).
    """

    def __init__(self, venv: VecEnv, source: Any, *, beta: float, scene: Scene, obs: str = "state",
                 offset: float = 0.0) -> None:
        check_weights(beta, offset)
        from empbench.sim.envs import OBSERVATIONS

        if obs not in OBSERVATIONS:
            raise ValueError(f"obs must be one of {', '.join(OBSERVATIONS)}, got {obs!r}")
        super().__init__(venv)
        self.source = source
        self.beta = float(beta)
        self.offset = float(offset)
        self.scene = scene
        self.obs_mode = obs
        self._renderer: Any = None
        self._ep_int = np.zeros(self.num_envs)
        self._ep_emp = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=int)

    def reset(self) -> np.ndarray:
        """Reset every env (and the per-episode intrinsic sums)."""
        self._ep_int[:] = 0.0
        self._ep_emp[:] = 0.0
        self._ep_len[:] = 0
        return self.venv.reset()  # type: ignore[return-value]  # a Box observation space: one array

    # ------------------------------------------------------------------------------------------ reached
    def reached_observations(self, obs: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """The observation of the state each env reached this step (terminal observation where done)."""
        reached = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            if done:
                if "terminal_observation" not in infos[i]:
                    raise KeyError(f"env {i} finished an episode but its info has no 'terminal_observation'; wrap "
                                   "a stable-baselines3 VecEnv (DummyVecEnv / SubprocVecEnv)")
                reached[i] = infos[i]["terminal_observation"]
        return reached

    def reached_states(self, reached_obs: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """Raw states (n, d) of the reached states."""
        if self.obs_mode == "state":
            return np.asarray(reached_obs, dtype=np.float64) * self.scene.spec.state_scale
        try:
            return np.stack([np.asarray(info["state"], dtype=np.float64) for info in infos])
        except KeyError as exc:
            raise KeyError(f"{self.obs_mode!r} observations are not decoded into states: the envs must put the raw "
                           "state in info['state'] (EmpowermentEnv does)") from exc

    def _reached_pixels(self, reached_obs: np.ndarray, states: np.ndarray) -> np.ndarray:
        if self.obs_mode == "pixels":
            return np.asarray(reached_obs)
        if self._renderer is None:
            from empbench.sim.envs import PixelRenderer

            self._renderer = PixelRenderer(self.scene)
        return self._renderer.render(states)

    # --------------------------------------------------------------------------------------------- step
    def step_wait(self):
        """Step every env, then add beta * (E(reached state) - offset) to the rewards in one batched evaluation."""
        obs, rewards, dones, infos = self.venv.step_wait()
        reached = self.reached_observations(obs, dones, infos)
        states = self.reached_states(reached, infos)
        if self.source.needs == "pixels":
            values = self.source.values(pixels=self._reached_pixels(reached, states))
        else:
            values = self.source.values(states=states)
        unstable = np.array([bool(info.get("simulation_unstable")) for info in infos])
        values, intrinsic = intrinsic_rewards(values, unstable, self.beta, self.offset)
        extrinsic = np.asarray(rewards, dtype=np.float64)
        self._ep_int += intrinsic
        self._ep_emp += values
        self._ep_len += 1
        for i, info in enumerate(infos):
            info.update(step_info(extrinsic[i], intrinsic[i], values[i], self.offset))
            if dones[i]:
                info["episode_intrinsic"] = {"r": float(self._ep_int[i]), "l": int(self._ep_len[i]),
                                             "e_mean": float(self._ep_emp[i] / max(1, self._ep_len[i]))}
                self._ep_int[i] = self._ep_emp[i] = 0.0
                self._ep_len[i] = 0
        return obs, (extrinsic + intrinsic).astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the renderer (if one was made) and the wrapped envs."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.venv.close()
