"""Suite records (:class:`empbench.running.records.SuiteRecord`): one per (task, estimator, preset, seed) under
``LEADERBOARD/suite/results/<task-slug>/<estimator>/<preset>-seed<N>.json``, built from a finished run folder.

A file holds everything ``suite.md`` and the figure show, so both regenerate from the files alone: the task's truth
(kind, source, value or landscape, bracket), the estimate on the scored grid states, the reference's certified
bounds from the same run, the scores, the cost and the run's provenance (seed, versions, hardware, command).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from empbench.maths.channel import bracket_summary
from empbench.running.records import RunRecord, SuiteRecord
from empbench.suite.score import score_task
from empbench.suite.tasks import Task


def build_result(task: Task, run_dir: Path, *, command: list[str] | None = None) -> SuiteRecord:
    """The suite record of one finished run folder of ``task``. Absolute errors are scored only where the run's
    preset estimates the channel the task's truth belongs to (what the run recorded in ``estimates``)."""
    run_dir = Path(run_dir)
    run = RunRecord.read(run_dir / "metrics.json")
    with np.load(run_dir / "landscape.npz") as land:
        scored = land["scored"].ravel()
        estimate = land["estimate"].ravel()[scored]
        ref_value = land["reference"].ravel()[scored]
        ref_lower = land["reference_lower"].ravel()[scored]
        ref_upper = land["reference_upper"].ravel()[scored]
    if task.flat:
        assert task.truth_value is not None  # every flat task declares its closed form
        truth = np.full(len(estimate), task.truth_value())
    else:
        truth = ref_value  # the certified reference of the task's declared alphabet is this task's truth
    matched = run.estimates == task.truth_kind
    scores = score_task(flat=task.flat, estimate=estimate, truth=truth, estimate_channel=run.estimates,
                        truth_channel=task.truth_kind, bracket=(ref_lower, ref_upper))
    reference = {"levels": run.reference["levels"], "sequences": run.reference["sequences_per_state"],
                 "lower": ref_lower.tolist(), "upper": ref_upper.tolist(),
                 "mean_gap": float(np.mean(ref_upper - ref_lower)),
                 "bracket": bracket_summary(ref_lower, ref_upper, int(run.reference["sequences_per_state"])).to_json()}
    truth_block: dict[str, Any] = {"kind": task.truth_kind, "source": task.truth_source, "flat": task.flat}
    if task.flat:
        truth_block["value"] = float(truth[0])
        if task.truth_bounds is not None:
            lo, hi = task.truth_bounds()
            truth_block["bounds"] = [float(lo), float(hi)]
            # the reference estimates this very channel: its certified bracket must hold the independent truth
            reference["contains_truth"] = bool(np.all(ref_lower <= hi + 1e-9) and np.all(ref_upper >= lo - 1e-9))
    else:
        truth_block["values"] = truth.tolist()
    return SuiteRecord(
        task=task.name, family=task.family, variant=task.variant, estimator=run.estimator, plugin=run.plugin,
        observation=run.observation, preset=run.preset, seed=run.seed, units="nats", same_channel=matched,
        dims={"state": task.state_dim, "horizon": task.horizon, "actuators": task.actuators},
        truth=truth_block, estimate=estimate.tolist(), reference=reference, scores=scores,
        cost={k: run.cost[k] for k in ("fit_seconds", "env_transitions", "wall_seconds") if k in run.cost},
        run_id=run.run_id, scene_hash=run.scene_hash, provenance={**run.provenance, "suite_command": command})


def estimate_channel(record: SuiteRecord) -> str | None:
    """The channel a suite record's run estimates: the truth's where it recorded the same one, else its preset's
    registration (None where unknown, or where that contradicts the record)."""
    kind = record.truth["kind"]
    if record.same_channel:
        return str(kind)
    from empbench.contract.registry import get_plugins

    info = get_plugins().estimators.get(record.estimator)
    channel = info.channel(record.preset) if info is not None and record.preset in info.presets else None
    return None if channel == kind else channel


def truth_values(record: SuiteRecord) -> np.ndarray:
    """The truth on each scored state of a suite record (a flat task's one value repeated)."""
    if record.truth["flat"]:
        return np.full(len(record.estimate), float(record.truth["value"]))
    return np.asarray(record.truth["values"], dtype=float)


def reference_bracket(record: SuiteRecord) -> tuple[np.ndarray, np.ndarray] | None:
    """The reference's certified (lower, upper) on each scored state of a suite record (None where not recorded)."""
    ref = record.reference
    if "lower" not in ref or "upper" not in ref:
        return None
    return np.asarray(ref["lower"], dtype=float), np.asarray(ref["upper"], dtype=float)


def rescore(record: SuiteRecord) -> dict[str, Any]:
    """A suite record's scores computed again from what it holds (its estimate, truth and the reference's bracket),
    with today's rules."""
    return score_task(flat=bool(record.truth["flat"]), estimate=np.asarray(record.estimate, dtype=float),
                      truth=truth_values(record), estimate_channel=estimate_channel(record),
                      truth_channel=str(record.truth["kind"]), bracket=reference_bracket(record))
