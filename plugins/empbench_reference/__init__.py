"""The ``reference`` estimator: empowerment of a discrete action alphabet, computed from the simulator.

For each state: take every k-step sequence over ``levels`` evenly spaced values per action dimension, roll
each out exactly in MuJoCo (a prefix tree: level by level, forking each prefix's MuJoCo state, in threaded
``mujoco.rollout`` calls over many states; see :mod:`empbench_reference.rollouts`), take the normalised final states as
the means
of a Gaussian mixture with the scene's declared noise std, and optimise the input distribution twice on the
Kolchinsky–Tracey pairwise-distance bounds: a Blahut–Arimoto-style iteration for the upper bound (KL distances)
and a mirror ascent of the lower bound itself (Bhattacharyya distances). The landscape value is the mutual
information I(q) at the upper bound's q, integrated over the Gaussian noise by Gauss–Hermite quadrature (a lower
bound on the capacity up to quadrature error) and clipped into the certified bracket (so raised to the lower bound
where that is higher), with the certified lower and upper bounds on the capacity reported beside it.
Where both bounds reach ln M the alphabet, not the channel, is the limit
(:func:`empbench.maths.channel.bracket_summary` says so). Deterministic (no seed); grid landscapes are cached on disk.

Angles are not wrapped when distances between end points are measured (all end points of one start lie within
far less than 2*pi of each other), so a hanging pendulum's futures that straddle +-pi are not torn apart.
"""

from __future__ import annotations

from collections.abc import Callable

import empbench
from empbench.contract.presets import PresetInfo
from empbench_reference.compute import ReferenceEstimator, default_levels, reference_landscape

PRESETS = (
    PresetInfo("default", "recommended", "the truth every run is scored against: the scene's declared alphabet",
               "seconds per scene from a cold cache, then read back"),
    PresetInfo("coarse", "experimental", "2 levels per actuator: a quick, coarser reference"),
    PresetInfo("fine", "experimental", "one level more than the scene declares: how far the alphabet limits it"),
)


def _factory(scene, *, preset: str, seed: int, device: str) -> ReferenceEstimator:
    return ReferenceEstimator(scene, preset=preset, seed=seed)


@empbench.hookimpl
def register_estimators(register: Callable[..., None]) -> None:
    register("reference", _factory, observation="state", needs_simulator=True, presets=PRESETS, channel="alphabet",
             capabilities=("reference",),
             description="exact: Blahut-Arimoto on a discrete action alphabet rolled out in MuJoCo (certified bounds)")


__all__ = ["ReferenceEstimator", "default_levels", "reference_landscape", "register_estimators"]
