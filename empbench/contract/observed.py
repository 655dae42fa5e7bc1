"""What an estimator without the simulator observes of a scene's state: the one place a declared warp is applied.

A scene may declare ``empbench:observation_warp`` (see :mod:`empbench.contract.warps`). The channel stays on the
declared state: its noise, power, grid, truth and the estimators that roll the simulator out (``needs_simulator=True``:
analytic, reference) are untouched. An estimator that observes the state but not the simulator (``observation="state"``,
``needs_simulator=False``) is built on :class:`ObservedScene` instead, a view of the same physics in the warped
coordinates ``y = state_scale * w(raw / state_scale)``: every state it draws (``sample_reset``), rolls out (``rollout``,
and so every transition it collects), writes or reads is an observation, and every
:class:`~empbench.contract.estimator.StateBatch` built on the view holds observations. No plugin needs code for it:
:func:`scene_seen_by` decides, and :meth:`empbench.contract.estimator.EstimatorInfo.build` and the runner call it. Pixel
estimators render the true pose, so a warp does not concern them.
"""

from __future__ import annotations

import hashlib
from functools import cached_property
from typing import Any

import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.scene import Grid, Scene
from empbench.contract.spec import Box
from empbench.contract.warps import Warp, warp_named


class ObservedScene(Scene):
    """A scene seen through its declared warp (see module docstring). ``declared`` is the scene itself, in the
    declared coordinates."""

    warp: Warp
    declared: Scene

    @classmethod
    def of(cls, scene: Scene) -> ObservedScene:
        """The view of ``scene`` through its declared ``empbench:observation_warp``."""
        if scene.spec.observation_warp is None:
            raise EmpbenchError(f"{scene.name}: declares no empbench:observation_warp, so there is nothing to view")
        view = cls(scene.model, scene.spec, name=scene.name, xml=scene.xml, source=scene.source)
        view.channel_fields = scene.channel_fields
        view.faults = scene.faults  # one physics, one count: rollouts through any view reach the run's summary
        view.declared = scene
        return view

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        assert self.spec.observation_warp is not None  # ObservedScene.of checks it
        self.warp = warp_named(self.spec.observation_warp, state_dim=self.state_dim)

    # the chart: declared state <-> observation
    def observe(self, raw: np.ndarray) -> np.ndarray:
        scale = self.spec.state_scale
        return scale * self.warp.forward(np.asarray(raw, dtype=np.float64) / scale)

    def unobserve(self, observed: np.ndarray) -> np.ndarray:
        """The declared state of an observation (the warp's exact inverse)."""
        scale = self.spec.state_scale
        return scale * self.warp.inverse(np.asarray(observed, dtype=np.float64) / scale)

    # everything that writes or reads a state goes through these two, so rollouts, rendering and contacts agree
    def physics_states(self, raw: np.ndarray) -> np.ndarray:
        return super().physics_states(self.unobserve(np.atleast_2d(raw)))

    def states_from_physics(self, physics: np.ndarray) -> np.ndarray:
        return self.observe(super().states_from_physics(physics))

    def sample_reset(self, rng: np.random.Generator, n: int = 1, box: Box | None = None) -> np.ndarray:
        """The declared scene's reset draws (the same ones, from the same generator), observed. A box of its own
        would be a box in the warped coordinates, which the declared scene cannot draw from: refused."""
        if box is not None:
            raise EmpbenchError(f"{self.name}: collection from a reset box of its own is not supported for a warped "
                                "observation; leave the estimator's reset_low / reset_high unset")
        return self.observe(self.declared.sample_reset(rng, n))

    def grid(self, shape: tuple[int, ...] | None = None) -> Grid:
        raise EmpbenchError(f"{self.name}: the landscape grid is declared in state coordinates, not in the warped "
                            "observation; evaluate through StateBatch.from_states(view, raw_states)")

    def with_channel(self, **overrides: Any) -> Scene:
        return scene_seen_by(self.declared.with_channel(**overrides), observation="state", needs_simulator=False)

    @cached_property
    def content_hash(self) -> str:
        return hashlib.sha256(f"{self.declared.content_hash} observed".encode()).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"ObservedScene({self.name!r}, warp={self.warp.name!r}, k={self.horizon}, d={self.state_dim})"


def scene_seen_by(scene: Scene, *, observation: str, needs_simulator: bool) -> Scene:
    """The scene an estimator with this ``observation`` and ``needs_simulator`` is given: the observed view for a
    state estimator without the simulator on a scene that declares a warp, else the scene itself."""
    if scene.spec.observation_warp is None or needs_simulator or observation != "state":
        return scene
    if isinstance(scene, ObservedScene):
        return scene
    return ObservedScene.of(scene)
