"""The shared scoreboard: scale-free comparisons of an estimated landscape with the reference one.

Latent units are arbitrary, so the headline metrics are invariant to an affine change of the estimate:
Spearman rank correlation, Pearson after an affine fit, normalised RMSE after that fit, the argmax location
error and the IoU of the top-10% regions. ``mean_signed_error`` (nats) and ``inside_bracket`` (the fraction of
states whose estimate lies inside the reference's certified bracket) are reported too. All metrics are computed over
the grid's mask. Metrics are ordinary plugins: this module registers the built-ins through ``register_metrics``.

**Undefined, in one place.** Every metric declares what it needs (:class:`Needs`) and :func:`undefined_reason` is the
one judge of it, used by runs, the leaderboards, the suite, the pytest plugin and the figures. A metric is undefined
(recorded as ``null``, with its reason under ``metrics["undefined"]``, never as 0) where:

* a landscape it needs to vary is constant: its range over the scored states is below :data:`RESOLUTION` nats;
* the states it picks are tied at the top: more states lie within :data:`RESOLUTION` of the maximum than it picks
  (1 for the argmax, the top 10% for the IoU), so the state order, not the values, would pick them;
* it is an absolute error (``absolute``) and the estimate is of another channel than the truth (``gaussian`` with
  power P, ``alphabet``, or an estimator's ``own``): absolute errors compare only within one channel, ranks against
  either;
* it reads the truth's certified bracket (``bracket``) and none is known (the reference of a run computes one, a
  closed-form truth has none).

:data:`RESOLUTION` is one tolerance in nats. Empowerment is a capacity: a ratio of the signal's spread to the channel's
noise, unchanged when both are scaled, so a tolerance in nats is already relative to the channel's noise scale and one
value serves every channel. At 1e-3 nats it is far above what the solvers leave (the reference stops Blahut-Arimoto
near 1e-7 nats and merges end points at about 1e-6) and far below the range of any landscape the benchmark scores
(0.06 nats at the least). An estimate that is 0 everywhere, or constant in this sense where the truth is not, is
*collapsed* (:func:`collapsed`): the tables flag it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from empbench.contract.hookspecs import hookimpl
from empbench.contract.needs import RESOLUTION, Needs
from empbench.contract.scene import Grid

TOP_FRACTION = 0.1  # the top10_iou region: this fraction of the scored states
UNDEFINED = "undefined"  # the key of a metrics block that maps each undefined metric to its reason
OTHER_CHANNEL = "another channel"  # how the reason of an absolute error across channels begins
NO_BRACKET = "no certified bracket of the truth is known"


def top_count(states: int) -> int:
    """The number of states in a landscape's top-10% region (at least 1)."""
    return max(1, int(round(TOP_FRACTION * states)))


def one_state(states: int) -> int:
    return 1


