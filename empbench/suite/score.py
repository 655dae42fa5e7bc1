"""Suite scores: an estimate against its task's truth, with absolute errors only where the channels agree.

* Flat tasks (one truth for every state): ``error_nats`` = mean estimate - truth, ``max_abs_error`` over the
  grid states, and ``log_ratio`` = ln(mean estimate / truth).
* Landscape tasks: ``spearman`` and ``top10_iou`` over the grid states; ``error_nats`` too where the channels agree,
  and ``inside_bracket``: the fraction of states whose estimate lies inside the reference's certified bracket.
* Absolute figures (errors, log-ratio, inside the bracket) only when the estimator's channel is the truth's: an
  estimator of the Gaussian channel with power P is not wrong for differing from the capacity of a 2-level alphabet.

Where a score is undefined is decided by :mod:`empbench.maths.metrics` (one rule for runs, leaderboards and the
suite): it is None, with its reason under ``scores["undefined"]``. Which channel a run estimates is its preset's
declaration (``estimates`` in its record, from the registration); a preset of its own channel (``own``) is scored on
ranks only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from empbench.maths.metrics import (
    BRACKET,
    RANKS,
    UNDEFINED,
    Needs,
    collapsed,
    fraction_inside,
    rank_correlation,
    top_count,
    top_overlap,
    undefined_reason,
)

ABSOLUTE = Needs(varying_estimate=False, varying_truth=False, absolute=True)
#: what each suite score needs to be defined (see empbench.maths.metrics.Needs)
NEEDS: dict[str, Needs] = {"error_nats": ABSOLUTE, "max_abs_error": ABSOLUTE, "log_ratio": ABSOLUTE,
                           "spearman": RANKS, "top10_iou": Needs(top=top_count), "inside_bracket": BRACKET}
MIN_RANKED = 3  # states a rank correlation needs


def _error_nats(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.mean(estimate - truth))


def _max_abs_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    return float(np.max(np.abs(estimate - truth)))


def _log_ratio(estimate: np.ndarray, truth: np.ndarray) -> float | None:
    mean_e, mean_t = float(np.mean(estimate)), float(np.mean(truth))
    return math.log(mean_e / mean_t) if mean_e > 0 and mean_t > 0 else None


def _spearman(estimate: np.ndarray, truth: np.ndarray) -> float | None:
    return rank_correlation(estimate, truth) if len(estimate) >= MIN_RANKED else None


SCORES = {"error_nats": _error_nats, "max_abs_error": _max_abs_error, "log_ratio": _log_ratio,
          "spearman": _spearman, "top10_iou": top_overlap}


def scores_for(flat: bool) -> tuple[str, ...]:
    """The scores a flat or a landscape task reports."""
    if flat:
        return ("error_nats", "max_abs_error", "log_ratio")
    return ("spearman", "inside_bracket", "top10_iou", "error_nats")


def score_task(*, flat: bool, estimate: np.ndarray, truth: np.ndarray, estimate_channel: str | None,
               truth_channel: str, bracket: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """The scores of one run (see module docstring); ``truth`` holds one value per scored state, ``bracket`` the
    reference's certified (lower, upper) on the same states where known. An undefined score is None with its reason
    under ``"undefined"``; ``collapsed`` whether the estimate collapsed (0 everywhere, or constant where the truth is
    not)."""
    estimate = np.asarray(estimate, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    out: dict[str, Any] = {"states": int(len(estimate)), "estimate_mean": float(np.mean(estimate)),
                           "truth_mean": float(np.mean(truth)), "collapsed": collapsed(estimate, truth)}
    undefined: dict[str, str] = {}
    for name in scores_for(flat):
        why = undefined_reason(NEEDS[name], estimate=estimate, truth=truth, estimate_channel=estimate_channel,
                               truth_channel=truth_channel, bracketed=bracket is not None)
        if why is not None:
            value = None
        elif name in SCORES:
            value = SCORES[name](estimate, truth)
        else:  # inside_bracket, the one score of the bracket (defined only where there is one)
            assert bracket is not None
            value = fraction_inside(estimate, *bracket)
        if value is None and why is None:
            why = (f"fewer than {MIN_RANKED} states" if name == "spearman" else
                   "a mean estimate or truth of 0 nats has no log-ratio")
        out[name] = value
        if why is not None:
            undefined[name] = why
    out[UNDEFINED] = undefined
    return out
