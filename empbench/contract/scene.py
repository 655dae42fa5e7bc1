"""A scene = a compiled MuJoCo model + the channel it declares: exact state access, batched k-step rollouts,
the landscape grid and the reset distributions. Pure physics; gymnasium lives in :mod:`empbench.sim.envs`."""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import logging
import math
import os
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Any

import mujoco
import mujoco.rollout
import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.spec import (
    FIELDS,
    OPTIONAL_FIELDS,
    Box,
    ChannelSpec,
    ChannelSpecError,
    raw_fields_from_model,
    spec_from_mapping,
)

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
log = logging.getLogger("empbench.mujoco")
MUJOCO_WARNINGS: collections.Counter[str] = collections.Counter()  # MuJoCo warning kind -> times seen


def _mujoco_warning(message: str) -> None:
    """MuJoCo's warnings go to the ``empbench.mujoco`` logger, the first of each kind only, instead of stderr
    and a MUJOCO_LOG.TXT in the working directory. Instabilities are counted where they matter anyway
    (:class:`SimulationFaults`)."""
    kind = message.split(" Time =")[0].split(" at DOF")[0]
    MUJOCO_WARNINGS[kind] += 1
    if MUJOCO_WARNINGS[kind] == 1:
        log.warning("MuJoCo: %s (further warnings of this kind are counted, not printed)", message)


if mujoco.get_mju_user_warning() is None:  # never replace a handler the user installed
    mujoco.set_mju_user_warning(_mujoco_warning)


MAX_GRID_STATES = 250_000  # every grid state is evaluated and gets a reference channel

class SceneError(EmpbenchError, ValueError):
    """A scene file could not be read or compiled; the message names the file and the fix."""


@dataclasses.dataclass
class SimulationFaults:
    """Counts of rollouts the simulator could not carry out faithfully.

    MuJoCo answers a huge or non-finite acceleration with a warning and a silent ``mj_resetData`` mid-step, so
    the state it returns looks ordinary but is not where the physics went. :meth:`Scene.rollout` detects that
    by the simulation clock (a reset sets ``time`` back to 0) and by non-finite values, and returns NaN for the
    affected rollouts; consumers drop those samples and report these counts.
    """

    rollouts: int = 0
    unstable: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"rollouts": self.rollouts, "unstable_rollouts": self.unstable}


@dataclasses.dataclass(frozen=True)
class Grid:
    """The landscape grid: ``axes[i]`` holds the values of state component i; ``points`` are all grid states
    (raw units) in C order, shape (prod(shape), d); ``mask`` (shape) marks the states that count."""

    axes: tuple[np.ndarray, ...]
    labels: tuple[str, ...]
    mask: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @cached_property
    def points(self) -> np.ndarray:
        mesh = np.meshgrid(*self.axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)

    @property
    def varying(self) -> tuple[int, ...]:
        """Indices of the components with more than one grid value (the landscape's image axes)."""
        return tuple(i for i, a in enumerate(self.axes) if len(a) > 1)


