"""Drafting a channel block for a model that has none: a Gymnasium MuJoCo env, a dm_control task, or any MJCF.

``draft("gymnasium:Reacher-v5")`` (also ``dmc:reacher-easy`` or a path) reads the model and its env's settings, runs
short random-policy rollouts, and proposes every ``empbench:*`` field, each with the reason it was chosen
(:attr:`Draft.notes`, written as comments into :meth:`Draft.mjcf`):

* the state: every scalar (hinge or slide) joint's position and velocity; free and ball joints are left out;
* scales: a limited joint's range, an unlimited hinge's pi (wrapped), else the 99th percentile of what the rollouts
  reached; wrap flags for unlimited hinges;
* ``control_dt`` from the env's frame skip (Gymnasium), its control timestep (dm_control), else a multiple of the
  model's timestep near 0.05 s; action bounds from ``ctrlrange``; noise 0.05 and power P = E||a||^2 of uniform
  actions, the conventions of the built-in scenes;
* the grid over the two coordinates that move most in k steps under random actions, every other coordinate at its
  start value; resets over the range the rollouts reached;
* the horizon (5, as the built-in scenes) and the reference's alphabet (levels, a held alphabet for many actuators)
  and the grid's resolution so that the reference's measured cost fits ``budget`` seconds;
* a camera: the model's own, or a drafted one that looks at the moving bodies across their plane of motion.

Nothing here is a physical truth about the task: it is a starting point to read, change and keep. ``empbench scene
draft`` writes it; ``empbench run ESTIMATOR gymnasium:ID`` drafts in memory and keeps the drafted MJCF in the run
folder.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.scene import Scene

PREFIXES = ("gymnasium:", "dmc:")
HORIZON = 5
NOISE_STD = 0.05
GRID_SIDE = 21  # points per varying coordinate at most (the built-in scenes' resolution)
PREFERRED_SIDE = 11  # a larger alphabet is chosen only while the grid keeps at least this many points a side
DEFAULT_BUDGET = 60.0  # seconds of reference computation a drafted channel may cost
# The draft plans for this fraction of the budget: one state is measured once, and on a loaded 2-core machine the
# same landscape then ran up to 3x slower (a drafted Reacher-v5 measured at 0.36 s a state ran at 1.07 s)
PLANNED_FRACTION = 0.5
MAX_SEQUENCES = 4096  # sequences per state a drafted alphabet may hold
ROLLOUTS, ROLLOUT_STEPS = 64, 40
CAMERA = "empbench_view"


class DraftError(EmpbenchError):
    """A model that cannot be drafted (no actuator, no scalar joint, an unknown env id)."""


@dataclasses.dataclass
class Draft:
    """A drafted channel: the model's MJCF (``xml``, with a drafted camera where it had none), the ``channel`` block
    as field -> value, and the ``notes`` that say why each field is what it is."""

    source: str
    xml: str
    channel: dict[str, Any]
    notes: dict[str, str]
    assets: dict[str, bytes] = dataclasses.field(default_factory=dict)

    def mjcf(self) -> str:
        """The MJCF with the channel block inside ``<custom>``, each field after a comment giving its reason."""
        lines = [f"  <!-- empbench channel drafted from {self.source} by `empbench scene draft`: a starting point;"
                 " read every field and change what does not fit the task (docs/scenes.md) -->", "  <custom>"]
        for name, value in self.channel.items():
            if name in self.notes:
                lines.append(f"    <!-- {self.notes[name]} -->")
            if isinstance(value, str):
                lines.append(f'    <text name="empbench:{name}" data="{value}"/>')
            else:
                data = " ".join(_num(v) for v in np.atleast_1d(np.asarray(value, dtype=float)))
                lines.append(f'    <numeric name="empbench:{name}" data="{data}"/>')
        lines.append("  </custom>")
        block = "\n".join(lines) + "\n"
        return re.sub(r"</mujoco>\s*$", block + "</mujoco>\n", self.xml.rstrip() + "\n")

    def scene(self, name: str | None = None) -> Scene:
        """The drafted scene, compiled from :meth:`mjcf` (so that it is exactly the scene the written file holds)."""
        xml = self.mjcf()
        scene = Scene.from_xml_string(xml, name=name or self.source, assets=self.assets,
                                      source=f"{self.source} (drafted)")
        scene.drafted_mjcf = xml  # the runner keeps it in the run folder, so the run can be reproduced
        return scene

    def summary(self) -> str:
        return "\n".join(f"  {name}: {self.notes[name]}" for name in self.channel if name in self.notes)


def _num(v: float) -> str:
    return f"{v:.6g}"


# ------------------------------------------------------------------------------------------------ sources
@dataclasses.dataclass
class _Source:
    xml: str
    assets: dict[str, bytes]
    control_dt: float | None
    episode_steps: int | None
    why_dt: str


def _gymnasium(env_id: str) -> _Source:
    import gymnasium

    try:
        env = gymnasium.make(env_id)
    except Exception as exc:  # noqa: BLE001 - gymnasium raises several kinds for an unknown or broken id
        raise DraftError(f"gymnasium:{env_id}: gymnasium.make failed ({type(exc).__name__}: {exc}); check the id "
                         "(gymnasium.pprint_registry() lists them)") from exc
    base: Any = env.unwrapped  # a MujocoEnv: model, frame_skip, fullpath
    path = getattr(base, "fullpath", None)
    if path is None or not hasattr(base, "frame_skip"):
        raise DraftError(f"gymnasium:{env_id} is not a MuJoCo env built from an MJCF file (no .fullpath)")
    model = base.model
    dt = float(base.frame_skip) * float(model.opt.timestep)
    steps = env.spec.max_episode_steps if env.spec is not None else None
    env.close()
    return _Source(_flat_xml(model_path=str(path)), {}, dt,
                   int(steps) if steps else None, f"the env's frame_skip {base.frame_skip} x timestep "
                   f"{model.opt.timestep:g} s")


def _dmc(task: str) -> _Source:
    import importlib

    domain, _, name = task.partition("-")
    try:
        from dm_control import suite

        env = suite.load(domain, name.replace("-", "_"))
    except Exception as exc:  # noqa: BLE001
        raise DraftError(f"dmc:{task}: dm_control could not load domain {domain!r}, task {name!r} ({exc}); the "
                         "suite's tasks are dm_control.suite.ALL_TASKS") from exc
    dt = float(env.control_timestep())
    steps = int(round(env._time_limit / dt)) if math.isfinite(getattr(env, "_time_limit", math.inf)) else None
    xml, assets = importlib.import_module(f"dm_control.suite.{domain}").get_model_and_assets()
    xml = xml.decode() if isinstance(xml, bytes) else xml
    return _Source(_flat_xml(xml=xml, assets=assets), {}, dt, steps, "the task's control timestep")


def _path(path: str) -> _Source:
    from pathlib import Path

    if not Path(path).is_file():
        raise DraftError(f"scene file {path!r} does not exist; pass an MJCF .xml file, gymnasium:ID or dmc:TASK")
    return _Source(_flat_xml(model_path=path), {}, None, None, "")


def _flat_xml(*, model_path: str | None = None, xml: str | None = None,
              assets: dict[str, bytes] | None = None) -> str:
    """The model as one MJCF document (includes resolved; built-in textures only, so it stands alone)."""
    spec = mujoco.MjSpec.from_file(model_path) if model_path else mujoco.MjSpec.from_string(xml, assets or {})
    spec.compile()
    return str(spec.to_xml())


# ------------------------------------------------------------------------------------------------- drafting
def draft(source: str, *, budget: float = DEFAULT_BUDGET, seed: int = 0,
          reference_cost: Callable[[Scene], float] | None = None) -> Draft:
    """Draft a channel for ``source`` (see the module docstring). ``reference_cost(scene)`` gives the reference's
    seconds for one state of a scene (default: measured with the installed reference, on the grid's centre)."""
    if source.startswith("gymnasium:"):
        src = _gymnasium(source.removeprefix("gymnasium:"))
    elif source.startswith("dmc:"):
        src = _dmc(source.removeprefix("dmc:"))
    else:
        src = _path(source)
    model = mujoco.MjModel.from_xml_string(src.xml, src.assets)
    if model.nu < 1:
        raise DraftError(f"{source}: the model has no actuator; empowerment needs actions (add one under "
                         "<actuator>)")
    notes: dict[str, str] = {}
    ch: dict[str, Any] = {}
    # --- control step and actions
    if src.control_dt is None:
        n = max(1, int(round(0.05 / model.opt.timestep)))
        ch["control_dt"] = n * float(model.opt.timestep)
        notes["control_dt"] = f"{n} x the timestep {model.opt.timestep:g} s, near 0.05 s (no env to say otherwise)"
    else:
        ch["control_dt"] = src.control_dt
        notes["control_dt"] = src.why_dt
    low, high = np.full(model.nu, -1.0), np.full(model.nu, 1.0)
    limited = model.actuator_ctrllimited.astype(bool)
    low[limited], high[limited] = model.actuator_ctrlrange[limited, 0], model.actuator_ctrlrange[limited, 1]
    ch["action_low"], ch["action_high"] = low.tolist(), high.tolist()
    notes["action_low"] = ("each actuator's ctrlrange" if limited.all() else
                           "ctrlrange where limited, [-1, 1] where not")
    # --- state components
    joints = [j for j in range(model.njnt)
              if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
              and mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
    if not joints:
        raise DraftError(f"{source}: no named hinge or slide joint to build a state from")
    left_out = model.njnt - len(joints)
    # --- what random actions do: rollouts from the model's start; joints they never move are left out
    rng = np.random.default_rng(seed)
    visited, moves = _rollouts(model, joints, float(ch["control_dt"]), low, high, rng)
    n = len(joints)
    moved = (np.std(moves[:, :n], axis=0) > 1e-9) | (np.std(moves[:, n:], axis=0) > 1e-9)
    if not moved.any():
        raise DraftError(f"{source}: random actions move no hinge or slide joint; check the actuators' gears")
    unmoved = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j, m in zip(joints, moved) if not m]
    keep = np.concatenate([moved, moved])
    joints = [j for j, m in zip(joints, moved) if m]
    visited, moves = visited[:, keep], moves[:, keep]
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    labels = [f"{n}.pos" for n in names] + [f"{n}.vel" for n in names]
    ch["state"] = " ".join(labels)
    notes["state"] = ("the position and velocity of every hinge and slide joint the actions move"
                      + (f"; {left_out} free, ball or unnamed joint(s) left out" if left_out else "")
                      + (f"; left out as random actions never moved them: {', '.join(unmoved)}" if unmoved else ""))
    d = len(labels)
    qpos0 = np.array([model.qpos0[model.jnt_qposadr[j]] for j in joints])
    start = np.concatenate([qpos0, np.zeros(len(joints))])
    hinge = np.array([int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE) for j in joints])
    jlimited = np.array([bool(model.jnt_limited[j]) for j in joints])
    ranges = np.array([model.jnt_range[j] for j in joints])
    wrap = np.concatenate([hinge & ~jlimited, np.zeros(len(joints), dtype=bool)])
    reach = np.maximum(np.percentile(np.abs(visited), 99, axis=0), 1e-3)
    scale = reach.copy()
    scale[:len(joints)] = np.where(jlimited, np.max(np.abs(ranges), axis=1), reach[:len(joints)])
    scale[wrap] = math.pi
    ch["state_scale"], ch["state_wrap"] = scale.tolist(), wrap.astype(int).tolist()
    notes["state_scale"] = ("limited joints: their range; unlimited hinges: pi; the rest (velocities, free slides): "
                            f"the 99th percentile of |value| over {ROLLOUTS} random-action rollouts")
    notes["state_wrap"] = "1 for each unlimited hinge (an angle wrapped into [-pi, pi))"
    # --- the grid: the two joint positions that move most in k steps (one joint: its position and velocity)
    spread = np.std(moves, axis=0) / scale
    n_joints = len(joints)
    if n_joints == 1:
        varying = [0, 1]
        why_grid = f"{labels[0]} and {labels[1]}, the only joint's position and velocity"
    else:
        varying = sorted(np.argsort(-spread[:n_joints])[:2].tolist())
        why_grid = (f"{labels[varying[0]]} and {labels[varying[1]]}, the two joint positions that move most in k "
                    "steps under random actions (every other coordinate at its start value)")
    lo = np.where(wrap, -math.pi, -scale)
    hi = np.where(wrap, math.pi, scale)
    pos = np.arange(d) < len(joints)
    lo[:len(joints)] = np.where(jlimited, np.maximum(lo[:len(joints)], ranges[:, 0]), lo[:len(joints)])
    hi[:len(joints)] = np.where(jlimited, np.minimum(hi[:len(joints)], ranges[:, 1]), hi[:len(joints)])
    grid_low, grid_high = start.copy(), start.copy()
    grid_low[varying], grid_high[varying] = lo[varying], hi[varying]
    ch["grid_low"], ch["grid_high"] = grid_low.tolist(), grid_high.tolist()
    ch["grid_mask"] = "none"
    reset_low = np.where(pos, np.minimum(np.percentile(visited, 1, axis=0), start), -reach)
    reset_high = np.where(pos, np.maximum(np.percentile(visited, 99, axis=0), start), reach)
    reset_low[varying], reset_high[varying] = lo[varying], hi[varying]
    ch["reset_low"], ch["reset_high"] = reset_low.tolist(), reset_high.tolist()
    notes["reset_low"] = "the range the rollouts reached (1st to 99th percentile), the whole grid on its coordinates"
    ch["start"] = start.tolist()
    notes["start"] = "the model's qpos0 at rest"
    ch["episode_steps"] = src.episode_steps or 200
    notes["episode_steps"] = ("the env's max_episode_steps" if src.episode_steps else "200 (no env to say otherwise)")
    ch["noise_std"] = NOISE_STD
    notes["noise_std"] = "0.05 in the normalised state, the built-in scenes' convention"
    ch["frames"] = 2
    notes["frames"] = "two stacked frames, so that pixel estimators see velocities"
    ch["camera"], notes["camera"], xml = _camera(model, src.xml, visited, joints)
    # --- horizon, alphabet and grid resolution within the budget
    ch["horizon"] = HORIZON
    notes["horizon"] = f"k = {HORIZON} agent steps, the built-in scenes' horizon"
    ch["power"] = HORIZON * float(np.sum((high - low) ** 2 / 12 + ((high + low) / 2) ** 2))
    notes["power"] = "E||a||^2 of k-step sequences uniform on the action box"
    _fit_budget(ch, notes, varying, why_grid, budget, labels, xml, src.assets, reference_cost)
    order = ["control_dt", "horizon", "action_low", "action_high", "noise_std", "power", "state", "state_scale",
             "state_wrap", "grid_low", "grid_high", "grid_shape", "grid_mask", "reset_low", "reset_high", "start",
             "episode_steps", "frames", "camera", "alphabet_levels", "alphabet_hold"]
    return Draft(source, xml, {k: ch[k] for k in order if k in ch}, notes, src.assets)


