"""The channel an env declares: the data that makes an empowerment estimate mean something.

A scene is any MuJoCo MJCF with at least one actuator and an ``empbench:*`` block of ``<custom>`` elements
(``<numeric>`` for numbers, ``<text>`` for words). :func:`spec_from_model` reads that block into a
:class:`ChannelSpec`; :func:`spec_from_mapping` builds the same thing from a Python mapping (used for
dm_control tasks, whose MJCF we do not own). Every field is validated, and a missing or inconsistent field is
reported together with all the others in one :class:`ChannelSpecError` that says how to fix it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.warps import problems_with as warp_problems

PREFIX = "empbench:"
REGION_PREFIX = PREFIX + "region:"
MASK_KINDS = ("none", "collision-free")

# name -> (kind, meaning); kind "numeric" (with an expected length rule) or "text".
FIELDS: dict[str, tuple[str, str]] = {
    "control_dt": ("numeric", "seconds per agent step (a multiple of <option timestep>)"),
    "horizon": ("numeric", "k, the number of agent steps in an action sequence"),
    "action_low": ("numeric", "lower action bound per actuator (nu values)"),
    "action_high": ("numeric", "upper action bound per actuator (nu values)"),
    "noise_std": ("numeric", "std of the Gaussian noise added to the normalised final state"),
    "power": ("numeric", "total power P of the k*nu action sequence, for Gaussian-channel methods"),
    "state": ("text", "the state components, e.g. 'hinge.pos hinge.vel' (scalar joints only)"),
    "state_scale": ("numeric", "normalised state = raw / scale (one value per component)"),
    "state_wrap": ("numeric", "1 where a component is an angle wrapped into [-pi, pi), else 0"),
    "grid_low": ("numeric", "landscape grid lower corner, raw state units"),
    "grid_high": ("numeric", "landscape grid upper corner, raw state units"),
    "grid_shape": ("numeric", "landscape grid points per component (1 fixes a component at grid_low)"),
    "grid_mask": ("text", "'none' or 'collision-free' (drop grid states where the scene's bodies penetrate)"),
    "reset_low": ("numeric", "random reset: uniform lower corner, raw state units"),
    "reset_high": ("numeric", "random reset: uniform upper corner, raw state units"),
    "start": ("numeric", "fixed start state for RL, raw state units"),
    "episode_steps": ("numeric", "agent steps per episode before truncation"),
}
OPTIONAL_FIELDS: dict[str, tuple[str, str]] = {
    "frames": ("numeric", "stacked frames in a pixel observation (default 1)"),
    "camera": ("text", "camera name for pixel observations (default: the free camera)"),
    "goal": ("numeric", "goal box 'low... high...' in raw state units: reward 1 and episode end"),
    "alphabet_levels": ("numeric", "the reference's action levels per actuator (default: the most that fit its cap)"),
    "alphabet_hold": ("numeric", "the reference's sequences hold each action for this many steps (default 1): a "
                                 "structured alphabet of levels**(ceil(k/hold)*nu) sequences"),
    "truth": ("text", "the channel a known-answer task's truth belongs to: 'gaussian' (power P) or 'alphabet'"),
    "observation_warp": ("text", "an invertible warp of the state that estimators without the simulator observe "
                                 "instead of it (empbench.contract.warps: asinh, half-cube, spiral); the channel is "
                                 "unchanged"),
}
TRUTH_KINDS = ("gaussian", "alphabet")
UNHASHED_DEFAULTS: dict[str, Any] = {"alphabet_levels": None, "alphabet_hold": 1, "truth": None,
                                     "observation_warp": None}


class ChannelSpecError(EmpbenchError, ValueError):
    """A scene's channel block is missing fields or has inconsistent ones; the message lists every problem."""


@dataclasses.dataclass(frozen=True)
class StateComponent:
    """One scalar of the channel's state: the position or velocity of a named hinge or slide joint."""

    joint: str
    kind: str  # "pos" or "vel"
    address: int  # index into qpos (kind "pos") or qvel (kind "vel")

    @property
    def label(self) -> str:
        return f"{self.joint}.{self.kind}"


