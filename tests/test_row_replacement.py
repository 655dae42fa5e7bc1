"""Committed rows are not replaced silently: `sweep` and `suite` record into a leaderboard only when asked; a result
file that exists is replaced only by a row of the same preset, seed and settings (the replaced row's provenance goes
into the new row's history, the fields it had and the new row lacks are kept, and every replaced file is listed),
and a row of other settings is refused with the difference, before the sweep runs where the settings are known then.

The sweep driver runs here with an engine whose cells finish at once with outcomes prepared from real runs: the
driver's recording is what is tested (tests/test_sweep_engines.py runs real cells)."""

from __future__ import annotations

import copy
import errno
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import empbench.sweep.driver as driver
from empbench.base.errors import EmpbenchError, WriteError
from empbench.cli import main
from empbench.running.records import RecordError, RowConflict, RunRecord, SuiteRecord, load, record_into
from empbench.running.runner import RunConfig, run
from empbench.sweep.driver import SweepConfig, run_sweep
from empbench.sweep.grid import build_grid

DATA = Path(__file__).parent / "data"
PENDULUM_9 = str(DATA / "pendulum_9x9.xml")
REPO = Path(__file__).resolve().parents[1]
CELL = "pendulum_9x9/analytic/default-seed0"
OLD = {"run_id": "20260101T000000-analytic-pendulum_9x9-default-seed0", "git_commit": "0123456789abcdef",
       "hardware": {"cpu": "Another CPU", "cpu_count": 64, "gpu": None, "platform": "Linux"},
       "created_utc": "2026-01-01T00:00:00+00:00"}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Two real runs (seeds 0 and 1) and the warm cache they used."""
    from conftest import HOOKS

    root = tmp_path_factory.mktemp("rows")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("EMPBENCH_CACHE", str(root / "cache"))
        HOOKS.stub_figures(mp.setattr)
        results = {s: run(RunConfig("analytic", PENDULUM_9, seed=s, out=root / "runs", progress=False))
                    for s in (0, 1)}
    return root, results


@pytest.fixture()
def board(tmp_path, made, monkeypatch, stub_figures):
    """A leaderboard folder holding a row of seed 0 made elsewhere (another commit, machine and time), with a borrowed
    thumbnail's note and a field this version does not know; the cache warm; figures stubbed."""
    root, results = made
    monkeypatch.setenv("EMPBENCH_CACHE", str(root / "cache"))
    row = results[0].record.leaderboard_json()
    row["run_id"] = OLD["run_id"]
    row["provenance"] = {**row["provenance"], **{k: v for k, v in OLD.items() if k != "run_id"}}
    row["landscape_from"] = {"run_id": "a-later-run", "check": "every metric and region mean equal to this row's"}
    row["reviewed_by"] = "someone"
    board = tmp_path / "board"
    path = board / "results" / f"{CELL}.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(row, indent=2, sort_keys=True) + "\n")
    return board


class InstantEngine:
    """Cells finish at once with the prepared outcome of their key."""

    name = "instant"

    def __init__(self, outcomes: dict[str, dict]) -> None:
        self.outcomes, self.jobs = outcomes, []

    def describe(self):
        return {"engine": self.name}

    def slots(self):
        return 0 if self.jobs else 1

    def submit(self, cell, spec):
        self.jobs.append(cell)
        return {"pid": 0}

    def running(self):
        return list(self.jobs)

    def wait(self, timeout):
        done, self.jobs = [(c, copy.deepcopy(self.outcomes[c.key])) for c in self.jobs], []
        return done

    def cancel_all(self):
        cancelled, self.jobs = self.jobs, []
        return cancelled

    def close(self):
        self.jobs = []


def _instant(monkeypatch, made, **failures) -> None:
    _, results = made
    outcomes = {f"pendulum_9x9/analytic/default-seed{s}": {"status": "done", "run_dir": str(r.run_dir),
                                                           "metrics": r.metrics, "wall_seconds": 1.0}
                for s, r in results.items()}
    outcomes.update(failures)
    monkeypatch.setattr(driver, "make_engine", lambda *a, **k: InstantEngine(outcomes))


def _sweep(tmp_path, board, seeds="0,1"):
    grid = build_grid(estimators="analytic", envs=PENDULUM_9, seeds=seeds)
    return run_sweep(SweepConfig(grid=grid, out=tmp_path / "sweep", leaderboard=board, progress=False))


