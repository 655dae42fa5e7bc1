"""Every committed result file, read with the rules of empbench.maths.metrics: no score on a constant landscape and
no absolute error across channels, in the records as read and in the committed tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from empbench.boards.leaderboard import render_env_table
from empbench.boards.scores import (
    estimate_channel,
    judged_metrics,
    row_collapsed,
    row_estimate,
    truth_channel,
    truth_of,
)
from empbench.contract.registry import get_plugins
from empbench.maths.metrics import UNDEFINED, constant
from empbench.running.records import run_records, suite_records
from empbench.suite.results import rescore, truth_values

ROOT = Path(__file__).resolve().parents[1] / "leaderboards"
RUNS = run_records(ROOT)
SUITE = suite_records(ROOT)
REFERENCE = get_plugins().reference().name


def _needs():
    return {name: info.needs for name, info in get_plugins().metrics.items()}


def _owner(key, needs):
    return max((n for n in needs if key == n or key.startswith(f"{n}_")), key=len, default=None)


def test_there_are_committed_results_to_check():
    assert len(RUNS) > 50 and len(SUITE) > 90


@pytest.mark.parametrize("slug", sorted({r.env_slug for r in RUNS}))
def test_env_rows_show_no_absolute_error_across_channels_and_no_score_of_a_constant(slug):
    rows = [r for r in RUNS if r.env_slug == slug]
    truth = truth_of(rows, REFERENCE)
    needs = _needs()
    checked = 0
    for r in rows:
        judged = judged_metrics(r, truth)
        same = estimate_channel(r) == truth_channel(r)
        estimate = row_estimate(r)
        for key, value in judged.items():
            owner = _owner(key, needs)
            if key == UNDEFINED or owner is None:
                continue
            if needs[owner].absolute and not same:
                assert value is None and "another channel" in judged[UNDEFINED][key], (r.source, key)
                checked += 1
            if needs[owner].varying_estimate and estimate is not None and constant(estimate):
                assert value is None, (r.source, key)
        if r.metrics.get("spearman") == 0.0 and r.metrics.get("pearson") == 0.0:
            # the rule before this one wrote exactly 0 and 0 for a constant landscape: undefined now, and flagged
            assert judged["spearman"] is None and judged["pearson"] is None and row_collapsed(r), r.source
    assert checked > 0 or all(estimate_channel(r) == truth_channel(r) for r in rows)


@pytest.mark.parametrize("slug", sorted({r.env_slug for r in RUNS}))
def test_env_tables_show_other_channel_where_the_channels_differ_and_the_reference_as_truth(slug):
    rows = [r for r in RUNS if r.env_slug == slug]
    table = render_env_table(slug, rows, reference_name=REFERENCE)
    assert table == (ROOT / f"{slug}.md").read_text(), "stale table: run `empbench leaderboard`"
    lines = table.split("## Accuracy")[1].split("## Cost")[0].splitlines()
    head = next(ln for ln in lines if ln.startswith("| estimator"))
    names = [c.strip() for c in head.strip("|").split("|")]
    needs = _needs()
    for line in lines:
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) != len(names) or cells[0] in ("estimator", "---"):
            continue
        if cells[0].startswith(REFERENCE):
            assert cells[0] == f"{REFERENCE} (the truth)" and set(cells[3:]) == {"truth"}
            continue
        estimator, preset = cells[0].split(" (")[0], cells[1]
        group = [r for r in rows if r.estimator == estimator and r.preset == preset]
        if all(estimate_channel(r) != truth_channel(r) for r in group):
            for name, cell in zip(names, cells):
                owner = _owner(name, needs)
                if owner is not None and needs[owner].absolute:
                    assert cell == "other channel", (estimator, preset, name, cell)


def test_suite_records_rescored_score_nothing_on_a_constant_landscape_nor_across_channels():
    for r in SUITE:
        scores = rescore(r)
        estimate, truth = np.asarray(r.estimate, dtype=float), truth_values(r)
        if not r.truth["flat"] and (constant(estimate) or constant(truth)):
            assert scores["spearman"] is None and scores["top10_iou"] is None, r.source
        if not r.same_channel:
            for name in ("error_nats", "max_abs_error", "log_ratio", "inside_bracket"):
                assert scores.get(name) is None, (r.source, name)
                if name in scores:
                    assert "another channel" in scores[UNDEFINED][name]


def test_suite_table_shows_no_number_where_a_score_does_not_exist():
    table = (ROOT / "suite.md").read_text()
    by_key = {(r.task, r.estimator, r.preset): r for r in SUITE}
    flat = table.split("## Flat tasks: absolute accuracy")[1].split("## Landscape tasks")[0]
    landscape = table.split("## Landscape tasks: ranks")[1].split("## Family ranks")[0]
    seen = 0
    for line in flat.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        key = (cells[0], cells[1].split(" (")[0], cells[2]) if len(cells) == 11 else None
        if key in by_key and not by_key[key].same_channel:
            assert cells[6:9] == ["·", "·", "·"], line
            seen += 1
    for line in landscape.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        key = (cells[0], cells[1].split(" (")[0], cells[2]) if len(cells) == 11 else None
        if key not in by_key:
            continue
        r = by_key[key]
        if r.estimator == REFERENCE:
            assert cells[4:8] == ["truth"] * 4, line  # not scored against itself
            continue
        if not r.same_channel:  # spearman | inside bracket | IoU | error: the bracket and the error are absolute
            assert cells[5] == "·" and cells[7] == "·", line
        if constant(np.asarray(r.estimate)) or constant(truth_values(r)):
            assert cells[4] == "undefined" and cells[6] == "undefined", line
            seen += 1
    assert seen > 0
    assert "(collapsed)" in table.split("suite/pixels-1dof-k5 | variational")[1].splitlines()[0] or \
        "collapsed" in next(ln for ln in flat.splitlines() if "pixels-1dof-k5 | variational" in ln)


def test_suite_bounds_table_says_where_the_alphabet_is_the_limit():
    # a bracket with both bounds at ln M measures the alphabet, not the channel: the table must say so, and only there
    table = (ROOT / "suite.md").read_text().split("## The reference's certified bounds")[1].split("## Provenance")[0]
    rows = {c[0]: c for c in ([x.strip() for x in ln.strip("|").split("|")] for ln in table.splitlines()
                              if ln.startswith("| suite/"))}
    refs = {r.task: r for r in SUITE if r.estimator == REFERENCE}
    assert rows and set(rows) == set(refs)
    saturated = 0
    for task, cells in rows.items():
        ref = refs[task].reference
        at_ln_m = min(ref["lower"]) >= np.log(ref["sequences"]) - 1e-3
        assert cells[6].startswith("alphabet (ln M") == at_ln_m, (task, cells)
        assert cells[6] == "channel" or at_ln_m, (task, cells)
        saturated += at_ln_m
    assert 0 < saturated < len(rows)
