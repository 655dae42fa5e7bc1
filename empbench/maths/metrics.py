"""The shared scoreboard: scale-free comparisons of an estimated landscape with the reference one.

Latent units are arbitrary, so the headline metrics are invariant to an affine change of the estimate:
Spearman rank correlation, Pearson after an affine fit, normalised RMSE after that fit, the argmax location
error and the IoU of the top-10% regions. ``mean_signed_error`` (nats) is reported too, meaningful only where
the estimator's units are nats of the same channel. All metrics are computed over the grid's mask.
Metrics are ordinary plugins: this module registers the built-ins through ``register_metrics``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from empbench.contract.hookspecs import hookimpl
from empbench.contract.scene import Grid


@dataclasses.dataclass(frozen=True)
class MetricInputs:
    """What a metric sees: estimate and reference over the masked grid states (flat), the states themselves
    (raw and normalised), and the grid."""

    estimate: np.ndarray
    reference: np.ndarray
    states: np.ndarray
    normalised_states: np.ndarray
    grid: Grid
    wrap: np.ndarray  # per component: 1 where the normalised coordinate is periodic on [-1, 1)

    @classmethod
    def from_landscapes(cls, estimate: np.ndarray, reference: np.ndarray, grid: Grid, scene) -> MetricInputs:
        mask = grid.mask.ravel()
        points = grid.points[mask]
        return cls(np.asarray(estimate, dtype=np.float64).ravel()[mask],
                   np.asarray(reference, dtype=np.float64).ravel()[mask], points, scene.normalise(points), grid,
                   scene.spec.state_wrap)


def affine_fit(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The least-squares affine map of the estimate onto the reference, applied to the estimate."""
    design = np.stack([estimate, np.ones_like(estimate)], axis=1)
    coef, *_ = np.linalg.lstsq(design, reference, rcond=None)
    return design @ coef


def _constant(x: np.ndarray) -> bool:
    return bool(np.ptp(x) <= 1e-12 * max(1.0, float(np.abs(x).max(initial=0.0))))


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``x`` with ties given their average rank (as ``scipy.stats.rankdata``, which a run need
    not import: scipy.stats takes ~2 s to import)."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    first = np.r_[True, xs[1:] != xs[:-1]]
    starts = np.flatnonzero(first)
    ends = np.r_[starts[1:], len(x)]
    ranks = np.empty(len(x))
    ranks[order] = ((starts + ends + 1) / 2.0)[np.cumsum(first) - 1]
    return ranks


