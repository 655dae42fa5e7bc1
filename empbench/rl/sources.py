"""Where the intrinsic reward's empowerment values come from: the estimator itself, or a cached landscape of it.

Both sources answer ``values(states=..., pixels=...) -> (n,) nats`` for a batch of reached states, and declare
what they need in :attr:`needs` (``"state"`` or ``"pixels"``):

* :class:`DirectSource` calls the estimator plugin's ``evaluate`` on every batch (a pixel estimator gets the
  rendered observation, a state estimator the raw state), exactly as ``empbench run`` does on the grid.
* :class:`LookupSource` evaluates the estimator once on a fine grid of states (through
  :func:`empbench.running.runner.evaluate_grid`, so a pixel estimator still sees only rendered frames there, or through
  the reference's own cached ``landscape``), then answers by multilinear interpolation. Angles are wrapped into
  the grid; other components outside the grid are clamped to its edge (the value at the nearest edge cell);
  masked cells (e.g. inside walls) take the value of the nearest unmasked cell. This is the mode to use for
  estimators too slow per step (the reference, or the analytic estimator at ~1,000 states/s); results record
  it as ``reward_source = "lookup"``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.estimator import EstimatorInfo, ScoresItself, StateBatch
from empbench.contract.scene import Grid, Scene
from empbench.running.runner import check_output, evaluate_grid

REWARD_SOURCES = ("lookup", "direct")
DEFAULT_REFINE = 3  # the lookup grid has (n - 1) * refine + 1 cells along each varying axis of the declared grid


def lookup_grid(scene: Scene, refine: int = DEFAULT_REFINE) -> Grid:
    """The declared landscape box at ``refine`` times its resolution (endpoints kept)."""
    if not isinstance(refine, int) or refine < 1:
        raise EmpbenchError(f"--lookup-refine must be a whole number >= 1, got {refine!r}")
    shape = tuple((n - 1) * refine + 1 if n > 1 else 1 for n in scene.spec.grid_shape)
    return scene.grid(shape)


def landscape_on(estimator: Any, info: EstimatorInfo, scene: Scene, grid: Grid, *,
                 progress: bool = False) -> tuple[np.ndarray, dict[str, float]]:
    """The estimator's values over ``grid`` (flat, NaN where masked) and timing figures.

    An estimator with a ``landscape(grid)`` method (the reference) is asked for it, so its disk cache is used;
    every other estimator goes through :func:`empbench.running.runner.evaluate_grid`.
    """
    if isinstance(estimator, ScoresItself):
        t0 = time.perf_counter()
        land = estimator.landscape(grid, progress=progress)
        seconds = time.perf_counter() - t0
        return np.asarray(land.value, dtype=np.float64), {"eval_seconds": seconds,
                                                          "cached": float(bool(getattr(land, "cached", False)))}
    return evaluate_grid(estimator, info, scene, grid, progress=progress)


def _fill_masked(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Replace invalid cells by the value of the nearest valid cell (Euclidean, in grid cells)."""
    if valid.all():
        return values
    if not valid.any():
        raise EmpbenchError("the lookup landscape has no valid cell; check the env's grid mask")
    from scipy.ndimage import distance_transform_edt

    _, idx = distance_transform_edt(~valid, return_distances=True, return_indices=True)
    return values[tuple(idx)]


class DirectSource:
    """Empowerment from the estimator at every call (see module docstring)."""

    kind = "direct"

    def __init__(self, estimator: Any, info: EstimatorInfo, scene: Scene) -> None:
        self.estimator = estimator
        self.info = info
        self.scene = scene
        self.seen = info.scene_for(scene)  # what the estimator observes of a state (empbench.contract.observed)
        self.needs = info.observation
        self.calls = 0
        self.states_evaluated = 0
        self.seconds = 0.0

    def values(self, *, states: np.ndarray | None = None, pixels: np.ndarray | None = None) -> np.ndarray:
        """(n,) empowerment in nats at the given raw states (state estimators) or observations (pixel ones)."""
        if self.needs == "pixels":
            if pixels is None:
                raise ValueError(f"estimator {self.info.name!r} sees pixels; pass pixels=")
            batch = StateBatch.from_pixels(self.scene, np.asarray(pixels))
        else:
            if states is None:
                raise ValueError(f"estimator {self.info.name!r} sees states; pass states=")
            batch = StateBatch.from_states(self.seen, np.array(states, dtype=np.float64))
        t0 = time.perf_counter()
        out = check_output(self.estimator.evaluate(batch), len(batch), self.info.name)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        self.states_evaluated += len(batch)
        return out

    def describe(self) -> dict[str, Any]:
        """What this source is, for metrics.json."""
        return {"reward_source": self.kind, "estimator_sees": self.needs}


