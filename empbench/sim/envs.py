"""Gymnasium envs over any :class:`~empbench.contract.scene.Scene`.

``gymnasium.make("empbench/Pendulum-v0", obs="pixels"|"state"|"circular", reset="random"|"start")``; the
``dmc:*`` scenes are registered too, as ``empbench/dmc-<task>-v0`` (e.g. ``empbench/dmc-cartpole-balance-v0``);
see :data:`ENV_IDS`.

* ``obs="state"``: the normalised declared state (float32), e.g. (theta/pi wrapped, theta_dot/8).
* ``obs="circular"``: the same with each angle as (cos, sin), e.g. (cos theta, sin theta, theta_dot/8): continuous
  where the wrapped angle jumps (at +-pi, the pendulum's hanging start), as gymnasium's Pendulum observes it.
* ``obs="pixels"``: (64, 64, 3*frames) uint8 RGB. With ``frames`` > 1 the frames show the state at
  t - (frames-1)*dt, ..., t, where earlier poses are q - j*dt*qdot: the observation is a function of the state
  alone, so a landscape over a grid of states is well defined and rendering a grid state needs no history.
* ``reset="random"`` draws from the declared reset box (data collection); ``"start"`` uses the fixed start (RL).
* Reward: 1 on reaching the declared goal box (which also ends the episode), else 0; episodes are truncated
  after ``episode_steps``. ``info["state"]`` carries the raw state; :meth:`EmpowermentEnv.set_state` sets it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from empbench.contract.estimator import StateBatch
from empbench.contract.scene import Scene
from empbench.sim.rendering import FrameRenderer, is_blank

IMAGE_SIZE = 64
BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
OBSERVATIONS = ("state", "circular", "pixels")  # what an EmpowermentEnv can observe (see module docstring)


class PixelRenderer:
    """Renders the (possibly stacked) pixel observation of raw states for one scene; a context manager that
    closes its GL context on exit (``with PixelRenderer(scene) as r: px = r.render(states)``)."""

    def __init__(self, scene: Scene, *, size: int = IMAGE_SIZE) -> None:
        self.scene = scene
        self.frames = scene.spec.frames
        self._data = mujoco.MjData(scene.model)
        self._renderer = FrameRenderer(scene.model, size=size, camera=scene.spec.camera)
        self._vel_of_pos = self._velocity_partners()
        # what poses() needs, worked out once: the positions that have a velocity, those velocities, and how
        # far back (in seconds) each stacked frame looks
        self._moved = np.flatnonzero(self._vel_of_pos >= 0)
        self._moved_vel = self._vel_of_pos[self._moved]
        self._back = ((self.frames - 1 - np.arange(self.frames)) * scene.spec.control_dt)[None, :, None]
        self.renders_live = self._frame_is_the_live_pose()

    def _frame_is_the_live_pose(self) -> bool:
        """Whether :meth:`render_live` gives :meth:`render`'s frame: one frame per observation (it shows the state
        itself), every qpos declared (nothing an MjData holds beyond the declared state moves the picture), and
        nothing drawn from a stage after the position kinematics (tendons, flexes, skins and rangefinder rays need
        ``mj_forward``'s later stages; mocap bodies are set outside the declared state)."""
        m = self.scene.model
        declared = {c.address for c in self.scene.spec.state if c.kind == "pos"}
        rangefinder = int(mujoco.mjtSensor.mjSENS_RANGEFINDER)
        return (self.frames == 1 and declared == set(range(m.nq)) and m.nmocap == 0 and m.ntendon == 0
                and getattr(m, "nskin", 0) == 0 and getattr(m, "nflex", 0) == 0
                and not np.any(np.asarray(m.sensor_type) == rangefinder))

    def _velocity_partners(self) -> np.ndarray:
        comps = self.scene.spec.state
        partner = np.full(len(comps), -1)
        for i, c in enumerate(comps):
            if c.kind == "pos":
                for j, v in enumerate(comps):
                    if v.kind == "vel" and v.joint == c.joint:
                        partner[i] = j
        return partner

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self._renderer.size, self._renderer.size, 3 * self.frames)

    def poses(self, raw_states: np.ndarray) -> np.ndarray:
        """(n, d) raw states -> the (n, frames, d) poses their stacked frames show, oldest first: frame f is the
        state ``frames - 1 - f`` control steps back, positions moved back along their velocities."""
        raw_states = np.asarray(raw_states, dtype=np.float64)
        if raw_states.ndim == 1:
            raw_states = raw_states[None]
        if self.frames == 1:  # the frame shows the state itself
            return raw_states[:, None, :].copy()
        poses = np.empty((raw_states.shape[0], self.frames, raw_states.shape[1]))
        poses[...] = raw_states[:, None, :]
        if len(self._moved):
            poses[:, :, self._moved] -= self._back * raw_states[:, None, self._moved_vel]
        return poses

    def render(self, raw_states: np.ndarray) -> np.ndarray:
        """(n, d) raw states -> (n, H, W, 3*frames) uint8, in one batch: the poses and MuJoCo state vectors of all
        frames are computed up front, then each frame is set (``mj_setState`` + ``mj_forward``, exactly as
        :meth:`Scene.write_state`) and drawn by the one renderer straight into its place in the stack."""
        poses = self.poses(raw_states)
        n = len(poses)
        size = self._renderer.size
        out = np.empty((n, size, size, 3 * self.frames), dtype=np.uint8)
        physics = self.scene.physics_states(poses.reshape(n * self.frames, -1)).reshape(n, self.frames, -1)
        # (n, frames, H, W, 3) view of the stack: frame f of state i is out[i, :, :, 3f:3f+3]
        slots = out.reshape(n, size, size, self.frames, 3).transpose(0, 3, 1, 2, 4)
        self._renderer.render_states(self._data, physics, slots)
        return out

    def render_live(self, data: mujoco.MjData) -> np.ndarray:
        """The (1, H, W, 3) observation of the state ``data`` holds, drawn from ``data`` itself: its position stages
        (kinematics, centres of mass, cameras and lights) are brought up to date and nothing else is touched, so a
        following ``mj_step`` is unchanged. The same frame as ``render`` of that state, without copying
        it into a second MjData and running ``mj_forward`` there (the env's per-step path). Only where
        :attr:`renders_live`."""
        if not self.renders_live:
            raise ValueError(f"{self.scene.name}: its frame is not the live pose (stacked frames, undeclared "
                             "positions, mocap, tendons, skin, flex or rangefinders); use render(raw_states)")
        m = self.scene.model
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_camlight(m, data)
        out = np.empty((1, self._renderer.size, self._renderer.size, 3), dtype=np.uint8)
        self._renderer.render(data, out=out[0])
        return out

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> PixelRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def evaluate_raw(estimator: Any, raw_states: np.ndarray, **options: Any) -> np.ndarray:
    """Evaluate an estimator (with ``scene`` and ``observation`` members) at raw states, rendering frames first
    for a pixel estimator; for development and diagnostics."""
    scene = estimator.scene
    if estimator.observation == "pixels":
        with PixelRenderer(scene) as renderer:
            return estimator.evaluate(StateBatch.from_pixels(scene, renderer.render(raw_states)), **options)
    return estimator.evaluate(StateBatch.from_states(scene, raw_states), **options)