@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned box in raw state units."""

    low: np.ndarray
    high: np.ndarray

    def contains(self, states: np.ndarray) -> np.ndarray:
        """Boolean (...,) mask of the states (..., d) inside the box (bounds included)."""
        return np.all((states >= self.low) & (states <= self.high), axis=-1)

    @functools.cached_property
    def _bounds(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.low.tolist(), self.high.tolist(), strict=True))

    def holds(self, state: Sequence[float]) -> bool:
        """Whether one state (d floats, e.g. ``array.tolist()``) is inside the box: :meth:`contains` for a single
        state in plain Python, which an env step calls without numpy's per-call cost (NaN is outside)."""
        return all(lo <= x <= hi for x, (lo, hi) in zip(state, self._bounds, strict=True))


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """The channel an env declares. Raw state units unless a name says 'normalised'; noise and power in the
    normalised state space and the actuator control units respectively."""

    control_dt: float
    horizon: int
    action_low: np.ndarray
    action_high: np.ndarray
    noise_std: float
    power: float
    state: tuple[StateComponent, ...]
    state_scale: np.ndarray
    state_wrap: np.ndarray
    grid_low: np.ndarray
    grid_high: np.ndarray
    grid_shape: tuple[int, ...]
    grid_mask: str
    reset: Box
    start: np.ndarray
    episode_steps: int
    frames: int = 1
    camera: str | None = None
    goal: Box | None = None
    alphabet_levels: int | None = None
    alphabet_hold: int = 1
    truth: str | None = None
    observation_warp: str | None = None
    regions: Mapping[str, Box] = dataclasses.field(default_factory=dict)

    @property
    def state_dim(self) -> int:
        return len(self.state)

    @property
    def noise_variance(self) -> float:
        """N = sigma^2, the per-dimension noise variance in the normalised state space."""
        return self.noise_std**2

    @property
    def state_labels(self) -> tuple[str, ...]:
        return tuple(c.label for c in self.state)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly view (used in metrics.json and cache keys)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in UNHASHED_DEFAULTS and v == UNHASHED_DEFAULTS[f.name]:
                continue  # the optional reference/truth fields appear only when declared (hashes stay put)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, Box):
                v = {"low": v.low.tolist(), "high": v.high.tolist()}
            elif f.name == "state":
                v = [c.label for c in v]
            elif f.name == "regions":
                v = {k: {"low": b.low.tolist(), "high": b.high.tolist()} for k, b in v.items()}
            out[f.name] = v
        return out


def raw_fields_from_model(model: mujoco.MjModel) -> dict[str, Any]:
    """The raw ``empbench:*`` fields of a compiled model (name without the prefix -> numbers or text)."""
    raw: dict[str, Any] = {}
    for i in range(model.nnumeric):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i) or ""
        if name.startswith(PREFIX):
            raw[name[len(PREFIX):]] = np.array(model.numeric(i).data, dtype=np.float64)
    for i in range(model.ntext):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXT, i) or ""
        if name.startswith(PREFIX):
            adr, size = int(model.text_adr[i]), int(model.text_size[i])
            raw[name[len(PREFIX):]] = bytes(model.text_data[adr : adr + size]).rstrip(b"\x00").decode()
    return raw


def spec_from_model(model: mujoco.MjModel, *, source: str = "scene") -> ChannelSpec:
    """Read and validate the ``empbench:*`` custom block of a compiled model."""
    return spec_from_mapping(model, raw_fields_from_model(model), source=source)