def test_sweep_and_suite_record_into_a_leaderboard_only_when_asked(tmp_path, monkeypatch, made, board):
    seen = []

    def captured(config):
        seen.append(config.leaderboard)
        raise EmpbenchError("captured")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(driver, "run_sweep", captured)
        for extra in ([], ["--leaderboard", str(board)]):
            CliRunner().invoke(main, ["sweep", "--estimators", "analytic", "--envs", PENDULUM_9, "--out",
                                      str(tmp_path / "s"), *extra])
    assert seen == [None, board]
    from empbench.suite.run import SuiteConfig

    assert SweepConfig(grid=None).leaderboard is None and SuiteConfig(estimators="analytic").leaderboard is None
    # a plain sweep, run in a checkout whose leaderboards/ holds the row: the row and the folder are untouched
    _instant(monkeypatch, made)
    monkeypatch.chdir(board.parent)
    shutil.copytree(board, tmp_path / "leaderboards")
    before = {p: p.read_bytes() for p in (tmp_path / "leaderboards").rglob("*") if p.is_file()}
    summary = run_sweep(SweepConfig(grid=build_grid(estimators="analytic", envs=PENDULUM_9, seeds="0,1"),
                                    out=tmp_path / "sweep", progress=False))
    assert summary.count("done") == 2 and not summary.tables and not summary.replaced
    assert {p: p.read_bytes() for p in (tmp_path / "leaderboards").rglob("*") if p.is_file()} == before


def test_a_sweep_replaces_a_row_of_the_same_settings_keeping_its_provenance_and_lists_it(tmp_path, monkeypatch,
                                                                                         made, board):
    _instant(monkeypatch, made)
    path = board / "results" / f"{CELL}.json"
    old = json.loads(path.read_text())
    summary = _sweep(tmp_path, board)
    assert 0 < summary.wall_seconds < 300
    new = json.loads(path.read_text())
    assert new["run_id"] == made[1][0].record.run_id and new["metrics"] == old["metrics"]
    (entry,) = new["history"]
    assert {k: entry[k] for k in OLD} == OLD and entry["command"] == old["provenance"]["command"]
    assert entry["landscape_from"] == old["landscape_from"] and "landscape_from" not in new  # it described the old one
    assert new["reviewed_by"] == "someone"  # a field the new row lacks is kept
    assert "history" not in json.loads((board / "results" / "pendulum_9x9/analytic/default-seed1.json").read_text())
    (line,) = summary.replaced
    assert str(path) in line and "commit 0123456789ab" in line and "Another CPU" in line and "reviewed_by" in line
    text = summary.table()
    assert "replaced 1 result file(s), each by a row of the same preset, seed and settings:" in text and line in text
    assert load(path).to_json() == new  # the history loads and writes back unchanged
    assert "| analytic | default | 0,1 |" in (board / "pendulum_9x9.md").read_text()
    # replaced again: the history grows, newest first
    third = {**made[1][0].metrics, "run_id": "a-third-run"}
    _instant(monkeypatch, made, **{CELL: {"status": "done", "run_dir": None, "metrics": third, "wall_seconds": 1.0}})
    _sweep(tmp_path / "again", board, seeds="0")
    again = json.loads(path.read_text())
    assert [h["run_id"] for h in again["history"]] == [new["run_id"], OLD["run_id"]]


def test_a_row_of_other_settings_is_refused_before_the_sweep_runs(tmp_path, monkeypatch, made, board):
    _instant(monkeypatch, made)
    path = board / "results" / f"{CELL}.json"
    row = json.loads(path.read_text())
    row["scene_hash"], row["grid"]["shape"] = "another-scene", [21, 21]
    path.write_text(json.dumps(row))
    before = path.read_bytes()
    result = CliRunner().invoke(main, ["sweep", "--estimators", "analytic", "--envs", PENDULUM_9, "--seeds", "0,1",
                                       "--out", str(tmp_path / "sweep"), "--leaderboard", str(board)])
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert str(path) in line and "scene_hash 'another-scene' there" in line and "grid.shape [21, 21] there" in line
    assert "Nothing was run" in line and "delete those files" in line
    assert path.read_bytes() == before and not (tmp_path / "sweep").exists()
    # `empbench run` refuses it before its run too
    result = CliRunner().invoke(main, ["run", "analytic", PENDULUM_9, "--out", str(tmp_path / "out"),
                                       "--leaderboard", str(board), "--no-progress"])
    assert result.exit_code == 2 and "holds a row made with other settings" in result.stderr
    assert path.read_bytes() == before and not list((tmp_path / "out").glob("*"))


def test_a_row_found_to_differ_after_its_run_is_not_recorded_and_is_listed(tmp_path, monkeypatch, made, board):
    """The encoder of a preset is known only after the fit: a row recorded with another one is refused then."""
    _instant(monkeypatch, made)
    path = board / "results" / f"{CELL}.json"
    row = json.loads(path.read_text())
    row["encoder"] = "pca"
    path.write_text(json.dumps(row))
    before = path.read_bytes()
    summary = _sweep(tmp_path, board)
    assert path.read_bytes() == before
    (line,) = summary.refused
    assert str(path) in line and "encoder 'pca' there, None here" in line and "the run is complete in" in line
    assert "not recorded: 1 result(s)" in summary.table() and summary.count("done") == 2


