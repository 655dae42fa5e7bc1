"""``reachable``: log of the number of distinct noise-sized cells that random k-step action sequences reach.

From each state, roll ``sequences`` random k-step action sequences (uniform in the declared action bounds; one
set drawn from the seed at construction and shared by every state, so a state's value never depends on its
batch) out exactly in MuJoCo, take the final states in the scene's scaled coordinates (raw / state_scale,
angles not wrapped: all end points of one start lie well within one turn), cut that space into cubic cells of
side ``cell * noise_std`` and count the distinct cells hit. The value is ``log(count)`` in nats, averaged over
``shifts`` lattices offset by random fractions of a cell (fewer aliasing jumps). A count of distinguishable
outcomes is a crude proxy for channel capacity: it needs no optimisation and no learning, and its level depends
on the number of sequences and the cell size, so judge it by the scale-free metrics.

An example third-party plugin: it is registered only through the ``empbench`` entry-point group of its own
distribution, ``empbench-reachable`` (see ``pyproject.toml``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

import empbench
from empbench.contract.estimator import FitContext, StateBatch
from empbench.contract.scene import Scene

__version__ = "0.1.0"


@dataclasses.dataclass(frozen=True)
class Preset:
    """How many random sequences per state, the cell side in units of the channel's noise std, lattice shifts."""

    sequences: int = 256
    cell: float = 1.0
    shifts: int = 4


PRESETS: dict[str, Preset] = {"default": Preset(), "fast": Preset(sequences=64)}
CHUNK_ROLLOUTS = 8192  # rollouts per mujoco.rollout call


class ReachableEstimator:
    """Random-shooting count of reachable cells (see module docstring)."""

    def __init__(self, scene: Scene, *, preset: str = "default", seed: int = 0) -> None:
        self.scene = scene
        self.preset = PRESETS[preset]
        rng = np.random.default_rng(seed)
        spec = scene.spec
        self.actions = rng.uniform(spec.action_low, spec.action_high,
                                   size=(self.preset.sequences, scene.horizon, scene.nu))
        self.offsets = rng.uniform(0.0, 1.0, size=(self.preset.shifts, scene.state_dim))
        self.cell = self.preset.cell * spec.noise_std
        self.report: dict[str, float] = {"sequences": float(self.preset.sequences), "cell": self.cell}

    def fit(self, context: FitContext) -> None:
        """Nothing to learn: every value comes from exact rollouts at evaluation time."""

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        """(n,) log of the mean number of distinct cells reached, nats."""
        states = np.asarray(batch.states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.scene.state_dim:
            raise ValueError(f"reachable: batch.states must have shape (n, {self.scene.state_dim}) for scene "
                             f"{self.scene.name!r}, got {states.shape}")
        m = self.preset.sequences
        per_chunk = max(1, CHUNK_ROLLOUTS // m)
        out = np.empty(len(states))
        for lo in range(0, len(states), per_chunk):
            block = states[lo: lo + per_chunk]
            finals = self.scene.rollout(np.repeat(block, m, axis=0), np.tile(self.actions, (len(block), 1, 1)))
            finals = self.scene.scaled(finals).reshape(len(block), m, -1)
            for i, ends in enumerate(finals):
                counts = [len(np.unique(np.floor(ends / self.cell + o).astype(np.int64), axis=0))
                          for o in self.offsets]
                out[lo + i] = np.mean(np.log(counts))
        transitions = len(states) * m * self.scene.horizon
        self.report["eval_transitions"] = self.report.get("eval_transitions", 0.0) + transitions
        return out


def _factory(scene: Scene, *, preset: str, seed: int, device: str) -> ReachableEstimator:
    return ReachableEstimator(scene, preset=preset, seed=seed)


@empbench.hookimpl
def register_estimators(register: Callable[..., None]) -> None:
    """Register the ``reachable`` estimator (state observation, reads the simulator)."""
    register("reachable", _factory, observation="state", needs_simulator=True, presets=tuple(PRESETS),
             default_preset="default",
             description="log #distinct noise-sized cells reached by random k-step sequences (random shooting)")


__all__ = ["PRESETS", "Preset", "ReachableEstimator", "register_estimators"]
