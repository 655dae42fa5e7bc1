"""The suite's tasks: a ladder of scenes with known empowerment, each named ``suite/<family>-<variant>``.

Families (see each module for the physics):

* ``linear`` — chains of 1-8 point masses with springs and dampers, horizons 1-20; truth: Gaussian-channel
  water-filling on the exact k-step matrix (closed form, flat). Tests absolute accuracy in nats.
* ``warped`` — linear tasks whose learned state estimators observe an invertible warp of the state (asinh,
  half-cube, spiral; ``empbench:observation_warp``, applied in :mod:`empbench.contract.observed`); the truth is the
  linear one (the channel is defined on the declared state, whatever an estimator sees).
* ``pixels`` — linear tasks observed through rendered frames (two stacked 64 x 64 frames); the truth is the
  linear one (the channel is defined on the state, whatever an estimator sees).
* ``alphabet`` — one mass on a spring, the reference's own channel (a discrete alphabet); truth: Blahut-Arimoto
  in numpy on the closed-form means with quadrature divergences (flat). The reference's certified bounds must
  contain it.
* ``pendulum`` — the pendulum at k = 5, 10, 20; truth: the certified reference (a landscape).
* ``acrobot`` — two links, only the elbow actuated, at k = 5 and 10 (a 4-dimensional state); truth: the
  certified reference (a landscape over both angles at rest).
* ``gap`` — a ball and a wall with one gap of several widths (the tunnel effect as a dose-response); truth: the
  certified reference (a landscape).
* ``contact`` — a box with dry friction pushed along a rail against a wall (stick-slip, a hard contact); truth:
  the certified reference (a landscape).

A :class:`Task` carries everything the suite and the table need: its MJCF, which channel its truth belongs to
(``gaussian`` with power P, or ``alphabet``), where that truth comes from, and for flat tasks the truth itself.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import functools
from collections.abc import Callable

import numpy as np

from empbench.base.errors import EmpbenchError, UnknownNameError
from empbench.suite import linear, nonlinear, truth
from empbench.suite.linear import LinearParams

PREFIX = "suite/"
FAMILIES = ("linear", "warped", "pixels", "alphabet", "pendulum", "acrobot", "gap", "contact")


@dataclasses.dataclass(frozen=True)
class Task:
    """One suite task. ``truth_value`` (nats) is set for flat tasks, None where the truth is the reference's
    landscape; ``truth_bounds`` brackets it where it is not a closed form."""

    name: str
    family: str
    mjcf: Callable[[], str]
    truth_kind: str  # "gaussian" or "alphabet"
    truth_source: str
    flat: bool
    state_dim: int
    horizon: int
    actuators: int
    truth_value: Callable[[], float] | None = None
    truth_bounds: Callable[[], tuple[float, float]] | None = None
    linear: LinearParams | None = None

    @property
    def variant(self) -> str:
        return self.name[len(PREFIX) + len(self.family) + 1:]

    @property
    def slug(self) -> str:
        return self.name.replace("/", "-")


def _linear_task(family: str, variant: str, p: LinearParams) -> Task:
    name = f"{PREFIX}{family}-{variant}"
    p.validate(name)
    d = len(p.state_labels)
    if family == "alphabet":
        return Task(name, family, functools.partial(linear.mjcf, p, name=name), "alphabet",
                    "Blahut-Arimoto in numpy on the closed-form means (quadrature divergences)", True, d, p.horizon,
                    p.actuated, truth_value=functools.partial(_alphabet_truth_mid, p),
                    truth_bounds=functools.partial(alphabet_truth, p), linear=p)
    source = "closed form: water-filling on the numpy k-step matrix"
    if p.warp is not None:
        source += f" (learned state estimators observe the {p.warp} warp of the state)"
    return Task(name, family, functools.partial(linear.mjcf, p, name=name), "gaussian", source, True, d, p.horizon,
                p.actuated, truth_value=functools.partial(linear_truth, p), linear=p)


def linear_truth(p: LinearParams) -> float:
    """The closed-form capacity (nats) of a linear task's Gaussian channel."""
    return truth.waterfill_capacity(linear.k_step_matrix(p), p.power, p.noise_std)


