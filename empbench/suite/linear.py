"""Linear tasks with a closed-form truth: chains of point masses on slide joints with springs and dampers.

Physics. ``n`` bodies nested in a chain, each on a slide joint along x (so joint i is the displacement of body i
from body i-1, and body i's absolute position is q_1 + ... + q_i), body i of mass ``1 + i/2``; every joint has the
same spring stiffness (towards 0) and damping; a motor of gear ``1 + j/2`` drives joint j for the first ``nu``
joints. No gravity acts along a slide axis and no geom collides. Actions are not clipped by MuJoCo
(``ctrllimited="false"``), so for every input the dynamics are exactly linear.

Integrator. MuJoCo's ``Euler`` is semi-implicit with *implicit damping*: per physics step of length h,
``(M + h D) a = B u - K q - D v``, then ``v' = v + h a`` and ``q' = q + h v'`` (springs are explicit; damping is
folded into the mass matrix). :func:`k_step_matrix` builds the control-step map from that recurrence in numpy,
from the task's parameters alone (the mass matrix ``L^T diag(m) L`` of the nested chain, never MuJoCo's), and chains
it over ``k`` zero-order-hold control steps of ``n_sub`` physics steps: ``s_k = Phi^k s_0 + G (a_1, ..., a_k)``.

Truth. The channel is ``y = G_obs a + n`` with ``G_obs`` the rows of the declared state (positions, or positions
and velocities) divided by their scale, ``n ~ N(0, sigma^2 I)`` and ``E||a||^2 <= P``: its capacity is Gaussian
water-filling on the squared singular values of ``G_obs`` (:func:`empbench.suite.truth.waterfill_capacity`, a
separate implementation from the estimators' :func:`empbench.maths.channel.gaussian_capacity`), the same at every
state (the landscape is flat). A task with a ``warp`` declares ``empbench:observation_warp``: learned state
estimators then observe the warped state (:mod:`empbench.contract.observed`), while the channel, and so the truth, stay
on the declared state.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from empbench.contract.warps import WARPS
from empbench.suite.params import ParamError, check_range, check_whole

TIMESTEP = 0.01
N_SUB = 10  # physics steps per control step: control dt 0.1 s


@dataclasses.dataclass(frozen=True)
class LinearParams:
    """One linear task. ``observe`` is ``"pos"`` (the n joint positions) or ``"posvel"`` (positions and
    velocities); ``levels``/``hold`` define the reference's (structured) alphabet."""

    dof: int
    actuated: int
    horizon: int
    stiffness: float
    damping: float
    noise_std: float
    power: float
    observe: str = "posvel"
    levels: int = 2
    hold: int = 1
    pixels: bool = False
    warp: str | None = None  # the empbench:observation_warp learned state estimators see (empbench.contract.warps)
    grid: int = 3  # grid points along each varying component
    grid_axes: int = 1  # how many leading state components vary over the (flat) grid

    def validate(self, task: str) -> None:
        check_whole(task, "dof", self.dof, 1, 8)
        check_whole(task, "actuated", self.actuated, 1, self.dof)
        check_whole(task, "horizon", self.horizon, 1, 20)
        check_range(task, "stiffness", self.stiffness, 0.0, 1e3, low_open=False)
        check_range(task, "damping", self.damping, 0.0, 1e3, low_open=False)
        check_range(task, "noise_std", self.noise_std, 0.0, 10.0)
        check_range(task, "power", self.power, 0.0, 1e4)
        if self.observe not in ("pos", "posvel"):
            raise ParamError(f"task {task!r}: parameter 'observe' = {self.observe!r} must be 'pos' or 'posvel'")
        check_whole(task, "levels", self.levels, 2, 5)
        check_whole(task, "hold", self.hold, 1, self.horizon)
        blocks = math.ceil(self.horizon / self.hold)
        if self.levels ** (blocks * self.actuated) > 4096:
            count = self.levels ** (blocks * self.actuated)
            raise ParamError(f"task {task!r}: parameter 'hold' = {self.hold} leaves {count} "
                             "reference sequences (> 4096); raise 'hold' or lower 'levels'")
        if self.observe == "posvel" and self.dof > 4:
            raise ParamError(f"task {task!r}: parameter 'observe' = 'posvel' with dof = {self.dof} gives a "
                             f"{2 * self.dof}-dimensional state, over the 8 the reference's quadrature allows; "
                             "observe 'pos'")
        d = len(self.state_labels)
        check_whole(task, "grid", self.grid, 2, 9)
        check_whole(task, "grid_axes", self.grid_axes, 1, min(2, d))
        if self.warp is not None:
            if self.warp not in WARPS or d < WARPS[self.warp].min_dim:
                fits = sorted(n for n, w in WARPS.items() if d >= w.min_dim)
                raise ParamError(f"task {task!r}: parameter 'warp' = {self.warp!r} must be one of {fits} for a "
                                 f"{d}-dimensional state")
            if self.pixels:
                raise ParamError(f"task {task!r}: parameter 'warp' = {self.warp!r} with pixels: a rendered frame "
                                 "shows the true pose, so a warp would change nothing; drop one of them")

    @property
    def masses(self) -> np.ndarray:
        return 1.0 + 0.5 * np.arange(self.dof)

    @property
    def gears(self) -> np.ndarray:
        return 1.0 + 0.5 * np.arange(self.actuated)

    @property
    def state_labels(self) -> list[str]:
        pos = [f"q{i}.pos" for i in range(self.dof)]
        return pos if self.observe == "pos" else pos + [f"q{i}.vel" for i in range(self.dof)]