def tie_within(values: np.ndarray, tolerance: float) -> np.ndarray:
    """Group labels that keep the order of ``values``: sorted neighbours closer than ``tolerance`` share a label
    (ranks of the labels are ranks with those values tied). Not a scored metric: the resolution benchmark ties
    reference values within the solver's tolerance with it."""
    x = np.asarray(values, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    labels = np.empty(len(x))
    labels[order] = np.r_[0, np.cumsum(np.diff(x[order]) > tolerance)] if len(x) else []
    return labels


def resolved_concordance(estimate: np.ndarray, reference: np.ndarray, resolution: float) -> tuple[float, int]:
    """Somers' D on the pairs the reference resolves: over the pairs of states whose reference values differ by more
    than ``resolution``, (pairs the estimate orders the same way - pairs it orders the other way) / pairs, a pair the
    estimate ties counting as neither (1 for the same order, -1 for the reversed one, 0 for a flat estimate); and
    the number of such pairs. Not a scored metric: a diagnostic of the benchmarks."""
    e, r = np.asarray(estimate, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    i, j = np.triu_indices(len(r), k=1)
    d_ref = r[i] - r[j]
    keep = np.abs(d_ref) > resolution
    sign = np.sign(d_ref[keep]) * np.sign(e[i][keep] - e[j][keep])
    pairs = int(keep.sum())
    agree, disagree = int(np.count_nonzero(sign > 0)), int(np.count_nonzero(sign < 0))
    return (agree - disagree) / max(1, pairs), pairs


def roughness(values: np.ndarray, shape: tuple[int, ...]) -> float:
    """Grid-scale wiggles of a landscape: mean |second difference| along every grid axis of length > 2, over the
    landscape's range (scale-free; a smooth landscape scores near 0). Not a scored metric: a diagnostic, printed by
    the ablation and ceiling benchmarks beside the reference's own value."""
    v = np.asarray(values, dtype=np.float64).reshape(shape)
    diffs = [np.abs(np.diff(v, n=2, axis=ax)).ravel() for ax in range(v.ndim) if v.shape[ax] > 2]
    span = float(np.nanmax(v) - np.nanmin(v))
    return float(np.nanmean(np.concatenate(diffs)) / span) if diffs and span > 0 else 0.0


def rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two finite, non-constant arrays (ties get their average rank)."""
    return float(np.corrcoef(average_ranks(a), average_ranks(b))[0, 1])


def spearman(m: MetricInputs) -> float:
    if _constant(m.estimate) or _constant(m.reference):
        return 0.0
    if not (np.all(np.isfinite(m.estimate)) and np.all(np.isfinite(m.reference))):
        return float("nan")
    return rank_correlation(m.estimate, m.reference)


def pearson(m: MetricInputs) -> float:
    """Pearson correlation with the reference; an affine fit of the estimate leaves it unchanged."""
    if _constant(m.estimate) or _constant(m.reference):
        return 0.0
    return float(np.corrcoef(m.estimate, m.reference)[0, 1])


def nrmse_affine(m: MetricInputs) -> float:
    """RMSE of the affinely fitted estimate, divided by the reference's range (0 is perfect)."""
    span = float(np.ptp(m.reference)) or 1.0
    return float(np.sqrt(np.mean((affine_fit(m.estimate, m.reference) - m.reference) ** 2)) / span)


def _periodic_distance(a: np.ndarray, b: np.ndarray, wrap: np.ndarray) -> np.ndarray:
    diff = np.abs(a - b)
    diff = np.where(wrap.astype(bool), np.minimum(diff, 2.0 - diff), diff)
    return np.sqrt(np.sum(diff**2, axis=-1))


def argmax_error(m: MetricInputs) -> dict[str, float]:
    """Distance between the estimate's and the reference's argmax states: Euclidean in the normalised state
    (angles periodic), and per component in raw units."""
    i, j = int(np.argmax(m.estimate)), int(np.argmax(m.reference))
    out = {"argmax_error": float(_periodic_distance(m.normalised_states[i], m.normalised_states[j], m.wrap))}
    raw_diff = np.abs(m.states[i] - m.states[j])
    for c, label in enumerate(m.grid.labels):
        if m.wrap[c]:
            raw_diff[c] = min(raw_diff[c], 2 * np.pi - raw_diff[c])
        out[f"argmax_error_{label}"] = float(raw_diff[c])
    return out


def top10_iou(m: MetricInputs) -> float:
    """Intersection over union of the top-10% states of the estimate and of the reference."""
    n = max(1, int(round(0.1 * len(m.estimate))))
    top_e = set(np.argsort(-m.estimate, kind="stable")[:n].tolist())
    top_r = set(np.argsort(-m.reference, kind="stable")[:n].tolist())
    return len(top_e & top_r) / len(top_e | top_r)


def mean_signed_error(m: MetricInputs) -> float:
    """Mean of estimate - reference in nats (meaningful only where the estimate is in nats of this channel)."""
    return float(np.mean(m.estimate - m.reference))


BUILTIN: dict[str, tuple[Callable[[MetricInputs], float | dict[str, float]], str, bool | None]] = {
    "spearman": (spearman, "Spearman rank correlation with the reference", True),
    "pearson": (pearson, "Pearson correlation (affine-invariant)", True),
    "nrmse_affine": (nrmse_affine, "RMSE after an affine fit / reference range", False),
    "argmax_error": (argmax_error, "argmax distance (normalised state units; per component raw)", False),
    "top10_iou": (top10_iou, "IoU of the top-10% regions", True),
    "mean_signed_error": (mean_signed_error, "mean estimate - reference (nats)", None),
}


@hookimpl
def register_metrics(register: Callable[..., None]) -> None:
    for name, (fn, description, higher) in BUILTIN.items():
        register(name, fn, description=description, higher_is_better=higher)


def score(estimate: np.ndarray, reference: np.ndarray, grid: Grid, scene,
          metrics: dict[str, Callable[[MetricInputs], float | dict[str, float]]] | None = None) -> dict[str, float]:
    """All registered metrics (or the given ones) of an estimated landscape against the reference."""
    if metrics is None:
        from empbench.contract.registry import get_plugins

        metrics = {name: info.fn for name, info in get_plugins().metrics.items()}
    inputs = MetricInputs.from_landscapes(estimate, reference, grid, scene)
    out: dict[str, float] = {}
    for name, fn in metrics.items():
        value = fn(inputs)
        if isinstance(value, dict):
            out.update({k: float(v) for k, v in value.items()})
        else:
            out[name] = float(value)
    return out


def region_means(values: np.ndarray, grid: Grid, scene) -> dict[str, float]:
    """Mean of a landscape inside each region the scene declares (masked states excluded)."""
    mask = grid.mask.ravel()
    flat = np.asarray(values).ravel()
    out = {}
    for name, box in scene.spec.regions.items():
        inside = box.contains(grid.points) & mask
        if inside.any():
            out[name] = float(flat[inside].mean())
    return out
