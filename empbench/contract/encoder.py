"""The encoder contract: a representation of observations that estimators share, fitted once and cached.

An encoder is registered through the ``register_encoders`` hook with a ``fit`` function, a ``load`` function and its
default settings::

    register("pca", fit=fit_pca, load=load_pca, observation="pixels", settings={"d_z": 64, ...},
             description="...")

    fit(scene, settings, seed, context) -> Encoder    # settings: the defaults updated with what the caller asked for
    load(scene, arrays, meta) -> Encoder                # from what Encoder.state() returned

An :class:`Encoder` maps a batch of observations (uint8 frames (n, H, W, C), or raw states (n, d)) to codes (n, d_z)
float32. :mod:`empbench.running.encoders` fits it, or loads it from the cache, keyed by the scene's content, the
encoder's name and format, its settings and the seed, with provenance beside it, so a second estimator on the same
scene and seed skips the fit. An estimator asks for one through :attr:`empbench.contract.estimator.FitContext.encoders`.

Optional members an estimator may look for (each documented by the encoder that has it): ``metric`` (the squared
length in observation units of a unit step in code space, where the encoder fixes one) and ``affine_map()``
(``(W, bias, pool)`` such that codes = pooled pixel sums @ W - bias, for an encoder linear in pooled pixels).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from empbench.contract.estimator import OBSERVATIONS


@runtime_checkable
class Encoder(Protocol):
    """A fitted, frozen map from observations to codes (see module docstring)."""

    code_dim: int

    def encode(self, observations: np.ndarray) -> np.ndarray: ...

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]: ...


@dataclasses.dataclass(frozen=True)
class EncoderInfo:
    """A registered encoder: how to fit and load it, what it observes, its default settings."""

    name: str
    fit: Callable[..., Encoder]
    load: Callable[..., Encoder]
    observation: str
    settings: Mapping[str, Any]
    description: str = ""
    format: str = "1"  # bump when what ``fit`` computes changes: it is part of the cache key
    plugin: str = "?"

    def __post_init__(self) -> None:
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"encoder {self.name!r}: observation must be one of {OBSERVATIONS}, got "
                             f"{self.observation!r}")

    def resolve(self, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The defaults updated with ``settings``; an unknown setting is refused, naming the known ones."""
        from empbench.base.errors import EmpbenchError

        out = dict(self.settings)
        unknown = sorted(set(settings or {}) - set(out))
        if unknown:
            raise EmpbenchError(f"encoder {self.name!r} has no setting {', '.join(map(repr, unknown))}; its settings "
                                f"are {', '.join(sorted(out))}")
        out.update(settings or {})
        return out