def constant(values: np.ndarray) -> bool:
    """Whether a landscape is constant: its finite values span less than :data:`RESOLUTION` nats."""
    finite = np.asarray(values, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    return bool(finite.size == 0 or np.ptp(finite) < RESOLUTION)


def collapsed(estimate: np.ndarray, truth: np.ndarray | None = None) -> bool:
    """Whether an estimate has collapsed: 0 everywhere (within :data:`RESOLUTION`), or the same value everywhere
    (:func:`constant`) where the truth varies or is not known. A constant estimate of a flat truth is right."""
    finite = np.asarray(estimate, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if finite.size and float(np.max(np.abs(finite))) < RESOLUTION:
        return True
    return constant(finite) and (truth is None or not constant(truth))


def tied_at_top(values: np.ndarray) -> int:
    """The number of states within :data:`RESOLUTION` of a landscape's maximum."""
    finite = np.asarray(values, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    return int(np.count_nonzero(finite >= finite.max() - RESOLUTION)) if finite.size else 0


def undefined_reason(needs: Needs, *, estimate: np.ndarray | None = None, truth: np.ndarray | None = None,
                     estimate_channel: str | None = None, truth_channel: str | None = None,
                     bracketed: bool | None = None) -> str | None:
    """Why a metric with these needs is undefined here, or None where it is defined. A landscape that is not known
    (None) is not judged, nor is a bracket (``bracketed``: whether the truth's certified bracket is known; None: not
    said); channels are compared as given (two unknown channels are the caller's own comparison)."""
    if needs.absolute and estimate_channel != truth_channel:
        return (f"{OTHER_CHANNEL}: estimate of {channel_words(estimate_channel)}, "
                f"truth of {channel_words(truth_channel)}")
    if needs.bracket and bracketed is False:
        return NO_BRACKET
    for what, values, needed in (("truth", truth, needs.varying_truth),
                                 ("estimate", estimate, needs.varying_estimate)):  # the truth's hold for every row
        if values is None:
            continue
        if needed and constant(values):
            finite = np.asarray(values, dtype=np.float64)
            finite = finite[np.isfinite(finite)]
            span = float(np.ptp(finite)) if finite.size else 0.0
            return f"the {what} is constant (range {span:.2g} nats < {RESOLUTION:g})"
        if needs.top is not None:
            picks, tied = needs.top(int(np.isfinite(np.asarray(values, dtype=np.float64)).sum())), tied_at_top(values)
            if tied > picks:
                return (f"{tied} states of the {what} tie at the top (within {RESOLUTION:g} nats of its maximum), "
                        f"more than the {picks} it picks")
    return None


def channel_words(channel: str | None) -> str:
    """A channel as the reasons name it."""
    if channel is None:
        return "a channel not recorded"
    return "the estimator's own channel" if channel == "own" else f"the {channel} channel"


def across_channels(reason: str | None) -> bool:
    """Whether an undefined reason is an absolute error across channels (tables show it as ``other channel``)."""
    return bool(reason) and str(reason).startswith(OTHER_CHANNEL)


@dataclasses.dataclass(frozen=True)
class MetricInputs:
    """What a metric sees: estimate and reference over the masked grid states (flat), the states themselves
    (raw and normalised), the grid, the channels of the estimate and of the truth (None: not said), and the
    reference's certified bounds on the same states (None: not known)."""

    estimate: np.ndarray
    reference: np.ndarray
    states: np.ndarray
    normalised_states: np.ndarray
    grid: Grid
    wrap: np.ndarray  # per component: 1 where the normalised coordinate is periodic on [-1, 1)
    estimate_channel: str | None = None
    truth_channel: str | None = None
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    @classmethod
    def from_landscapes(cls, estimate: np.ndarray, reference: np.ndarray, grid: Grid, scene, *,
                        estimate_channel: str | None = None, truth_channel: str | None = None,
                        bracket: tuple[np.ndarray, np.ndarray] | None = None) -> MetricInputs:
        mask = grid.mask.ravel()
        points = grid.points[mask]

        def scored(values: np.ndarray) -> np.ndarray:
            return np.asarray(values, dtype=np.float64).ravel()[mask]
        lower, upper = (scored(bracket[0]), scored(bracket[1])) if bracket is not None else (None, None)
        return cls(scored(estimate), scored(reference), points, scene.normalise(points), grid, scene.spec.state_wrap,
                   estimate_channel, truth_channel, lower, upper)

    def undefined(self, needs: Needs) -> str | None:
        """Why a metric with ``needs`` is undefined on these inputs (None: it is defined)."""
        return undefined_reason(needs, estimate=self.estimate, truth=self.reference,
                                estimate_channel=self.estimate_channel, truth_channel=self.truth_channel,
                                bracketed=self.lower is not None and self.upper is not None)


def affine_fit(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The least-squares affine map of the estimate onto the reference, applied to the estimate."""
    design = np.stack([estimate, np.ones_like(estimate)], axis=1)
    coef, *_ = np.linalg.lstsq(design, reference, rcond=None)
    return design @ coef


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
    """Spearman's rank correlation with the reference (the caller has checked that both landscapes vary)."""
    if not (np.all(np.isfinite(m.estimate)) and np.all(np.isfinite(m.reference))):
        return float("nan")
    return rank_correlation(m.estimate, m.reference)


def pearson(m: MetricInputs) -> float:
    """Pearson correlation with the reference; an affine fit of the estimate leaves it unchanged."""
    return float(np.corrcoef(m.estimate, m.reference)[0, 1])


def nrmse_affine(m: MetricInputs) -> float:
    """RMSE of the affinely fitted estimate, divided by the reference's range (0 is perfect)."""
    span = float(np.ptp(m.reference))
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
    return top_overlap(m.estimate, m.reference)


def top_overlap(estimate: np.ndarray, truth: np.ndarray) -> float:
    """IoU of the top-10% states (:func:`top_count`) of two landscapes over the same states."""
    n = top_count(len(estimate))
    top_e = set(np.argsort(-np.asarray(estimate), kind="stable")[:n].tolist())
    top_r = set(np.argsort(-np.asarray(truth), kind="stable")[:n].tolist())
    return len(top_e & top_r) / len(top_e | top_r)


def mean_signed_error(m: MetricInputs) -> float:
    """Mean of estimate - reference in nats (meaningful only where the estimate is in nats of this channel)."""
    return float(np.mean(m.estimate - m.reference))


def fraction_inside(estimate: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """The fraction of states whose estimate lies inside the certified bracket [lower, upper] (bounds included)."""
    e = np.asarray(estimate, dtype=np.float64)
    return float(np.mean((e >= np.asarray(lower, dtype=np.float64)) & (e <= np.asarray(upper, dtype=np.float64))))


def inside_bracket(m: MetricInputs) -> float:
    """The fraction of states whose estimate lies inside the reference's certified bracket (the caller has checked
    that the bracket is known and that the estimate is of the reference's channel)."""
    assert m.lower is not None and m.upper is not None
    return fraction_inside(m.estimate, m.lower, m.upper)


MetricFn = Callable[[MetricInputs], float | dict[str, float]]
RANKS = Needs()  # scale-free comparisons: both landscapes must vary; any channel
BRACKET = Needs(varying_estimate=False, varying_truth=False, absolute=True, bracket=True)  # within the channel
BUILTIN: dict[str, tuple[MetricFn, str, bool | None, Needs]] = {
    "spearman": (spearman, "Spearman rank correlation with the reference", True, RANKS),
    "pearson": (pearson, "Pearson correlation (affine-invariant)", True, RANKS),
    "nrmse_affine": (nrmse_affine, "RMSE after an affine fit / reference range", False,
                     Needs(varying_estimate=False, absolute=True)),
    "argmax_error": (argmax_error, "argmax distance (normalised state units; per component raw)", False,
                     Needs(top=one_state)),
    "top10_iou": (top10_iou, "IoU of the top-10% regions", True, Needs(top=top_count)),
    "mean_signed_error": (mean_signed_error, "mean estimate - reference (nats)", None,
                          Needs(varying_estimate=False, varying_truth=False, absolute=True)),
    "inside_bracket": (inside_bracket, "fraction of states whose estimate lies inside the reference's certified "
                       "bracket [lower, upper]", True, BRACKET),
}


@hookimpl
def register_metrics(register: Callable[..., None]) -> None:
    for name, (fn, description, higher, needs) in BUILTIN.items():
        register(name, fn, description=description, higher_is_better=higher, needs=needs)


def score(estimate: np.ndarray, reference: np.ndarray, grid: Grid, scene,
          metrics: Mapping[str, MetricFn | tuple[MetricFn, Needs]] | None = None, *,
          estimate_channel: str | None = None, truth_channel: str | None = None,
          bracket: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """All registered metrics (or the given ones: a function, or a function and its :class:`Needs`) of an estimated
    landscape against the reference (``bracket``: its certified lower and upper bounds on the grid, where known). An
    undefined metric is None, with its reason under ``out["undefined"]`` (a metric returning several values: each of
    them)."""
    if metrics is None:
        from empbench.contract.registry import get_plugins

        metrics = {name: (info.fn, info.needs) for name, info in get_plugins().metrics.items()}
    inputs = MetricInputs.from_landscapes(estimate, reference, grid, scene, estimate_channel=estimate_channel,
                                          truth_channel=truth_channel, bracket=bracket)
    out: dict[str, Any] = {}
    undefined: dict[str, str] = {}
    for name, entry in metrics.items():
        fn, needs = entry if isinstance(entry, tuple) else (entry, RANKS)
        why = inputs.undefined(needs)
        if why is not None:
            for key in value_keys(name, fn, inputs):
                out[key], undefined[key] = None, why
            continue
        value = fn(inputs)
        if isinstance(value, dict):
            out.update({k: float(v) for k, v in value.items()})
        else:
            out[name] = float(value)
    out[UNDEFINED] = undefined
    return out


def value_keys(name: str, fn: MetricFn, inputs: MetricInputs) -> list[str]:
    """The keys a metric writes (its name, or the names of the values it returns), found without judging them."""
    if fn is argmax_error:
        return [name, *(f"{name}_{label}" for label in inputs.grid.labels)]
    return [name]


def metric_of(key: str, names: list[str] | tuple[str, ...] | Mapping[str, Any]) -> str | None:
    """The metric that wrote ``key`` (``argmax_error_hinge.pos``: ``argmax_error``), of the metric ``names``."""
    candidates = [n for n in names if key == n or key.startswith(f"{n}_")]
    return max(candidates, key=len) if candidates else None


def judge(values: Mapping[str, Any], needs: Mapping[str, Needs], *, estimate: np.ndarray | None = None,
          truth: np.ndarray | None = None, estimate_channel: str | None = None,
          truth_channel: str | None = None) -> dict[str, Any]:
    """A metrics block read with these rules: every value whose metric is undefined here becomes None with its
    reason under ``"undefined"`` (reasons already there are kept). For recorded results, where only some of the
    evidence survives (a landscape not kept is not judged)."""
    out = {k: v for k, v in values.items() if k != UNDEFINED}
    undefined = dict(values.get(UNDEFINED) or {})
    for key in list(out):
        metric = metric_of(key, needs)
        if metric is None:
            continue
        why = undefined_reason(needs[metric], estimate=estimate, truth=truth, estimate_channel=estimate_channel,
                               truth_channel=truth_channel)
        if why is not None:
            out[key], undefined[key] = None, why
    for metric, need in needs.items():  # a metric a row predates is undefined where the channels alone say so
        if metric not in out:
            why = undefined_reason(need, estimate_channel=estimate_channel, truth_channel=truth_channel)
            if why is not None:
                out[metric], undefined[metric] = None, why
    for key, value in out.items():
        if value is None and key not in undefined:
            undefined[key] = "undefined when it was scored"
    out[UNDEFINED] = undefined
    return out


def metric_values(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The metric values of a metrics block (without its ``undefined`` reasons)."""
    return {k: v for k, v in metrics.items() if k != UNDEFINED}


def defined_summary(values: list[float | None]) -> tuple[float | None, float | None, int, int]:
    """(mean, sample std, defined count, count) of values of which None (undefined) and non-finite ones are left
    out; mean and std None where too few are left."""
    kept = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    mean = float(kept.mean()) if kept.size else None
    std = float(kept.std(ddof=1)) if kept.size > 1 else None
    return mean, std, int(kept.size), len(values)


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