def _rollouts(model: mujoco.MjModel, joints: list[int], control_dt: float, low: np.ndarray, high: np.ndarray,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random-action rollouts from the start: every state visited (n, d) and every k-step change (n', d)."""
    data = mujoco.MjData(model)
    substeps = max(1, int(round(control_dt / model.opt.timestep)))
    qadr = np.array([model.jnt_qposadr[j] for j in joints])
    vadr = np.array([model.jnt_dofadr[j] for j in joints])
    states = []
    for _ in range(ROLLOUTS):
        mujoco.mj_resetData(model, data)
        data.qpos[qadr] += rng.uniform(-0.1, 0.1, len(qadr))
        mujoco.mj_forward(model, data)
        trajectory = []
        for _ in range(ROLLOUT_STEPS):
            data.ctrl[:] = rng.uniform(low, high)
            mujoco.mj_step(model, data, substeps)
            if not np.all(np.isfinite(data.qpos)):
                break
            trajectory.append(np.concatenate([data.qpos[qadr], data.qvel[vadr]]))
        states.append(np.array(trajectory))
    visited = np.concatenate(states)
    moves = np.concatenate([s[HORIZON:] - s[:-HORIZON] for s in states if len(s) > HORIZON])
    return visited, moves


def _camera(model: mujoco.MjModel, xml: str, visited: np.ndarray, joints: list[int]) -> tuple[str, str, str]:
    """The camera for pixel estimators: the model's first, or one drafted to look at the moving bodies across their
    plane of motion (added to the MJCF as ``empbench_view``)."""
    if model.ncam:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, 0)
        if name:
            return name, f"the model's own camera {name!r}", xml
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[j] for j in joints])
    points = []
    for state in visited[:: max(1, len(visited) // 200)]:
        data.qpos[:] = model.qpos0
        data.qpos[qadr] = state[:len(joints)]
        mujoco.mj_kinematics(model, data)
        points.append(data.xpos[1:].copy())
    pts = np.concatenate(points)
    centre = (pts.min(0) + pts.max(0)) / 2
    radius = max(float(np.max(np.linalg.norm(pts - centre, axis=1))), 0.05)
    normal = np.argmin(pts.var(0))  # the axis the bodies move least along: look along it
    view = np.zeros(3)
    view[normal] = 1.0
    pos = centre + view * radius / math.tan(math.radians(45 / 2)) * 1.3
    up = np.array([0.0, 0.0, 1.0]) if normal != 2 else np.array([0.0, 1.0, 0.0])
    x_axis = np.cross(up, view)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(view, x_axis)
    element = (f'    <camera name="{CAMERA}" pos="{" ".join(map(_num, pos))}" '
               f'xyaxes="{" ".join(map(_num, np.concatenate([x_axis, y_axis])))}" fovy="45"/>\n')
    drafted = re.sub(r"(<worldbody[^>]*>\n?)", lambda m: m.group(1) + element, xml, count=1)
    axis = "xyz"[normal]
    return CAMERA, (f"drafted: {CAMERA} looks along the {axis} axis, across the plane the bodies move in, from far "
                    "enough to frame them all"), drafted


def _fit_budget(ch: dict[str, Any], notes: dict[str, str], varying: list[int], why_grid: str, budget: float,
                labels: list[str], xml: str, assets: dict[str, bytes],
                reference_cost: Callable[[Scene], float] | None) -> None:
    """Choose the alphabet (levels, hold) and the grid's resolution so that the reference fits ``budget``: the
    largest alphabet whose measured cost of one state leaves a grid of PREFERRED_SIDE a side (at least 5) in it."""
    nu = len(ch["action_low"])
    options = sorted({(levels ** (math.ceil(HORIZON / hold) * nu), levels, hold)
                      for levels in (3, 2) for hold in range(1, HORIZON + 1)
                      if levels ** (math.ceil(HORIZON / hold) * nu) <= MAX_SEQUENCES},
                     key=lambda o: (o[0], -o[2]))  # smallest alphabet first; on a tie the finer hold
    options = [o for i, o in enumerate(options) if all(o[0] != p[0] for p in options[:i])]
    measure = reference_cost or _measured_reference_cost
    told = budget
    budget *= PLANNED_FRACTION
    chosen = None
    refused = ""
    previous: tuple[int, float] | None = None
    for sequences, levels, hold in options:
        if previous is not None and previous[1] * (sequences / previous[0]) ** 2 > 4 * budget / 25:
            break  # Blahut-Arimoto is quadratic in the sequences: this one would not fit, nor would larger ones
        channel = {**ch, "alphabet_levels": levels, "alphabet_hold": hold,
                   "grid_shape": [GRID_SIDE if i in varying else 1 for i in range(len(labels))]}
        try:
            per_state = measure(Scene.from_xml_string(xml, name="draft", assets=assets, channel=channel))
        except EmpbenchError as exc:  # the reference refuses the scene whatever its alphabet (too many dimensions)
            refused = str(exc).partition(": ")[2] or str(exc)
            break
        previous = (sequences, per_state)
        if per_state * 25 > budget:
            break
        if chosen is None or per_state * PREFERRED_SIDE**2 <= budget:  # a finer alphabet only on a fine enough grid
            chosen = (sequences, levels, hold, per_state)
    if chosen is None:  # the smallest alphabet on a 5 x 5 grid: estimators run, the reference refuses it
        sequences, levels, hold = options[0]
        ch["alphabet_levels"] = levels
        if hold > 1:
            ch["alphabet_hold"] = hold
        ch["grid_shape"] = [5 if i in varying else 1 for i in range(len(labels))]
        if refused:
            why = f"the reference refuses this scene ({refused})"
        else:
            per_state = previous[1] if previous is not None else math.inf
            why = (f"about {25 * per_state:.0f} s of reference even at the smallest alphabet, over half the "
                   f"budget of {told:g} s, so the reference refuses it (pass a larger --reference-budget)")
        notes["alphabet_levels"] = (f"{levels} levels per actuator, each action held {hold} steps: {sequences} "
                                    "sequences per state, the smallest alphabet")
        notes["grid_shape"] = f"5 x 5 over {why_grid}: {why}"
        return
    sequences, levels, hold, per_state = chosen
    side = min(GRID_SIDE, int(math.sqrt(budget / max(per_state, 1e-9))))
    ch["alphabet_levels"] = levels
    if hold > 1:
        ch["alphabet_hold"] = hold
    ch["grid_shape"] = [side if i in varying else 1 for i in range(len(labels))]
    held = f", each action held {hold} steps" if hold > 1 else ""
    notes["alphabet_levels"] = (f"{levels} levels per actuator{held}: {sequences} sequences per state, the largest "
                                f"alphabet that leaves {PREFERRED_SIDE} grid points a side within the budget "
                                f"({per_state:.2g} s a state, measured now)")
    notes["grid_shape"] = (f"{side} x {side} over {why_grid}: about {side * side * per_state:.0f} s of reference, "
                           f"within half the budget of {told:g} s (room for a busy machine)")


def _measured_reference_cost(scene: Scene) -> float:
    """Seconds of the installed reference for one state of the scene's grid, measured now (the reference's
    ``cost_estimate``; a grid already in the cache is measured on one state instead)."""
    from empbench.contract.estimator import StateBatch
    from empbench.contract.registry import get_plugins

    ref: Any = get_plugins().reference().build(scene)  # a ReferenceProvider (the capability says so)
    grid = scene.grid()
    cost = ref.cost_estimate(grid)
    if not cost.cached:
        return float(cost.per_state)
    start = time.perf_counter()
    ref.evaluate(StateBatch.from_states(scene, grid.points[len(grid.points) // 2][None]))
    return time.perf_counter() - start


DRAFT_VERSION = 3  # bump when drafting changes: it is part of the cache key


def drafted_scene(source: str, *, budget: float = DEFAULT_BUDGET, seed: int = 0) -> Scene:
    """The scene ``source`` drafted (see :func:`draft`), kept in the cache so that the same source drafts the same
    channel on this machine every time (the draft measures the reference here); ``scene.drafted_mjcf`` holds the
    drafted file, which is what reproduces the scene elsewhere."""
    import empbench
    from empbench.base import atomic
    from empbench.base.cache import cache_dir, make_key

    key = make_key("draft", DRAFT_VERSION, source, float(budget), int(seed), mujoco.__version__, empbench.__version__)
    path = cache_dir() / "drafts" / f"{key}.xml"
    try:
        xml = path.read_text()
        source_note = f"{source}, drafted channel read from {path}"
    except (OSError, UnicodeDecodeError):
        xml = draft(source, budget=budget, seed=seed).mjcf()
        source_note = f"{source}, drafted now (kept in {path})"
        try:
            atomic.write_text(path, xml)
        except OSError:  # a read-only cache only costs a re-draft next time
            source_note = f"{source}, drafted now"
    scene = Scene.from_xml_string(xml, name=source, source=source_note)
    scene.drafted_mjcf = xml
    return scene