def mjcf(p: LinearParams, *, name: str) -> str:
    """The task's MJCF, with its ``empbench:*`` channel block."""
    bodies = []
    for i, m in enumerate(p.masses):
        x = 0.0 if i == 0 else 1.0
        bodies.append(
            f'<body name="m{i}" pos="{x} 0 0">'
            f'<joint name="q{i}" type="slide" axis="1 0 0" stiffness="{p.stiffness!r}" damping="{p.damping!r}"/>'
            f'<inertial pos="0 0 0" mass="{float(m)!r}" diaginertia="1e-3 1e-3 1e-3"/>'
            f'<geom type="sphere" size="0.3" rgba="{0.2 + 0.1 * (i % 5):.1f} 0.3 0.85 1" mass="0"/>')
    chain = "".join(bodies) + "</body>" * p.dof
    motors = "".join(f'<motor name="u{j}" joint="q{j}" gear="{float(g)!r}" ctrllimited="false"/>'
                     for j, g in enumerate(p.gears))
    d = len(p.state_labels)
    axes = p.grid_axes  # flat truth: a few states along the first coordinate(s) suffice
    grid_shape = [p.grid] * axes + [1] * (d - axes)
    grid_low = [-0.5] * axes + [0.0] * (d - axes)
    grid_high = [0.5] * axes + [0.0] * (d - axes)
    k, nu = p.horizon, p.actuated

    def nums(v) -> str:
        return " ".join(repr(float(x)) for x in v)

    custom = {
        "control_dt": [TIMESTEP * N_SUB], "horizon": [k], "action_low": [-1.0] * nu, "action_high": [1.0] * nu,
        "noise_std": [p.noise_std], "power": [p.power], "state_scale": [1.0] * d, "state_wrap": [0] * d,
        "grid_low": grid_low, "grid_high": grid_high, "grid_shape": grid_shape,
        "reset_low": [-1.0] * d, "reset_high": [1.0] * d, "start": [0.0] * d, "episode_steps": [200],
        "alphabet_levels": [p.levels], "alphabet_hold": [p.hold],
        "frames": [2 if p.pixels else 1],
    }
    fields = "".join(f'<numeric name="empbench:{k_}" data="{nums(v)}"/>' for k_, v in custom.items())
    fields += (f'<text name="empbench:state" data="{" ".join(p.state_labels)}"/>'
               '<text name="empbench:grid_mask" data="none"/><text name="empbench:truth" data="gaussian"/>')
    span = 1.0 + p.dof
    camera = (f'<camera name="side" mode="fixed" pos="{span / 2:.2f} -8 0" xyaxes="1 0 0 0 0 1" '
              f'projection="orthographic" fovy="{span + 3:.1f}"/>')
    if p.pixels:
        fields += '<text name="empbench:camera" data="side"/>'
    if p.warp is not None:
        fields += f'<text name="empbench:observation_warp" data="{p.warp}"/>'
    return (f'<mujoco model="empbench_{name.replace("/", "_")}">'
            f'<option timestep="{TIMESTEP}" integrator="Euler" gravity="0 0 -9.81"/>'
            '<visual><quality shadowsize="0" offsamples="0"/><global offwidth="64" offheight="64"/>'
            '<headlight ambient="0.8 0.8 0.8" diffuse="0.2 0.2 0.2" specular="0 0 0"/></visual>'
            '<default><geom contype="0" conaffinity="0"/></default>'
            f'<worldbody>{camera}{chain}</worldbody><actuator>{motors}</actuator>'
            f'<custom>{fields}</custom></mujoco>')


def step_matrices(p: LinearParams) -> tuple[np.ndarray, np.ndarray]:
    """One control step (N_SUB physics steps, action held) of the full state s = (q, v): s' = Phi s + Gamma u."""
    n, h = p.dof, TIMESTEP
    chain = np.tril(np.ones((n, n)))  # absolute position of body i = sum of joints 0..i
    mass = chain.T @ np.diag(p.masses) @ chain
    stiff, damp = p.stiffness * np.eye(n), p.damping * np.eye(n)
    gear = np.zeros((n, p.actuated))
    gear[np.arange(p.actuated), np.arange(p.actuated)] = p.gears
    solve = np.linalg.inv(mass + h * damp)
    acc_q, acc_v, acc_u = -solve @ stiff, -solve @ damp, solve @ gear  # a = acc_q q + acc_v v + acc_u u
    eye = np.eye(n)
    phi = np.block([[eye + h * h * acc_q, h * (eye + h * acc_v)], [h * acc_q, eye + h * acc_v]])
    gamma = np.vstack([h * h * acc_u, h * acc_u])
    phi_c, gamma_c = np.eye(2 * n), np.zeros((2 * n, p.actuated))
    for _ in range(N_SUB):
        phi_c, gamma_c = phi @ phi_c, phi @ gamma_c + gamma
    return phi_c, gamma_c


def k_step_matrix(p: LinearParams) -> np.ndarray:
    """G_obs (d, k*nu): the declared (scale 1) final state's response to the flattened action sequence."""
    phi, gamma = step_matrices(p)
    cols, power = [], np.eye(len(phi))
    for _ in range(p.horizon):  # a_k first, then a_{k-1} ... (reversed below)
        cols.append(power @ gamma)
        power = phi @ power
    full = np.hstack(cols[::-1])  # column block t multiplies a_t: Phi^(k-1-t) Gamma
    rows = np.arange(p.dof) if p.observe == "pos" else np.arange(2 * p.dof)
    return full[rows]
