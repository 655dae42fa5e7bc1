"""A leaderboard row's scores read with the rules of :mod:`empbench.maths.metrics`: what the tables and figures show.

A result file keeps the scores computed when it was run. Reading it, every metric is judged again on what the file
and its env's reference row hold: the row's estimate (its landscape thumbnail, where kept), the reference landscape
(the reference row's thumbnail, else the value range the row recorded), and the channels (the row's ``estimates``,
else its preset's registration; the reference's). A metric undefined there is shown as undefined, whatever number
the file holds; nothing is recomputed, so a defined score is shown exactly as it was recorded.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from empbench.maths.metrics import collapsed, constant, judge
from empbench.running.records import RecordError, RunRecord


@dataclasses.dataclass(frozen=True)
class Truth:
    """One env's reference as the rows of its table are judged against: its landscape (None where no reference row
    keeps one) and the scene and grid it belongs to."""

    landscape: np.ndarray | None = None
    scene_hash: str | None = None
    shape: tuple[int, ...] | None = None


def truth_of(records: list[RunRecord], reference_name: str) -> Truth:
    """The env's reference landscape: the thumbnail of its reference row (None where there is none)."""
    for r in sorted(records, key=lambda r: r.seed):
        if r.estimator == reference_name and r.landscape:
            try:
                values = r.estimate
            except RecordError:
                continue
            return Truth(values.ravel(), r.scene_hash, tuple(values.shape))
    return Truth()


def row_estimate(record: RunRecord) -> np.ndarray | None:
    """The row's estimate over the scored states (its thumbnail), or None where the file keeps none. A file without
    a thumbnail whose Spearman and Pearson are both exactly 0 was scored by the rule before this one, which wrote
    exactly 0 for both only where a landscape was constant: its estimate is known to be constant (one value stands
    for it), not what it was."""
    if not record.landscape:
        legacy_constant = record.metrics.get("spearman") == 0.0 and record.metrics.get("pearson") == 0.0
        return np.zeros(1) if legacy_constant else None
    values = record.estimate.ravel()
    return values[np.isfinite(values)]


def estimate_channel(record: RunRecord) -> str | None:
    """The channel the row's preset estimates: as recorded, else as its estimator registers it (None: unknown)."""
    if record.estimates:
        return record.estimates
    from empbench.contract.registry import get_plugins

    info = get_plugins().estimators.get(record.estimator)
    if info is None or record.preset not in info.presets:
        return None
    return info.channel(record.preset)


def truth_channel(record: RunRecord) -> str | None:
    """The channel of the row's truth: the reference's (as recorded, else the registered reference's)."""
    recorded = (record.reference or {}).get("channel")
    if recorded:
        return str(recorded)
    from empbench.contract.registry import get_plugins

    return get_plugins().reference().channel((record.reference or {}).get("preset", "default"))


def truth_evidence(record: RunRecord, truth: Truth) -> np.ndarray | None:
    """What is known of the row's truth: the env's reference landscape where it is the one this row was scored on
    (the same scene and grid); else, where the reference's recorded value range is constant, that range (a range tells
    a constant truth, not its ties at the top); else None."""
    shape = tuple((record.grid or {}).get("shape") or ())
    if truth.landscape is not None and truth.scene_hash == record.scene_hash and truth.shape == shape:
        return truth.landscape[np.isfinite(truth.landscape)]
    span = (record.reference or {}).get("value_range")
    if span and constant(np.asarray(span, dtype=float)):
        return np.asarray(span, dtype=float)
    return None


def judged_metrics(record: RunRecord, truth: Truth) -> dict[str, Any]:
    """The row's metrics block with every metric judged on the evidence (see module docstring)."""
    from empbench.contract.registry import get_plugins

    needs = {name: info.needs for name, info in get_plugins().metrics.items()}
    return judge(record.metrics, needs, estimate=row_estimate(record), truth=truth_evidence(record, truth),
                 estimate_channel=estimate_channel(record), truth_channel=truth_channel(record))


def row_collapsed(record: RunRecord, truth: Truth | None = None) -> bool:
    """Whether the row's estimate collapsed (:func:`empbench.maths.metrics.collapsed`): as recorded, else judged on
    its thumbnail against what is known of the truth."""
    if record.collapsed is not None:
        return bool(record.collapsed)
    values = row_estimate(record)
    known = truth_evidence(record, truth) if truth is not None else None
    return values is not None and values.size > 0 and collapsed(values, known)