def spec_from_mapping(model: mujoco.MjModel, raw: Mapping[str, Any], *, source: str = "scene") -> ChannelSpec:
    """Validate a channel block given as a mapping of field name (without the ``empbench:`` prefix) to value."""
    problems: list[str] = []
    missing = [name for name in FIELDS if name not in raw]
    if missing:
        lines = "\n".join(f"  - empbench:{n}: {FIELDS[n][1]}" for n in missing)
        raise ChannelSpecError(
            f"{source}: the channel block is missing {len(missing)} field(s):\n{lines}\n"
            "Add them inside <custom> as <numeric name=\"empbench:NAME\" data=\"...\"/> (or <text .../> for "
            "'state' and 'grid_mask'); see envs_xml/pendulum.xml for a complete example."
        )
    if model.nu < 1:
        raise ChannelSpecError(f"{source}: the scene has no actuator; add one under <actuator> so actions exist.")

    def num(name: str, size: int | None = None) -> np.ndarray:
        value = raw[name]
        if isinstance(value, str):
            problems.append(f"empbench:{name} must be numeric, got text {value!r}")
            return np.zeros(size or 1)
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
        if not np.all(np.isfinite(arr)):
            problems.append(f"empbench:{name} has a non-finite value {arr.tolist()}")
        if size is not None and arr.size != size:
            problems.append(f"empbench:{name} needs {size} value(s), got {arr.size}")
            return np.resize(arr, size) if arr.size else np.zeros(size)
        return arr

    def scalar(name: str) -> float:
        return float(num(name, 1)[0])

    def text(name: str) -> str:
        value = raw[name]
        if not isinstance(value, str):
            problems.append(f"empbench:{name} must be <text>, got numbers")
            return ""
        return value.strip()

    control_dt = scalar("control_dt")
    n_sub = control_dt / model.opt.timestep if model.opt.timestep > 0 else 0.0
    if control_dt <= 0 or abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
        problems.append(
            f"empbench:control_dt = {control_dt} must be a positive multiple of <option timestep="
            f"\"{model.opt.timestep}\">"
        )
    horizon_f = scalar("horizon")
    if horizon_f < 1 or horizon_f != int(horizon_f):
        problems.append(f"empbench:horizon = {horizon_f} must be a whole number >= 1")
    action_low = num("action_low", model.nu)
    action_high = num("action_high", model.nu)
    if np.any(action_low >= action_high):
        problems.append("empbench:action_low must be below empbench:action_high for every actuator")
    for i in range(model.nu):
        if model.actuator_ctrllimited[i]:
            lo, hi = model.actuator_ctrlrange[i]
            if action_low[i] < lo - 1e-9 or action_high[i] > hi + 1e-9:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"#{i}"
                problems.append(
                    f"action bounds [{action_low[i]}, {action_high[i]}] of actuator {name!r} lie outside its "
                    f"ctrlrange [{lo}, {hi}]"
                )
    noise_std = scalar("noise_std")
    if not noise_std > 0:
        problems.append(f"empbench:noise_std = {noise_std} must be > 0 (the channel needs noise to be finite)")
    power = scalar("power")
    if not power > 0:
        problems.append(f"empbench:power = {power} must be > 0")

    components: list[StateComponent] = []
    tokens = text("state").split()
    for token in tokens:
        joint, _, kind = token.rpartition(".")
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint) if joint else -1
        if jid < 0 or kind not in ("pos", "vel"):
            joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
            problems.append(f"empbench:state component {token!r} must be JOINT.pos or JOINT.vel with JOINT in {joints}")
            continue
        if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            problems.append(f"empbench:state component {token!r}: only hinge and slide joints are supported")
            continue
        adr = int(model.jnt_qposadr[jid] if kind == "pos" else model.jnt_dofadr[jid])
        components.append(StateComponent(joint, kind, adr))
    if not components and not any("empbench:state" in p for p in problems):
        problems.append("empbench:state lists no component")
    d = max(len(tokens), 1)
    state_scale = num("state_scale", d)
    if np.any(state_scale <= 0):
        problems.append("empbench:state_scale must be > 0 for every component")
    state_wrap = num("state_wrap", d)
    grid_low, grid_high = num("grid_low", d), num("grid_high", d)
    grid_shape_f = num("grid_shape", d)
    if np.any(grid_shape_f < 1) or np.any(grid_shape_f != np.round(grid_shape_f)):
        problems.append("empbench:grid_shape must be whole numbers >= 1")
    if np.any(grid_low > grid_high):
        problems.append("empbench:grid_low must not exceed empbench:grid_high")
    grid_mask = text("grid_mask")
    if grid_mask not in MASK_KINDS:
        problems.append(f"empbench:grid_mask = {grid_mask!r} must be one of {MASK_KINDS}")
    reset = Box(num("reset_low", d), num("reset_high", d))
    if np.any(reset.low > reset.high):
        problems.append("empbench:reset_low must not exceed empbench:reset_high")
    start = num("start", d)
    episode_steps = scalar("episode_steps")
    if episode_steps < 1 or episode_steps != int(episode_steps):
        problems.append("empbench:episode_steps must be a whole number >= 1")

    frames = int(scalar("frames")) if "frames" in raw else 1
    if frames < 1:
        problems.append("empbench:frames must be >= 1")
    camera = text("camera") if "camera" in raw else None
    if camera and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        problems.append(f"empbench:camera names {camera!r}, which is not a camera of the scene")
    goal = None
    if "goal" in raw:
        g = num("goal", 2 * d)
        goal = Box(g[:d], g[d:])
    alphabet_levels = None
    if "alphabet_levels" in raw:
        lv = scalar("alphabet_levels")
        if lv < 2 or lv != int(lv):
            problems.append(f"empbench:alphabet_levels = {lv} must be a whole number >= 2")
        alphabet_levels = int(lv) if lv >= 2 and lv == int(lv) else None
    alphabet_hold = 1
    if "alphabet_hold" in raw:
        hold = scalar("alphabet_hold")
        if hold < 1 or hold != int(hold) or (horizon_f >= 1 and hold > horizon_f):
            problems.append(f"empbench:alphabet_hold = {hold} must be a whole number in [1, horizon]")
        else:
            alphabet_hold = int(hold)
    truth = text("truth") if "truth" in raw else None
    if truth is not None and truth not in TRUTH_KINDS:
        problems.append(f"empbench:truth = {truth!r} must be one of {TRUTH_KINDS}")
    observation_warp = text("observation_warp") if "observation_warp" in raw else None
    if observation_warp is not None:
        problems += warp_problems(observation_warp, state_dim=len(components),
                                  wrapped=bool(np.any(state_wrap != 0)))
    regions: dict[str, Box] = {}
    for key, _value in raw.items():
        if key.startswith("region:"):
            r = num(key, 2 * d)
            regions[key[len("region:"):]] = Box(r[:d], r[d:])
    known = set(FIELDS) | set(OPTIONAL_FIELDS)
    unknown = [k for k in raw if k not in known and not k.startswith("region:")]
    if unknown:
        problems.append(f"unknown channel field(s) {['empbench:' + k for k in unknown]}; known: {sorted(known)}")

    if problems:
        raise ChannelSpecError(f"{source}: inconsistent channel block:\n" + "\n".join(f"  - {p}" for p in problems))
    return ChannelSpec(
        control_dt=control_dt,
        horizon=int(horizon_f),
        action_low=action_low,
        action_high=action_high,
        noise_std=noise_std,
        power=power,
        state=tuple(components),
        state_scale=state_scale,
        state_wrap=state_wrap.astype(bool).astype(np.float64),
        grid_low=grid_low,
        grid_high=grid_high,
        grid_shape=tuple(int(n) for n in grid_shape_f),
        grid_mask=grid_mask,
        reset=reset,
        start=start,
        episode_steps=int(episode_steps),
        frames=frames,
        camera=camera or None,
        goal=goal,
        alphabet_levels=alphabet_levels,
        alphabet_hold=alphabet_hold,
        truth=truth,
        observation_warp=observation_warp,
        regions=regions,
    )
