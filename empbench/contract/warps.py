"""Invertible warps of the state: what a scene may declare its learned estimators observe instead of the state.

A scene declares ``<text name="empbench:observation_warp" data="NAME"/>``. The channel (its noise, power and
truth) stays defined on the declared state; only what an estimator *without* simulator access observes changes
(see :mod:`empbench.contract.observed`). Each warp acts on the scaled state ``u = raw / state_scale`` and the
observation is ``state_scale * w(u)``, so an unwarped scene and the identity agree. Every warp is a bijection of R^d
with an exact inverse:

* ``asinh``: ``w(u) = asinh(4 u) / 4`` per component: slope 1 at 0, compressed tails (slope 0.24 at |u| = 1);
* ``half-cube``: ``w(u) = u |u|^(1/2)`` per component (as in Czyz et al. 2023, "Beyond normal"): flat at 0, so
  nearby states near the origin look closer than they are;
* ``spiral``: the first two components rotated by the angle ``|u|^2`` (radians; the full vector's norm, which the
  rotation keeps, so the inverse rotates back by the same angle); needs a state of at least 2 components.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from empbench.base.errors import EmpbenchError

ASINH_GAIN = 4.0
SPIRAL_SPEED = 1.0  # radians per unit squared norm of the scaled state


class WarpError(EmpbenchError, ValueError):
    """An unknown warp name, or a warp the state cannot take; the message names it and the choices."""


def _asinh(u: np.ndarray) -> np.ndarray:
    return np.arcsinh(ASINH_GAIN * u) / ASINH_GAIN


def _asinh_inverse(y: np.ndarray) -> np.ndarray:
    return np.sinh(ASINH_GAIN * y) / ASINH_GAIN


def _half_cube(u: np.ndarray) -> np.ndarray:
    return u * np.sqrt(np.abs(u))


def _half_cube_inverse(y: np.ndarray) -> np.ndarray:
    return np.sign(y) * np.abs(y) ** (2.0 / 3.0)


def _rotate(u: np.ndarray, sign: float) -> np.ndarray:
    angle = sign * SPIRAL_SPEED * np.sum(u**2, axis=-1)
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(u, dtype=np.float64, copy=True)
    out[..., 0] = c * u[..., 0] - s * u[..., 1]
    out[..., 1] = s * u[..., 0] + c * u[..., 1]
    return out


def _spiral(u: np.ndarray) -> np.ndarray:
    return _rotate(u, 1.0)


def _spiral_inverse(y: np.ndarray) -> np.ndarray:
    return _rotate(y, -1.0)


@dataclasses.dataclass(frozen=True)
class Warp:
    """One named warp of the scaled state, with its exact inverse; ``min_dim`` components at least."""

    name: str
    forward: Callable[[np.ndarray], np.ndarray]
    inverse: Callable[[np.ndarray], np.ndarray]
    min_dim: int = 1
    meaning: str = ""


WARPS: dict[str, Warp] = {w.name: w for w in (
    Warp("asinh", _asinh, _asinh_inverse, meaning="asinh(4u)/4 per component (compressed tails)"),
    Warp("half-cube", _half_cube, _half_cube_inverse, meaning="u|u|^(1/2) per component (flat at 0)"),
    Warp("spiral", _spiral, _spiral_inverse, min_dim=2,
         meaning="first two components rotated by |u|^2 radians"),
)}


def warp_named(name: str, *, state_dim: int | None = None, field: str = "empbench:observation_warp") -> Warp:
    """The warp called ``name``; an unknown name, or a state too small for it, is refused naming ``field``."""
    if name not in WARPS:
        raise WarpError(f"{field} = {name!r} is not a warp; choose one of {sorted(WARPS)}")
    warp = WARPS[name]
    if state_dim is not None and state_dim < warp.min_dim:
        raise WarpError(f"{field} = {name!r} needs a state of at least {warp.min_dim} components; this one has "
                        f"{state_dim}")
    return warp


def problems_with(name: str, *, state_dim: int, wrapped: bool) -> list[str]:
    """What is wrong with declaring warp ``name`` on a state (for the channel block's one error); [] if nothing."""
    try:
        warp_named(name, state_dim=state_dim)
    except WarpError as exc:
        return [str(exc)]
    if wrapped:
        return [f"empbench:observation_warp = {name!r} cannot warp a state with angle components (empbench:"
                "state_wrap): a warp of R^d is not a bijection of the circle; drop the warp or the wrap"]
    return []