def alphabet_means(p: LinearParams) -> np.ndarray:
    """The declared state after each sequence of the task's alphabet, from zero state (closed form)."""
    k, nu, levels = p.horizon, p.actuated, p.levels
    import itertools

    per_step = list(itertools.product(*([np.linspace(-1.0, 1.0, levels)] * nu)))
    n_blocks = -(-k // p.hold)
    blocks = np.array(list(itertools.product(per_step, repeat=n_blocks))).reshape(-1, n_blocks, nu)
    seqs = blocks[:, np.arange(k) // p.hold, :].reshape(len(blocks), k * nu)
    return seqs @ linear.k_step_matrix(p).T


@functools.cache
def alphabet_truth(p: LinearParams) -> tuple[float, float]:
    """(lower, upper) of the alphabet channel's capacity (nats), Blahut-Arimoto on the closed-form means."""
    return truth.alphabet_capacity(alphabet_means(p), p.noise_std)


def _alphabet_truth_mid(p: LinearParams) -> float:
    lo, hi = alphabet_truth(p)
    return 0.5 * (lo + hi)


def _pendulum_task(horizon: int, levels: int, hold: int) -> Task:
    from empbench.sim.scenes import builtin_xml_path

    name = f"{PREFIX}pendulum-k{horizon}"
    nonlinear.pendulum_mjcf("<custom></custom>", horizon=horizon, levels=levels, hold=hold)  # validates now

    def build() -> str:
        return nonlinear.pendulum_mjcf(builtin_xml_path("pendulum").read_text(), horizon=horizon, levels=levels,
                                       hold=hold)

    return Task(name, "pendulum", build, "alphabet",
                f"reference: {levels} levels, hold {hold} ({levels ** -(-horizon // hold)} sequences), KT bounds",
                False, 2, horizon, 1)


def _gap_task(gap: float) -> Task:
    name = f"{PREFIX}gap-w{gap:g}".replace(".", "p")
    nonlinear.gap_mjcf(gap, name=name)  # validates now
    return Task(name, "gap", functools.partial(nonlinear.gap_mjcf, gap, name=name), "alphabet",
                "reference: 2 levels (1024 sequences), KT bounds", False, 2, 5, 2)


def _acrobot_task(horizon: int, levels: int, hold: int) -> Task:
    name = f"{PREFIX}acrobot-k{horizon}"
    build = functools.partial(nonlinear.acrobot_mjcf, name=name, horizon=horizon, levels=levels, hold=hold)
    build()  # validates now
    count = levels ** -(-horizon // hold)
    return Task(name, "acrobot", build, "alphabet",
                f"reference: {levels} levels, hold {hold} ({count} sequences), KT bounds", False, 4, horizon, 1)


def _contact_task(variant: str, friction: float) -> Task:
    name = f"{PREFIX}contact-{variant}"
    build = functools.partial(nonlinear.contact_mjcf, name=name, friction=friction)
    build()  # validates now
    return Task(name, "contact", build, "alphabet", "reference: 3 levels (243 sequences), KT bounds", False, 2, 5,
                1)


def _ladder() -> list[Task]:
    L = LinearParams
    tasks = [
        # capacity climbs from ~0.1 to ~15 nats with DOF, horizon, actuators and noise
        _linear_task("linear", "1dof-k1", L(1, 1, 1, 2.0, 0.5, 0.1, 1 / 3)),
        _linear_task("linear", "1dof-k5", L(1, 1, 5, 2.0, 0.5, 0.05, 5 / 3)),
        _linear_task("linear", "1dof-k20", L(1, 1, 20, 2.0, 0.5, 0.05, 20 / 3, hold=4)),
        _linear_task("linear", "2dof-k1", L(2, 2, 1, 4.0, 0.2, 0.01, 2 / 3)),
        _linear_task("linear", "2dof-k5", L(2, 1, 5, 4.0, 0.2, 0.02, 5 / 3)),
        _linear_task("linear", "2dof-k10", L(2, 2, 10, 4.0, 0.2, 0.02, 20 / 3, hold=5)),
        _linear_task("linear", "4dof-k5", L(4, 2, 5, 3.0, 0.3, 0.01, 10 / 3, observe="pos", hold=2)),
        _linear_task("linear", "4dof-k20", L(4, 4, 20, 3.0, 0.3, 0.01, 80 / 3, observe="pos", hold=10)),
        _linear_task("linear", "8dof-k5", L(8, 4, 5, 5.0, 0.1, 0.005, 20 / 3, observe="pos", hold=5)),
        _linear_task("linear", "8dof-k20", L(8, 8, 20, 5.0, 0.1, 0.001, 160 / 3, observe="pos", hold=20)),
        _linear_task("linear", "8dof-k20-undamped", L(8, 8, 20, 5.0, 0.0, 0.001, 160 / 3, observe="pos",
                                                           hold=20)),
        # the same channels as linear-1dof-k5 and linear-2dof-k5, observed through warps of the state
        _linear_task("warped", "1dof-k5-asinh", L(1, 1, 5, 2.0, 0.5, 0.05, 5 / 3, warp="asinh", grid=5,
                                                   grid_axes=2)),
        _linear_task("warped", "1dof-k5-halfcube", L(1, 1, 5, 2.0, 0.5, 0.05, 5 / 3, warp="half-cube", grid=5,
                                                      grid_axes=2)),
        _linear_task("warped", "1dof-k5-spiral", L(1, 1, 5, 2.0, 0.5, 0.05, 5 / 3, warp="spiral", grid=5,
                                                    grid_axes=2)),
        _linear_task("warped", "2dof-k5-spiral", L(2, 1, 5, 4.0, 0.2, 0.02, 5 / 3, warp="spiral", grid=5,
                                                    grid_axes=2)),
        _linear_task("pixels", "1dof-k5", L(1, 1, 5, 2.0, 0.5, 0.05, 5 / 3, pixels=True)),
        _linear_task("pixels", "2dof-k5", L(2, 1, 5, 4.0, 0.2, 0.02, 5 / 3, pixels=True)),
        _linear_task("alphabet", "1dof-k1", L(1, 1, 1, 2.0, 0.5, 0.05, 1 / 3, levels=3)),
        _linear_task("alphabet", "1dof-k3", L(1, 1, 3, 2.0, 0.5, 0.02, 1.0)),
        _linear_task("alphabet", "1dof-k4", L(1, 1, 4, 2.0, 0.5, 0.05, 4 / 3)),
        _pendulum_task(5, 3, 1),
        _pendulum_task(10, 2, 2),
        _pendulum_task(20, 2, 4),
        _acrobot_task(5, 3, 1),
        _acrobot_task(10, 3, 2),
    ]
    tasks += [_gap_task(w) for w in (2.5, 3.0, 4.0, 6.0)]
    tasks += [_contact_task("wall", 1.0), _contact_task("wall-frictionless", 0.0)]
    return tasks


@functools.cache
def all_tasks() -> dict[str, Task]:
    """Every suite task by name, in ladder order."""
    return {t.name: t for t in _ladder()}


def task(name: str) -> Task:
    tasks = all_tasks()
    if name not in tasks:
        raise UnknownNameError("suite task", name, tasks)
    return tasks[name]


def select(pattern: str | None) -> list[Task]:
    """The tasks whose names match a shell glob (``suite/linear-*``; ``linear-*`` works too); all for None."""
    tasks = list(all_tasks().values())
    if not pattern:
        return tasks
    pats = [p.strip() for p in pattern.split(",") if p.strip()]
    pats = [p if p.startswith(PREFIX) else PREFIX + p for p in pats]
    out = [t for t in tasks if any(fnmatch.fnmatchcase(t.name, p) for p in pats)]
    if not out:
        raise EmpbenchError(f"--tasks {pattern!r} matches no suite task; see `empbench suite --list`")
    return out
