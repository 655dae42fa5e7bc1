"""`empbench run` end to end on a small-grid pendulum: files, recording, leaderboard, failures."""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from empbench.base.errors import EmpbenchError
from empbench.boards.leaderboard import regenerate, render_env_table
from empbench.contract.registry import get_plugins
from empbench.running.provenance import SIMD_FLAGS
from empbench.running.records import run_records
from empbench.running.runner import EstimatorOutputError, RunConfig, run
from empbench.viewing.recording import read_recording, rerun_command

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory, data_dir):
    out = tmp_path_factory.mktemp("runs")
    board = tmp_path_factory.mktemp("board")
    os.environ["EMPBENCH_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    result = run(RunConfig("analytic", str(data_dir / "pendulum_9x9.xml"), seed=0, out=out, progress=False,
                           leaderboard=board))
    return result, out, board


def test_run_writes_every_file(analytic_run):
    result, out, _ = analytic_run
    names = {p.name for p in result.run_dir.iterdir()}
    assert {"metrics.json", "landscape.npz", "landscape.png", "run.rrd"} <= names
    assert not any(p.name.endswith(".partial") for p in out.iterdir())
    metrics = json.loads((result.run_dir / "metrics.json").read_text())
    for key in ("spearman", "pearson", "argmax_error", "top10_iou"):
        assert np.isfinite(metrics["metrics"][key])
    for key in ("nrmse_affine", "mean_signed_error", "inside_bracket"):  # Gaussian estimate, alphabet reference
        assert metrics["metrics"][key] is None and "another channel" in metrics["metrics"]["undefined"][key]
    assert metrics["metrics"]["spearman"] > 0.5  # the linearisation ranks pendulum states well
    assert metrics["units"] == "nats" and metrics["seed"] == 0 and metrics["preset"] == "default"
    prov = metrics["provenance"]
    assert prov["versions"]["mujoco"] == "4.0.1" and prov["hardware"]["cpu_count"] >= 1 and prov["command"]
    # the vector instruction sets, which tell apart two CPUs of one name (they decide how MKL and oneDNN round)
    simd = prov["hardware"]["simd"]
    assert isinstance(simd, list) and set(simd) <= set(SIMD_FLAGS)
    if Path("/proc/cpuinfo").is_file() and platform.machine() == "x86_64":
        assert "sse4_2" in simd  # every x86-64 CPU since 2008 has it
    cost = metrics["cost"]
    assert cost["env_transitions"] == 81 * 2 * 5 * 5 and cost["eval_states_per_s"] > 0 and cost["peak_rss_mb"] > 0
    with np.load(result.run_dir / "landscape.npz") as npz:
        assert npz["estimate"].shape == (9, 9) and np.array_equal(npz["axis_0"], result.grid.axes[0])
        assert np.all(npz["reference_lower"] <= npz["reference"] + 1e-12)
    assert (result.run_dir / "landscape.png").read_bytes()[:4] == b"\x89PNG"


def test_recording_holds_the_landscapes_and_metrics(analytic_run):
    result, _, _ = analytic_run
    rec = read_recording(result.run_dir / "run.rrd")
    for name in ("estimate", "reference", "error"):
        assert f"landscape/{name}/image" in rec and f"landscape/{name}/values" in rec
    assert "metrics/spearman" in rec and "summary" in rec
    logged = next(v for row in rec["metrics/spearman"] for k, v in row.items() if k.endswith("scalars"))
    assert float(np.ravel(logged)[0]) == pytest.approx(result.metrics["metrics"]["spearman"])
    tensor = next(v for row in rec["landscape/estimate/values"] for k, v in row.items() if "data" in k.lower())
    assert np.allclose(np.ravel(tensor), result.estimate, equal_nan=True)


def test_rerun_verifies_the_recording(analytic_run):
    result, _, _ = analytic_run
    cmd = rerun_command(result.run_dir / "run.rrd")
    binary = cmd[0] if cmd[0] != sys.executable else None
    if binary is None or shutil.which(binary) is None and not Path(binary).exists():
        pytest.skip("no rerun binary")
    out = subprocess.run([binary, "rrd", "verify", str(result.run_dir / "run.rrd")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr


def test_leaderboard_result_and_table(analytic_run):
    result, _, board = analytic_run
    path = board / "results" / "pendulum_9x9" / "analytic" / "default-seed0.json"
    assert path.exists()
    written, *figures = regenerate(board)  # <env>.md, then its figures
    assert [f.name for f in figures] == ["pendulum_9x9.png", "pendulum_9x9.pdf", "pendulum_9x9-landscapes.png",
                                         "pendulum_9x9-landscapes.pdf"]
    table = written.read_text()
    assert "| analytic | default | 0 |" in table and "## Provenance" in table
    assert f"{result.metrics['metrics']['spearman']:.3f}" in table
    assert regenerate(board)[0].read_text() == table  # regeneration is a pure function of the result files


def test_committed_leaderboards_regenerate_unchanged():
    root = REPO / "leaderboards"
    results = run_records(root)
    if not results:
        pytest.skip("no committed results yet")
    by_env = {}
    for r in results:
        by_env.setdefault(r.env_slug, []).append(r)
    for slug, rs in by_env.items():
        committed = (root / f"{slug}.md").read_text()
        assert render_env_table(slug, rs) == committed, f"leaderboards/{slug}.md is stale: run `empbench leaderboard`"


class NaNEstimator:
    def __init__(self, scene, *, preset, seed, device):
        pass

    def fit(self, context):
        pass

    def evaluate(self, batch):
        return np.full(len(batch), np.nan)


def test_a_failing_estimator_leaves_error_json_and_no_metrics(tmp_path, data_dir):
    system = get_plugins()
    system._add_estimator("nan-test", NaNEstimator, plugin_name="test", observation="state")
    try:
        with pytest.raises(EstimatorOutputError, match="non-finite"):
            run(RunConfig("nan-test", str(data_dir / "pendulum_9x9.xml"), out=tmp_path, progress=False))
    finally:
        del system.estimators["nan-test"]
    (run_dir,) = [p for p in tmp_path.iterdir()]
    assert (run_dir / "error.json").exists() and not (run_dir / "metrics.json").exists()
    error = json.loads((run_dir / "error.json").read_text())
    assert error["estimator"] == "nan-test" and "non-finite" in error["error"]


def test_bad_config_values_are_rejected(tmp_path):
    with pytest.raises(EmpbenchError, match="--seed"):
        run(RunConfig("analytic", "pendulum", seed=-1, out=tmp_path))
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions: use a path under a regular file instead
            target = tmp_path / "file"
            target.write_text("")
            locked = target / "sub"
        with pytest.raises(EmpbenchError, match="not writable"):
            run(RunConfig("analytic", "pendulum", out=locked))
    finally:
        (tmp_path / "locked").chmod(0o700)


def test_the_reference_scores_perfectly_against_itself(tmp_path, data_dir):
    result = run(RunConfig("reference", str(data_dir / "pendulum_9x9.xml"), out=tmp_path, progress=False))
    assert result.metrics["metrics"]["spearman"] == pytest.approx(1.0)
    assert result.metrics["metrics"]["mean_signed_error"] == 0.0
    assert result.metrics["metrics"]["inside_bracket"] == 1.0  # its point values lie in its own certified bracket