def test_a_result_file_the_disk_refuses_stops_the_sweep_with_one_error(tmp_path, monkeypatch, made, board, refusing):
    _instant(monkeypatch, made)
    with refusing(errno.ENOSPC, str(board / "results" / "pendulum_9x9")), pytest.raises(WriteError) as caught:
        _sweep(tmp_path, board)
    message = str(caught.value)
    assert "(stage: record)" in message and "[ENOSPC]" in message and "the sweep stopped" in message
    assert "--resume --out" in message
    events = [json.loads(ln) for ln in (tmp_path / "sweep" / "manifest.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "end"


def test_a_cell_that_met_a_full_disk_stops_the_sweep(tmp_path, monkeypatch, made, board):
    fault = {"path": str(tmp_path / "sweep" / "runs"), "errno": errno.ENOSPC, "stage": "setup"}
    _instant(monkeypatch, made, **{CELL: {"status": "failed", "error": "WriteError: ...", "write_fault": fault}})
    with pytest.raises(WriteError) as caught:
        _sweep(tmp_path, board)
    message = str(caught.value)
    assert f"could not write {tmp_path / 'sweep' / 'runs'} (stage: setup of cell {CELL})" in message
    assert "0 of 2 cells are done" in message
    events = [json.loads(ln) for ln in (tmp_path / "sweep" / "manifest.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events if e.get("cell")].count("running") == 1  # the second cell never started


def test_a_cell_reports_the_write_fault_it_met(tmp_path, refusing):
    import torch

    from empbench.sweep.worker import execute

    with refusing(errno.EACCES, str(tmp_path / "runs")):
        outcome = execute({"estimator": "analytic", "env": PENDULUM_9, "preset": "default", "seed": 0,
                           "out": str(tmp_path / "runs"), "threads": torch.get_num_threads()})
    assert outcome["status"] == "failed"
    assert outcome["write_fault"] == {"path": str(tmp_path / "runs"), "errno": errno.EACCES, "stage": "setup",
                                      "message": outcome["write_fault"]["message"]}


def test_record_into_the_rules_on_its_own(tmp_path, made):
    record = made[1][0].record
    path = record_into(tmp_path, record).path
    assert record_into(tmp_path, record).replaced is None  # the same run again: rewritten as it is
    assert "history" not in json.loads(path.read_text())
    path.write_text("{ torn")
    with pytest.raises(RecordError, match=f"{path} is unreadable.*it is not replaced"):
        record_into(tmp_path, record)
    assert path.read_text() == "{ torn"
    # a suite row: other dims refused, the same replaced with its history
    suite = SuiteRecord(task="suite/x", estimator="analytic", preset="default", seed=0, truth={"kind": "gaussian"},
                        scores={}, estimate=[1.0], reference={"levels": 3}, run_id="r1", scene_hash="h",
                        dims={"state": 2}, provenance={"git_commit": "c1", "hardware": {"cpu": "A"},
                                                       "created_utc": "t1", "command": ["empbench", "suite"]})
    record_into(tmp_path, suite)
    other = SuiteRecord.from_json({**suite.to_json(), "run_id": "r2", "dims": {"state": 4}})
    with pytest.raises(RowConflict, match=r"dims \{'state': 2\} there, \{'state': 4\} here"):
        record_into(tmp_path, other)
    same = SuiteRecord.from_json({**suite.to_json(), "run_id": "r3"})
    recorded = record_into(tmp_path, same)
    assert recorded.replaced is not None and recorded.replaced["git_commit"] == "c1"
    assert same.history is not None and same.history[0]["run_id"] == "r1"
    assert RunRecord.from_json(made[1][0].record.to_json()).history is None


def test_the_committed_rows_would_be_replaced_only_by_the_same_settings():
    """Every committed accuracy row passes the check a sweep does before it runs (so rerunning its table's command
    replaces rows with history, and refuses nothing)."""
    from empbench.running.records import check_replaceable, run_records
    from empbench.running.runner import plan, planned_row

    root = REPO / "leaderboards"
    for r in run_records(root)[:12]:
        config = RunConfig(estimator=r.estimator, env=r.env, seed=r.seed, preset=r.preset, device=r.device or "cpu",
                           leaderboard=root)
        planned = planned_row(config, *plan(config))
        check_replaceable(root, r.path(root), planned, RunRecord.KIND)
