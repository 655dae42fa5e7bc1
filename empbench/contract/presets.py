"""What a preset declares about itself: its tier, a one-line purpose, its measured fit cost and the channel it
estimates.

An estimator registers its presets as :class:`PresetInfo` values (a plain name is read as an ``experimental`` preset
with no stated purpose, so third-party plugins that register names keep working). ``empbench estimators`` lists the
``recommended`` presets, and ``--all`` every tier; a run of a ``smoke-test`` preset says so in its output and its
metrics.json.

The channel (:data:`CHANNELS`): ``"gaussian"`` (the scene's Gaussian channel with power P, in nats), ``"alphabet"``
(the capacity of the scene's discrete action alphabet with its Gaussian noise, the reference's channel) or ``"own"``
(a channel or bound of the estimator's own, comparable by rank only). A preset that names none has its estimator's.
Absolute errors are computed only against a truth of the same channel.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from empbench.contract.spec import TRUTH_KINDS

TIERS = ("recommended", "experimental", "smoke-test")
CHANNELS = (*TRUTH_KINDS, "own")


@dataclasses.dataclass(frozen=True)
class PresetInfo:
    """One registered preset of an estimator (see module docstring)."""

    name: str
    tier: str = "experimental"
    purpose: str = ""
    fit_cost: str = ""  # measured, with where: "450 s, 1 thread, AMD EPYC (pendulum)"; "" for none to speak of
    channel: str | None = None  # one of CHANNELS; None: the estimator's

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a preset name must be a non-empty string, got {self.name!r}")
        if self.tier not in TIERS:
            raise ValueError(f"preset {self.name!r}: tier must be one of {TIERS}, got {self.tier!r}")
        if self.channel is not None and self.channel not in CHANNELS:
            raise ValueError(f"preset {self.name!r}: channel must be one of {CHANNELS}, got {self.channel!r}")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def preset_infos(presets: Iterable[str | PresetInfo] | Mapping[str, Any], *, channel: str) -> tuple[PresetInfo, ...]:
    """Registered presets as :class:`PresetInfo`, each with its channel (the estimator's ``channel`` where it names
    none); a plain name becomes an experimental preset. Names must be unique."""
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
    items = list(presets.values() if isinstance(presets, Mapping) else presets)
    out = tuple(dataclasses.replace(p, channel=p.channel or channel) if isinstance(p, PresetInfo)
                else PresetInfo(str(p), channel=channel) for p in items)
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        raise ValueError(f"preset names must be unique, got {names}")
    return out