class EmpowermentEnv(gymnasium.Env):
    """A gymnasium env over an empbench scene (see module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scene: Scene | str = "pendulum", obs: str = "state", reset: str = "random",
                 render_mode: str | None = None) -> None:
        if isinstance(scene, str):
            from empbench.sim.scenes import load_scene

            scene = load_scene(scene)
        if obs not in OBSERVATIONS:
            raise ValueError(f"obs must be one of {', '.join(OBSERVATIONS)}, got {obs!r}")
        if reset not in ("random", "start"):
            raise ValueError(f"reset must be 'random' or 'start', got {reset!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.scene = scene
        self.obs_mode = obs
        self.reset_mode = reset
        self.render_mode = render_mode
        spec = scene.spec
        self.action_space = spaces.Box(spec.action_low.astype(np.float32), spec.action_high.astype(np.float32),
                                       dtype=np.float32)
        self._pixels: PixelRenderer | None = None
        if obs == "pixels":
            self._pixels = PixelRenderer(scene)
            self.observation_space = spaces.Box(0, 255, self._pixels.shape, dtype=np.uint8)
        else:
            dim = scene.circular_dim if obs == "circular" else scene.state_dim
            self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float32)
        self._data = mujoco.MjData(scene.model)
        self._nu = scene.nu
        self._bad_qacc = self._data.warning[BAD_QACC]  # a live view of the counter (read twice a step)
        self._steps = 0
        self.unstable_steps = 0  # steps MuJoCo found unstable (each ends its episode, flagged in info)
        self._render_view: PixelRenderer | None = None

    # ------------------------------------------------------------------------------------------- state
    def get_state(self) -> np.ndarray:
        """The raw declared state (e.g. theta, theta_dot), exact."""
        return self.scene.read_state(self._data)

    def set_state(self, raw_state: np.ndarray) -> None:
        """Set the simulator exactly to a raw declared state (velocities of undeclared joints zero)."""
        self.scene.write_state(self._data, np.asarray(raw_state, dtype=np.float64))

    def _observation(self, state: np.ndarray) -> np.ndarray:
        """The observation of the raw state ``state`` (the env's current one)."""
        if self._pixels is not None:
            if self._pixels.renders_live:
                return self._pixels.render_live(self._data)[0]
            return self._pixels.render(state)[0]
        if self.obs_mode == "circular":
            return self.scene.circular(state).astype(np.float32)
        return self.scene.normalise(state).astype(np.float32)

    # ------------------------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.scene.model, self._data)
        options = options or {}
        mode = options.get("reset", self.reset_mode)
        if "state" in options:
            start = np.asarray(options["state"], dtype=np.float64)
        elif mode == "start":
            start = self.scene.spec.start
        else:
            start = self.scene.sample_reset(self.np_random, 1)[0]
        self.set_state(start)
        self._steps = 0
        state = self.get_state()
        return self._observation(state), {"state": state}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float64).reshape(self._nu)
        if not all(map(math.isfinite, action.tolist())):  # (plain Python: cheaper than numpy on a few values)
            raise ValueError(f"action must be finite, got {action}")
        self._data.ctrl[:] = self.scene.clip_actions(action)
        warnings_before = self._bad_qacc.number
        mujoco.mj_step(self.scene.model, self._data, nstep=self.scene.n_substeps)
        self._steps += 1
        state = self.get_state()
        values = state.tolist()
        info: dict[str, Any] = {"state": state}
        # MuJoCo answers an unstable step by warning and silently resetting the state: that step is not data
        unstable = self._bad_qacc.number > warnings_before or not all(map(math.isfinite, values))
        if unstable:
            self.unstable_steps += 1
            info["simulation_unstable"] = True
        goal = self.scene.spec.goal
        reached = goal is not None and not unstable and goal.holds(values)
        truncated = self._steps >= self.scene.spec.episode_steps or unstable
        return self._observation(state), float(reached), reached, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._render_view is None:
            self._render_view = self._pixels or PixelRenderer(self.scene)
        frame = self._render_view.render(self.get_state())[0][..., -3:]
        return frame

    def close(self) -> None:
        for view in {id(v): v for v in (self._pixels, self._render_view) if v is not None}.values():
            view.close()
        self._pixels = self._render_view = None


def _dmc_ids() -> dict[str, str]:
    from empbench.sim.scenes import DMC_CHANNELS

    return {f"empbench/dmc-{task}-v0": f"dmc:{task}" for task in DMC_CHANNELS}


#: Gymnasium id -> empbench env name: the two built-in scenes and every ``dmc:*`` task (dm_control's MJCF with an
#: empbench channel), e.g. ``empbench/dmc-cartpole-balance-v0`` for ``dmc:cartpole-balance``.
ENV_IDS = {"empbench/Pendulum-v0": "pendulum", "empbench/DoubleTunnel-v0": "double_tunnel", **_dmc_ids()}


def register_gymnasium_envs() -> None:
    """Register the built-in scenes with gymnasium (idempotent)."""
    for env_id, scene in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="empbench.sim.envs:EmpowermentEnv", kwargs={"scene": scene})


__all__ = ["EmpowermentEnv", "PixelRenderer", "register_gymnasium_envs", "is_blank", "ENV_IDS"]
