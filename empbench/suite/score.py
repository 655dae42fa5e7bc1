"""Suite scores: an estimate against its task's truth, with absolute errors only where the channels agree.

* Flat tasks (one truth for every state): ``error_nats`` = mean estimate - truth, ``max_abs_error`` over the
  grid states, and ``log_ratio`` = ln(mean estimate / truth).
* Landscape tasks: ``spearman`` over the grid states (None, i.e. undefined, when either landscape is constant:
  a rank correlation of a constant is not 0, it does not exist) and ``top10_iou``; ``error_nats`` too where the
  channels agree.
* Absolute figures (errors, log-ratio) only when the estimator's channel is the truth's: an estimator of the
  Gaussian channel with power P is not wrong for differing from the capacity of a 2-level alphabet.

Which channel a run estimates is its preset's declaration (``estimates`` in its record, from the registration); a
preset of its own channel (``own``) is scored on ranks only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats

CONSTANT_RTOL = 1e-9  # a landscape whose range is below this times its size is constant (round-off only)


def is_constant(values: np.ndarray) -> bool:
    values = np.asarray(values, dtype=np.float64)
    return bool(np.ptp(values) <= CONSTANT_RTOL * max(1.0, float(np.max(np.abs(values)))))


def spearman_or_none(estimate: np.ndarray, truth: np.ndarray) -> float | None:
    """Spearman's rho, or None (undefined) when either landscape is constant or there are under 3 states."""
    if len(estimate) < 3 or is_constant(estimate) or is_constant(truth):
        return None
    return float(stats.spearmanr(estimate, truth).statistic)


def top10_iou(estimate: np.ndarray, truth: np.ndarray) -> float:
    """IoU of the top-10% states of the estimate and of the truth (ties broken by state order)."""
    n = max(1, int(round(0.1 * len(estimate))))
    a = set(np.argsort(-np.asarray(estimate), kind="stable")[:n].tolist())
    b = set(np.argsort(-np.asarray(truth), kind="stable")[:n].tolist())
    return len(a & b) / len(a | b)


def score_task(*, flat: bool, estimate: np.ndarray, truth: np.ndarray, matched: bool) -> dict[str, Any]:
    """The scores of one run (see module docstring); ``truth`` holds one value per scored state."""
    estimate = np.asarray(estimate, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    out: dict[str, Any] = {"states": int(len(estimate)), "estimate_mean": float(np.mean(estimate)),
                           "truth_mean": float(np.mean(truth))}
    if matched:
        out["error_nats"] = float(np.mean(estimate - truth))
        out["max_abs_error"] = float(np.max(np.abs(estimate - truth)))
        if flat:
            mean_e, mean_t = float(np.mean(estimate)), float(np.mean(truth))
            out["log_ratio"] = math.log(mean_e / mean_t) if mean_e > 0 and mean_t > 0 else None
    if not flat:
        out["spearman"] = spearman_or_none(estimate, truth)
        out["top10_iou"] = top10_iou(estimate, truth)
    return out