@dataclasses.dataclass
class LookupSource:
    """Multilinear interpolation in a landscape evaluated once on a fine grid (see module docstring)."""

    scene: Scene
    grid: Grid
    table: np.ndarray  # grid.shape, masked cells filled from their nearest valid neighbour
    raw: np.ndarray  # grid.shape, NaN where masked (what the estimator returned)
    build_seconds: float = 0.0
    estimator_sees: str = "state"
    kind: str = "lookup"
    needs: str = "state"
    calls: int = 0
    states_evaluated: int = 0
    seconds: float = 0.0

    @classmethod
    def build(cls, estimator: Any, info: EstimatorInfo, scene: Scene, *, refine: int = DEFAULT_REFINE,
              grid: Grid | None = None, progress: bool = False) -> LookupSource:
        """Evaluate ``estimator`` on the lookup grid (``refine`` x the declared resolution, or ``grid``)."""
        grid = grid if grid is not None else lookup_grid(scene, refine)
        t0 = time.perf_counter()
        flat, _ = landscape_on(estimator, info, scene, grid, progress=progress)
        seconds = time.perf_counter() - t0
        raw = flat.reshape(grid.shape)
        valid = grid.mask & np.isfinite(raw)
        return cls(scene, grid, _fill_masked(raw, valid), np.where(valid, raw, np.nan), seconds, info.observation)

    def values(self, *, states: np.ndarray | None = None, pixels: np.ndarray | None = None) -> np.ndarray:
        """(n,) interpolated empowerment in nats at raw states (n, d)."""
        if states is None:
            raise ValueError("the lookup source interpolates over states; pass states=")
        t0 = time.perf_counter()
        s = self.scene.wrap(np.atleast_2d(np.asarray(states, dtype=np.float64)))
        out = _interpolate(self.grid.axes, self.table, s)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        self.states_evaluated += len(s)
        return out

    def describe(self) -> dict[str, Any]:
        """What this source is, for metrics.json."""
        return {"reward_source": self.kind, "estimator_sees": self.estimator_sees,
                "lookup_grid": list(self.grid.shape), "lookup_build_seconds": self.build_seconds,
                "lookup_value_range": [float(np.nanmin(self.raw)), float(np.nanmax(self.raw))]}


def _interpolate(axes: tuple[np.ndarray, ...], table: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Multilinear interpolation of ``table`` over ``axes`` at ``points`` (n, d), clamped to the grid box."""
    n, d = points.shape
    lo_idx = np.zeros((n, d), dtype=int)
    frac = np.zeros((n, d))
    for j, ax in enumerate(axes):
        if len(ax) == 1:
            continue
        x = np.clip(points[:, j], ax[0], ax[-1])
        i = np.clip(np.searchsorted(ax, x, side="right") - 1, 0, len(ax) - 2)
        lo_idx[:, j] = i
        frac[:, j] = (x - ax[i]) / (ax[i + 1] - ax[i])
    out = np.zeros(n)
    varying = [j for j, ax in enumerate(axes) if len(ax) > 1]
    for corner in range(2 ** len(varying)):
        idx = lo_idx.copy()
        weight = np.ones(n)
        for b, j in enumerate(varying):
            up = (corner >> b) & 1
            idx[:, j] += up
            weight *= frac[:, j] if up else 1.0 - frac[:, j]
        out += weight * table[tuple(idx.T)]
    return out


def landscape_max(source: DirectSource | LookupSource, estimator: Any, info: EstimatorInfo, scene: Scene, *,
                  refine: int = DEFAULT_REFINE, progress: bool = False) -> float:
    """E_max (nats): the maximum of the estimator's landscape over the scene's lookup grid (``refine``).

    A :class:`LookupSource` already holds that landscape; for a :class:`DirectSource` the estimator is evaluated
    on the same grid once (the reference answers from its cache). Interpolation never exceeds the lookup table's
    maximum, so ``E - E_max <= 0`` at every state on the lookup source; the direct source can exceed it slightly
    between grid points.
    """
    if isinstance(source, LookupSource):
        values = source.raw
    else:
        values, _ = landscape_on(estimator, info, scene, lookup_grid(scene, refine), progress=progress)
    values = np.asarray(values, dtype=np.float64)
    if not np.isfinite(values).any():
        raise EmpbenchError(f"estimator {info.name!r} returned no finite empowerment on the lookup grid, so the "
                            "penalty form has no E_max; check the estimator (or use --intrinsic raw)")
    return float(np.nanmax(np.where(np.isfinite(values), values, np.nan)))


def make_source(kind: str, estimator: Any, info: EstimatorInfo, scene: Scene, *, refine: int = DEFAULT_REFINE,
                progress: bool = False) -> DirectSource | LookupSource:
    """The reward source named ``kind`` ("lookup" or "direct") for a built (and fitted) estimator."""
    if kind == "direct":
        return DirectSource(estimator, info, scene)
    if kind == "lookup":
        return LookupSource.build(estimator, info, scene, refine=refine, progress=progress)
    raise EmpbenchError(f"--reward-source must be one of {', '.join(REWARD_SOURCES)}, got {kind!r}")
