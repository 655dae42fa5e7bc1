"""The Estimator protocol: what every estimator plugin, built-in or third-party, implements.

Life cycle, driven by :mod:`empbench.running.runner`::

    est = factory(scene, preset=..., seed=..., device=...)
    est.fit(context)                # collect experience / train; may be a no-op
    values = est.evaluate(batch)    # (n,) empowerment in nats, one per state in the batch

``evaluate`` gets a :class:`StateBatch`. A ``"pixels"`` estimator receives rendered observations and may not
read the states (the batch refuses); a ``"state"`` estimator receives raw states, or on a scene that declares an
``empbench:observation_warp`` and without ``needs_simulator`` their warped observation
(:mod:`empbench.contract.observed`: it is then built on the observed view, and sees only observations). Estimators with
``needs_simulator`` may use ``context.scene`` / ``batch.scene`` for exact rollouts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, Self, runtime_checkable

import numpy as np

from empbench.contract.presets import PresetInfo
from empbench.contract.scene import Grid, Scene

OBSERVATIONS = ("state", "pixels")


class ObservationNotGranted(PermissionError):
    """An estimator read an observation it did not declare (e.g. a pixel estimator reading states)."""


@dataclasses.dataclass
class StateBatch:
    """States to evaluate. ``states`` are raw (n, d); ``pixels`` are (n, H, W, C) uint8 observations.

    Build one with :meth:`from_states` or :meth:`from_pixels`; reading the observation it was not built with
    raises :class:`ObservationNotGranted`."""

    scene: Scene
    observation: str
    _states: np.ndarray | None = None
    _pixels: np.ndarray | None = None

    @classmethod
    def from_states(cls, scene: Scene, states: Any) -> Self:
        """A batch of raw states for ``observation="state"`` estimators, as ``scene`` shows them
        (``scene.observe``: a float64 copy, warped on the observed view of a scene that declares a warp; build
        the batch on the scene the estimator was given, :meth:`EstimatorInfo.scene_for`)."""
        return cls(scene, "state", _states=scene.observe(states))

    @classmethod
    def from_pixels(cls, scene: Scene, pixels: Any) -> Self:
        """A batch of rendered observations (n, H, W, C), for ``observation="pixels"`` estimators."""
        return cls(scene, "pixels", _pixels=np.ascontiguousarray(pixels))

    @property
    def states(self) -> np.ndarray:
        if self._states is None:
            raise ObservationNotGranted(
                "this estimator declared observation='pixels' and may not read states; declare 'state' instead")
        return self._states

    @property
    def pixels(self) -> np.ndarray:
        if self._pixels is None:
            raise ObservationNotGranted("this estimator declared observation='state'; no pixels were rendered")
        return self._pixels

    def __len__(self) -> int:
        arr = self._states if self._states is not None else self._pixels
        return 0 if arr is None else len(arr)


class Recorder(Protocol):
    """Where estimators stream training curves (implemented by :mod:`empbench.viewing.recording`)."""

    def log_scalars(self, step: int, values: dict[str, float], *, prefix: str = "train") -> None: ...

    def log_image(self, path: str, image: np.ndarray) -> None: ...


class NullRecorder:
    """A recorder that drops everything (library use without a run folder)."""

    def log_scalars(self, step: int, values: dict[str, float], *, prefix: str = "train") -> None:
        pass

    def log_image(self, path: str, image: np.ndarray) -> None:
        pass


@dataclasses.dataclass
class FitContext:
    """What ``fit`` gets: the scene, a seeded generator, where to write checkpoints and where to log.

    Estimators report the environment transitions they consume with :meth:`count_transitions`, so the
    leaderboard can compare sample cost across methods.
    """

    scene: Scene
    seed: int
    device: str = "cpu"
    work_dir: Path | None = None
    recorder: Recorder = dataclasses.field(default_factory=NullRecorder)
    progress: bool = True
    # CPU threads the fit may use (``empbench run --threads``); None leaves it to the estimator (its preset). A
    # speed setting, never a knob on the estimate: a seed fixes the result at a given thread count, and where an
    # estimator's result also does not depend on the count, its docs say so
    threads: int | None = None
    # where fitted encoders come from (empbench.running.encoders.EncoderService; the runner passes its own, which
    # records what it fitted or loaded into the run's cost block); None: a service on the user's cache
    encoders: EncoderSource | None = None
    transitions: int = 0
    extras: dict[str, Any] = dataclasses.field(default_factory=dict)
    # what an estimator and the encoders it fits in the same run share (a collected data set: see
    # empbench.sim.collect.collect_shared), and the data sources already counted in ``transitions``
    shared: dict[str, Any] = dataclasses.field(default_factory=dict)
    counted_sources: set[str] = dataclasses.field(default_factory=set)

    @property
    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def count_transitions(self, n: int, *, source: str | None = None) -> None:
        """Add ``n`` environment transitions; a named ``source`` (a data set's key) is counted once however often
        the estimate's parts use it."""
        if source is not None:
            if source in self.counted_sources:
                return
            self.counted_sources.add(source)
        self.transitions += int(n)


@runtime_checkable
class Estimator(Protocol):
    """An empowerment estimator. Values are in nats and must be finite and >= 0.

    Two members are optional, and the runner looks for exactly these names:

    * ``report``: a dict of named numbers copied into metrics.json (:func:`report_of`); its ``eval_transitions``
      is added to the run's transition count;
    * ``landscape(grid, *, progress)``: see :class:`ScoresItself`.
    """

    def fit(self, context: FitContext) -> None: ...

    def evaluate(self, batch: StateBatch) -> np.ndarray: ...


class EncoderSource(Protocol):
    """Where an estimator gets a fitted encoder (:mod:`empbench.contract.encoder`) by name and settings, on its fit's
    scene (``empbench.running.encoders.EncoderService``)."""

    def get(self, name: str, context: FitContext, *, settings: Mapping[str, Any] | None = None,
            observation: str | None = None, seed: int | None = None) -> Any: ...


@dataclasses.dataclass
class GridLandscape:
    """A whole grid's landscape as an estimator that scores itself returns it: ``value``, certified ``lower`` and
    ``upper`` bounds (flat over the grid, nats), the alphabet it enumerated and what it cost."""

    value: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    levels: int
    sequences: int
    transitions: int
    seconds: float
    cached: bool = False


@runtime_checkable
class ScoresItself(Protocol):
    """An estimator that computes its whole grid landscape itself (the reference does, from its cache). The runner
    then calls ``landscape`` instead of ``evaluate``."""

    def landscape(self, grid: Grid, *, progress: bool = False) -> GridLandscape: ...


#: Capabilities an estimator may declare at registration. ``"reference"``: it is the truth landscapes are scored
#: against (:class:`ReferenceProvider`); the runner finds it by this capability, never by name.
CAPABILITIES = ("reference",)


@dataclasses.dataclass(frozen=True)
class CostEstimate:
    """What a reference landscape will cost before it is computed: ``states`` x the measured ``per_state`` seconds
    (``cached``: it is on disk, and costs nothing)."""

    states: int
    sequences: int  # action sequences per state
    per_state: float
    cached: bool

    @property
    def seconds(self) -> float:
        return 0.0 if self.cached else self.states * self.per_state


@runtime_checkable
class ReferenceProvider(ScoresItself, Protocol):
    """The ``"reference"`` capability: a certified landscape of the scene's alphabet channel (``levels`` per
    actuator), what it will cost, and a report of how much it moves with one more level."""

    levels: int

    def cost_estimate(self, grid: Grid) -> CostEstimate: ...

    def refinement_report(self, *, progress: bool = False) -> str: ...


def report_of(estimator: Any) -> dict[str, Any]:
    """A copy of an estimator's optional ``report`` (empty without one)."""
    return dict(getattr(estimator, "report", None) or {})


@dataclasses.dataclass(frozen=True)
class EstimatorInfo:
    """A registered estimator: how to build it and what it declares (its presets with their metadata, the channel it
    estimates, its capabilities, and whether it takes a shared encoder)."""

    name: str
    factory: Callable[..., Estimator]
    observation: str
    needs_simulator: bool
    preset_info: tuple[PresetInfo, ...]
    default_preset: str
    description: str
    plugin: str = "?"
    capabilities: tuple[str, ...] = ()
    takes_encoder: bool = False  # the factory accepts ``encoder=NAME`` (``empbench run --encoder``)

    def __post_init__(self) -> None:  # preset names alone (a factory checked before it is registered) are accepted
        from empbench.contract.presets import preset_infos

        object.__setattr__(self, "preset_info", preset_infos(self.preset_info, channel="own"))

    @property
    def presets(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.preset_info)

    def preset(self, name: str | None = None) -> PresetInfo:
        """The named preset's metadata (the default's when None); an unknown one raises with suggestions."""
        return next(p for p in self.preset_info if p.name == self.resolve_preset(name))

    def channel(self, preset: str | None = None) -> str:
        """The channel the preset estimates (:data:`empbench.contract.presets.CHANNELS`)."""
        return str(self.preset(preset).channel)

    def resolve_preset(self, preset: str | None) -> str:
        """The preset to use (the default when None); an unknown one raises with suggestions."""
        from empbench.base.errors import UnknownNameError

        preset = preset or self.default_preset
        if preset not in self.presets:
            raise UnknownNameError(f"preset of estimator {self.name!r}", preset, self.presets)
        return preset

    def scene_for(self, scene: Scene) -> Scene:
        """The scene this estimator is given: the observed view when the scene declares an
        ``empbench:observation_warp`` and the estimator observes the state without the simulator
        (:func:`empbench.contract.observed.scene_seen_by`), else ``scene`` itself."""
        from empbench.contract.observed import scene_seen_by

        return scene_seen_by(scene, observation=self.observation, needs_simulator=self.needs_simulator)

    def build(self, scene: Scene, *, preset: str | None = None, seed: int = 0, device: str = "cpu",
              encoder: str | None = None, encoder_settings: Mapping[str, Any] | None = None) -> Estimator:
        """The estimator on ``scene`` (its observed view), with ``encoder`` (its defaults updated with
        ``encoder_settings``) in place of its preset's where given."""
        options: dict[str, Any] = {}
        if encoder is not None:
            if not self.takes_encoder:
                from empbench.base.errors import EmpbenchError

                raise EmpbenchError(f"estimator {self.name!r} takes no encoder (it reads the {self.observation} "
                                    "directly); drop --encoder, or pick an estimator that takes one "
                                    "(`empbench estimators --all`)")
            options["encoder"] = encoder
            if encoder_settings:
                options["encoder_settings"] = dict(encoder_settings)
        return self.factory(self.scene_for(scene), preset=self.resolve_preset(preset), seed=seed, device=device,
                            **options)


def preset_named(presets: Mapping[str, Any], name: str, estimator: str, **overrides: Any) -> Any:
    """``presets[name]`` with optional field overrides (a dataclass); an unknown name raises with suggestions."""
    from empbench.base.errors import UnknownNameError

    if name not in presets:
        raise UnknownNameError(f"preset of estimator {estimator!r}", name, presets)
    return dataclasses.replace(presets[name], **overrides) if overrides else presets[name]