class Scene:
    """A MuJoCo scene with its declared channel.

    Raw states are the declared components (e.g. theta, theta_dot) in the simulator's units; normalised states
    are ``wrap(raw) / state_scale``. Components not in the state are held at the model's ``qpos0`` and zero
    velocity whenever a state is written.
    """

    def __init__(self, model: mujoco.MjModel, spec: ChannelSpec, *, name: str, xml: str, source: str) -> None:
        self.model = model
        self.spec = spec
        self.name = name
        self.xml = xml
        self.source = source
        self.n_substeps = int(round(spec.control_dt / model.opt.timestep))
        self._data = mujoco.MjData(model)
        self.faults = SimulationFaults()
        self.channel_fields: dict[str, Any] = {}  # the raw channel block (set by the constructors)
        self.drafted_mjcf: str | None = None  # the file a drafted scene was built from (empbench.sim.draft)
        self._probe_layout()

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_xml_path(cls, path: str | os.PathLike[str], *, name: str | None = None,
                      channel: Mapping[str, Any] | None = None) -> Scene:
        path = Path(path)
        if not path.is_file():
            raise SceneError(f"scene file {str(path)!r} does not exist; pass the path of an MJCF .xml file")
        try:
            xml = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"scene file {str(path)!r} could not be read as text: {exc}") from exc
        return cls._compile(xml, name=name or path.stem, source=str(path), channel=channel,
                            compile_from=path)

    @classmethod
    def from_xml_string(cls, xml: str, *, name: str, assets: Mapping[str, bytes] | None = None,
                        channel: Mapping[str, Any] | None = None, source: str | None = None) -> Scene:
        return cls._compile(xml, name=name, source=source or name, channel=channel, assets=assets)

    @classmethod
    def _compile(cls, xml: str, *, name: str, source: str, channel: Mapping[str, Any] | None,
                 assets: Mapping[str, bytes] | None = None, compile_from: Path | None = None) -> Scene:
        if not xml.strip():
            raise SceneError(f"scene {source!r} is empty; it must be an MJCF <mujoco> document")
        try:
            if compile_from is not None:  # keeps <include> and mesh paths relative to the file
                model = mujoco.MjModel.from_xml_path(str(compile_from))
            else:
                model = mujoco.MjModel.from_xml_string(xml, dict(assets or {}))
        except ValueError as exc:
            raise SceneError(f"scene {source!r} is not a valid MuJoCo MJCF file: {exc}") from exc
        raw = dict(channel) if channel is not None else raw_fields_from_model(model)
        spec = spec_from_mapping(model, raw, source=source)
        scene = cls(model, spec, name=name, xml=xml, source=source)
        scene.channel_fields = raw
        return scene

    def with_channel(self, **overrides: Any) -> Scene:
        """The same physics with some channel fields replaced (e.g. ``horizon=3, noise_std=0.05``), validated
        like the scene's own block. The result has its own content hash, so caches never mix the two."""
        unknown = sorted(set(overrides) - set(FIELDS) - set(OPTIONAL_FIELDS))
        if unknown:
            raise ChannelSpecError(f"unknown channel field(s) {unknown}; known: {sorted(FIELDS)}")
        if not overrides:
            return self
        raw = {**self.channel_fields, **overrides}
        told = ", ".join(f"{k}={v}" for k, v in sorted(overrides.items()))
        spec = spec_from_mapping(self.model, raw, source=f"{self.source} (overridden: {told})")
        scene = type(self)(self.model, spec, name=self.name, xml=self.xml, source=self.source)
        scene.channel_fields = raw
        scene.drafted_mjcf = self.drafted_mjcf
        return scene

    # --------------------------------------------------------------------------------------------- identity
    @cached_property
    def content_hash(self) -> str:
        """A digest of the scene's MJCF text and channel: changes whenever the physics or the channel do."""
        h = hashlib.sha256()
        h.update(self.xml.encode())
        h.update(repr(sorted(self.spec.as_dict().items())).encode())
        return h.hexdigest()[:16]

    @property
    def nu(self) -> int:
        return int(self.model.nu)

    @property
    def horizon(self) -> int:
        return self.spec.horizon

    @property
    def state_dim(self) -> int:
        return self.spec.state_dim

    @property
    def action_dim(self) -> int:
        """Length of a flattened k-step action sequence, k * nu."""
        return self.spec.horizon * self.nu

    @property
    def state_units(self) -> tuple[str, ...]:
        """Each state component's unit in the simulator: rad, rad/s for hinges; m, m/s for slides."""
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        units = []
        for c in self.spec.state:
            joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, c.joint)
            angular = int(self.model.jnt_type[joint]) == hinge
            units.append(("rad" if angular else "m") + ("/s" if c.kind == "vel" else ""))
        return tuple(units)

    # ------------------------------------------------------------------------------------------ state maps
    def _probe_layout(self) -> None:
        m, d = self.model, self._data
        mujoco.mj_resetData(m, d)
        self._nstate = mujoco.mj_stateSize(m, FULL)
        self._template = np.empty(self._nstate)
        mujoco.mj_getState(m, d, self._template, FULL)
        # locate qpos and qvel inside the full-physics state vector
        probe = np.empty(self._nstate)
        d.qpos[:] = np.arange(m.nq) + 1e6
        d.qvel[:] = np.arange(m.nv) + 2e6
        mujoco.mj_getState(m, d, probe, FULL)
        d.time = 3e6
        mujoco.mj_getState(m, d, probe, FULL)
        idx = {float(v): i for i, v in enumerate(probe)}
        self._time_index = idx[3e6]
        self._qpos_index = np.array([idx[float(i + 1e6)] for i in range(m.nq)], dtype=int)
        self._qvel_index = np.array([idx[float(i + 2e6)] for i in range(m.nv)], dtype=int)
        mujoco.mj_resetData(m, d)
        self._state_index = np.array([
            self._qpos_index[c.address] if c.kind == "pos" else self._qvel_index[c.address]
            for c in self.spec.state
        ], dtype=int)

    def observe(self, raw: np.ndarray) -> np.ndarray:
        """What a state estimator is given of raw states: here the states themselves (a float64 copy); the view of
        a scene with an ``empbench:observation_warp`` (:class:`empbench.contract.observed.ObservedScene`) warps them."""
        return np.array(raw, dtype=np.float64)

    def wrap(self, raw: np.ndarray) -> np.ndarray:
        """Wrap the angle components of raw states into [-pi, pi)."""
        raw = np.asarray(raw, dtype=np.float64)
        w = self.spec.state_wrap.astype(bool)
        if not w.any():
            return raw
        out = raw.copy()
        out[..., w] = (out[..., w] + np.pi) % (2 * np.pi) - np.pi
        return out

    def normalise(self, raw: np.ndarray) -> np.ndarray:
        """Raw states (..., d) -> the normalised state space in which noise_std is declared."""
        return self.wrap(raw) / self.spec.state_scale

    @property
    def circular_dim(self) -> int:
        """Length of :meth:`circular`'s vectors: the state's, plus one per angle."""
        return self.state_dim + int(self.spec.state_wrap.astype(bool).sum())

    def circular(self, raw: np.ndarray) -> np.ndarray:
        """Raw states (..., d) -> (..., :attr:`circular_dim`): each angle as (cos, sin), each other component
        normalised. Unlike :meth:`normalise`, continuous everywhere: the wrapped angle jumps from +1 to -1 at
        +-pi, which is where the pendulum hangs at rest."""
        raw = np.asarray(raw, dtype=np.float64)
        parts = []
        for j, wrapped in enumerate(self.spec.state_wrap.astype(bool)):
            if wrapped:
                parts += [np.cos(raw[..., j]), np.sin(raw[..., j])]
            else:
                parts.append(raw[..., j] / self.spec.state_scale[j])
        return np.stack(parts, axis=-1)

    def scaled(self, raw: np.ndarray) -> np.ndarray:
        """Raw states divided by the declared scale, angles left unwrapped: the coordinates in which distances
        between the end points of rollouts from one start are measured (no false jump at +-pi)."""
        return np.asarray(raw, dtype=np.float64) / self.spec.state_scale

    def physics_states(self, raw: np.ndarray) -> np.ndarray:
        """Raw states (n, d) -> full-physics MuJoCo state vectors (n, nstate) for :func:`mujoco.rollout`."""
        raw = np.atleast_2d(np.asarray(raw, dtype=np.float64))
        out = np.empty((raw.shape[0], self._nstate))
        out[:] = self._template
        out[:, self._state_index] = raw
        return out

    def states_from_physics(self, physics: np.ndarray) -> np.ndarray:
        """Full-physics state vectors (..., nstate) -> raw declared states (..., d)."""
        return np.asarray(physics)[..., self._state_index]

    def write_state(self, data: mujoco.MjData, raw: np.ndarray) -> None:
        """Set ``data`` exactly to a raw state (other coordinates at qpos0, velocities 0) and run mj_forward."""
        mujoco.mj_setState(self.model, data, self.physics_states(raw)[0], FULL)
        mujoco.mj_forward(self.model, data)

    def read_state(self, data: mujoco.MjData) -> np.ndarray:
        full = np.empty(self._nstate)
        mujoco.mj_getState(self.model, data, full, FULL)
        return self.states_from_physics(full)

    def clip_actions(self, actions: np.ndarray) -> np.ndarray:
        # np.clip's values, without its Python wrapper (the env calls this every step)
        return np.minimum(np.maximum(actions, self.spec.action_low), self.spec.action_high)

    # ------------------------------------------------------------------------------------------- rollouts
    @cached_property
    def _rollout_datas(self) -> list[mujoco.MjData]:
        return [mujoco.MjData(self.model) for _ in range(max(1, os.cpu_count() or 1))]

    def rollout(self, raw_states: np.ndarray, actions: np.ndarray, *, every_step: bool = False) -> np.ndarray:
        """Roll k-step action sequences out from exact states, in C across threads (``mujoco.rollout``).

        raw_states (n, d); actions (n, k, nu) held constant over each control step's physics substeps.
        Returns the raw state after the last step (n, d), or after each control step (n, k, d) if
        ``every_step``. A rollout that MuJoCo found unstable (it resets the state and warns) or that produced
        non-finite values comes back as NaN, whole, and is counted in :attr:`faults`: a blown-up simulation is
        never returned as data.
        """
        raw_states = np.atleast_2d(raw_states)
        actions = np.asarray(actions, dtype=np.float64)
        n, k = actions.shape[0], actions.shape[1]
        if raw_states.shape[0] != n:
            raw_states = np.broadcast_to(raw_states, (n, raw_states.shape[1]))
        control = np.repeat(self.clip_actions(actions), self.n_substeps, axis=1)
        init = self.physics_states(raw_states)
        state, _ = mujoco.rollout.rollout(self.model, self._rollout_datas, init, control)
        idx = np.arange(self.n_substeps - 1, k * self.n_substeps, self.n_substeps)
        out = self.states_from_physics(state[:, idx] if every_step else state[:, -1])
        # every substep advances the clock by one timestep; MuJoCo's reset on a bad acceleration rewinds it
        expected = init[:, self._time_index, None] + self.model.opt.timestep * np.arange(1, control.shape[1] + 1)
        clock_ok = np.all(np.abs(state[:, :, self._time_index] - expected) <= 1e-9 * (1.0 + np.abs(expected)),
                          axis=1)
        bad = ~clock_ok | ~np.all(np.isfinite(out.reshape(n, -1)), axis=1)
        self.faults.rollouts += n
        if bad.any():
            self.faults.unstable += int(bad.sum())
            out = np.array(out, dtype=np.float64)
            out[bad] = np.nan
        return out

    def advance_physics(self, physics: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance full-physics state vectors (n, nstate) by the control steps ``actions`` (n, j, nu), in C
        across threads; the primitive under :meth:`rollout` for callers that keep MuJoCo states between calls
        (e.g. a prefix tree of action sequences).

        Returns the full-physics states after the last step (n, nstate) and a mask ``ok`` (n,) that is False
        where MuJoCo reset an unstable simulation (the clock went back) or a value is not finite. Each call
        starts the constraint solver cold (zero warm-start), as every :meth:`rollout` does at its first step.
        Faults are not counted here: the caller knows how many sequences a state stands for.
        """
        physics = np.ascontiguousarray(physics, dtype=np.float64)
        actions = np.asarray(actions, dtype=np.float64)
        control = np.repeat(self.clip_actions(actions), self.n_substeps, axis=1)
        nstep = control.shape[1]
        # one thread pool for the process: a caller advancing a tree level by level makes many calls
        state, _ = mujoco.rollout.rollout(self.model, self._rollout_datas, physics, control, persistent_pool=True)
        last = state[:, -1]
        # the same clock test as :meth:`rollout`: every substep advances the time by one timestep
        expected = physics[:, self._time_index, None] + self.model.opt.timestep * np.arange(1, nstep + 1)
        ok = np.all(np.abs(state[:, :, self._time_index] - expected) <= 1e-9 * (1.0 + np.abs(expected)), axis=1)
        ok &= np.all(np.isfinite(last), axis=1)
        return last, ok

    # --------------------------------------------------------------------------------------- grid & resets
    def grid(self, shape: tuple[int, ...] | None = None) -> Grid:
        """The declared landscape grid (or the same box at another resolution), with its mask."""
        spec = self.spec
        shape = tuple(shape) if shape is not None else spec.grid_shape
        states = math.prod(shape)
        if states > MAX_GRID_STATES:  # refused before any point is allocated
            smaller = tuple(max(1, int(n * (MAX_GRID_STATES / states) ** (1 / len(shape)))) for n in shape)
            raise SceneError(f"{self.name}: empbench:grid_shape {' '.join(map(str, shape))} holds {states} grid "
                             f"states, over the limit of {MAX_GRID_STATES}; declare a smaller grid, e.g. "
                             f"empbench:grid_shape {' '.join(map(str, smaller))}")
        axes = tuple(np.linspace(lo, hi, n) if n > 1 else np.array([lo])
                     for lo, hi, n in zip(spec.grid_low, spec.grid_high, shape))
        grid = Grid(axes=axes, labels=spec.state_labels, mask=np.ones(shape, dtype=bool))
        if spec.grid_mask == "collision-free":
            grid = dataclasses.replace(grid, mask=self.collision_free(grid.points).reshape(shape))
        return grid

    def collision_free(self, raw: np.ndarray) -> np.ndarray:
        """Boolean (n,) mask of states at which no two geoms of the scene penetrate."""
        _m, d = self.model, self._data
        ok = np.empty(len(raw), dtype=bool)
        for i, s in enumerate(np.atleast_2d(raw)):
            self.write_state(d, s)
            ok[i] = not any(d.contact[j].dist < -1e-6 for j in range(d.ncon))
        return ok

    def sample_reset(self, rng: np.random.Generator, n: int = 1, box: Box | None = None) -> np.ndarray:
        """n states from the declared random-reset box, or from ``box`` (rejecting penetrating states when the grid
        masks them)."""
        box = self.spec.reset if box is None else box
        out = np.empty((0, self.state_dim))
        for _ in range(100):
            draw = rng.uniform(box.low, box.high, size=(max(n, 8) * 2, self.state_dim))
            if self.spec.grid_mask == "collision-free":
                draw = draw[self.collision_free(draw)]
            out = np.concatenate([out, draw])
            if len(out) >= n:
                return out[:n]
        raise RuntimeError(f"{self.name}: could not draw collision-free reset states from {box}")

    def __repr__(self) -> str:
        return f"Scene({self.name!r}, source={self.source!r}, k={self.horizon}, nu={self.nu}, d={self.state_dim})"
