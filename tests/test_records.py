"""The typed records: every committed result file loads through them and writes back to the same bytes of JSON at
its own path, a run folder reads back with its arrays, and the Python API of docs/python.md runs as written."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import empbench
from empbench.running.records import RecordError, RLRecord, RunRecord, SuiteRecord, load

REPO = Path(__file__).resolve().parents[1]
ROOTS = {"leaderboards": REPO / "leaderboards", "retired": REPO / "research" / "retired"}
FILES = sorted((name, p) for name, root in ROOTS.items() for p in root.rglob("*.json"))


def test_every_committed_result_file_loads_round_trips_and_lives_at_its_own_path():
    assert len(FILES) > 250
    kinds = set()
    for name, path in FILES:
        record = load(path)
        kinds.add(type(record))
        assert record.to_json() == json.loads(path.read_text()), f"{path}: a field was lost or changed"
        assert record.path(ROOTS[name]) == path, f"{path}: its record names another path"
    assert kinds == {RunRecord, RLRecord, SuiteRecord}


def test_a_file_that_is_not_a_record_is_refused_naming_it(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"estimator": "analytic", "env": "pendulum"}))
    with pytest.raises(RecordError, match=r"x\.json lacks .*run_id"):
        load(bad)
    bad.write_text("{ truncated")
    with pytest.raises(RecordError, match="not a readable result"):
        load(bad)


def test_a_run_folder_reads_back_with_its_landscape(tmp_path, data_dir):
    record = empbench.run("analytic", str(data_dir / "pendulum_9x9.xml"), out=tmp_path)
    again = load(record.run_dir)
    assert isinstance(again, RunRecord) and again.run_id == record.run_id and again.metrics == record.metrics
    arrays = again.arrays()
    assert arrays["estimate"].shape == (9, 9) and np.all(arrays["reference_lower"] <= arrays["reference"] + 1e-12)
    assert np.array_equal(again.estimate, record.estimate)
    assert record.plot(tmp_path / "f.png")[:8] == b"\x89PNG\r\n\x1a\n" and (tmp_path / "f.png").is_file()
    assert record.provenance["command"][:4] == ["empbench", "run", "analytic", str(data_dir / "pendulum_9x9.xml")]


def test_the_python_api_example_runs_as_documented(tmp_path, monkeypatch):
    text = (REPO / "docs" / "python.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", text, re.S)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "leaderboards").symlink_to(REPO / "leaderboards")
    exec(compile(code, "docs/python.md", "exec"), {})
    assert (tmp_path / "analytic-pendulum.png").is_file()
