"""`empbench sweep` for real: local engine, Ray engine, a simulated two-node Ray cluster, SIGKILL + --resume, SIGTERM.

Every sweep runs the same tiny grid (analytic and latent-state --preset tiny, seed 0, on tests/data/pendulum_9x9.xml)
and must produce identical deterministic content: result-file metrics and the run folders' landscape arrays.
Ray tests skip when ray is not importable (CI installs it: scripts/install.sh installs `.[test,ray]`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from empbench.running.runner import RunConfig, run
from empbench.sweep.driver import SweepConfig, run_sweep
from empbench.sweep.grid import build_grid
from empbench.sweep.manifest import cell_states, read_events

try:
    import ray  # noqa: F401

    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed (pip install 'empbench[ray]'); the Ray "
                                                    "engine tests need it")

ESTIMATORS = "analytic,latent-state:tiny"
CELLS = ("pendulum_9x9/analytic/default-seed0", "pendulum_9x9/latent-state/tiny-seed0")
ARRAYS = ("estimate", "reference", "reference_lower", "reference_upper", "error_affine", "mask")


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory, data_dir):
    """A reference cache for the module's cells, warmed here once (cells are fresh processes that read it)."""
    from empbench.running.runner import reference_for
    from empbench.sim.scenes import load_scene

    cache = tmp_path_factory.mktemp("sweep-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("EMPBENCH_CACHE", str(cache))
        scene = load_scene(data_dir / "pendulum_9x9.xml")
        reference_for(scene, scene.grid())
    return cache


@pytest.fixture(autouse=True)
def _shared_cache(_isolated_cache, shared_cache, monkeypatch):
    """Every test of the module uses the shared cache."""
    monkeypatch.setenv("EMPBENCH_CACHE", str(shared_cache))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)


def _grid(scene: Path, *extra: Path):
    return build_grid(estimators=ESTIMATORS, envs=",".join(str(p) for p in (scene, *extra)), seeds="0")


def _content(out: Path, board: Path) -> dict[str, tuple[dict, dict]]:
    """Per done cell: the deterministic part of its result file, and its landscape arrays."""
    states = cell_states(read_events(out / "manifest.jsonl"))
    content = {}
    for key, state in states.items():
        if state["event"] != "done":
            continue
        r = json.loads(Path(state["result"]).read_text())
        assert Path(state["result"]).is_relative_to(board)
        part = {k: r[k] for k in ("estimator", "env_slug", "seed", "preset", "metrics", "region_means", "grid",
                                  "scene_hash", "units")}
        part["reference"] = {k: r["reference"][k] for k in ("levels", "sequences_per_state", "value_range",
                                                            "mean_bound_gap")}
        with np.load(Path(state["run_dir"]) / "landscape.npz") as npz:
            arrays = {name: npz[name] for name in ARRAYS}
        content[key] = (part, arrays)
    return content


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key][0] == b[key][0], f"{key}: result files differ"
        for name in ARRAYS:
            assert np.array_equal(a[key][1][name], b[key][1][name], equal_nan=True), f"{key}: {name} differs"


def _processes(text: str) -> list[str]:
    """Command lines of live processes (other than this one) that mention ``text`` (from /proc; no psutil)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            found.append(f"{pid}: {cmd[:160]}")
    return found


def _assert_none_left(*texts: str, wait: float = 20.0) -> None:
    deadline = time.monotonic() + wait
    while True:
        left = [p for t in texts for p in _processes(t)]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert not left, "processes survived the sweep:\n" + "\n".join(left)


def _sweep_event(out: Path) -> dict:
    return [e for e in read_events(out / "manifest.jsonl") if e["event"] == "sweep"][-1]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, data_dir, shared_cache):
    """The baseline: the local engine, 2 workers."""
    root = tmp_path_factory.mktemp("local")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("EMPBENCH_CACHE", str(shared_cache))
        summary = run_sweep(SweepConfig(grid=_grid(data_dir / "pendulum_9x9.xml"), out=root / "sw",
                                        engine="local", workers=2, leaderboard=root / "board", progress=False))
    return summary, root


def test_local_engine_runs_every_cell(local_sweep, data_dir):
    summary, root = local_sweep
    assert {r.key: r.status for r in summary.rows} == {CELLS[0]: "done", CELLS[1]: "done"}
    events = read_events(root / "sw" / "manifest.jsonl")
    kinds = [e["event"] for e in events]
    assert kinds[0] == "sweep" and kinds[-1] == "end" and kinds.count("scheduled") == 2
    assert kinds.count("running") == 2 and kinds.count("done") == 2
    assert len({e["pid"] for e in events if e["event"] == "running"}) == 2  # a fresh process per cell
    # each done cell: a whole run folder, a leaderboard result, and the regenerated table lists it
    content = _content(root / "sw", root / "board")
    assert sorted(content) == sorted(CELLS)
    table = (root / "board" / "pendulum_9x9.md").read_text()
    assert "| analytic | default | 0 |" in table and "| latent-state | tiny | 0 |" in table
    assert summary.tables == [root / "board" / "pendulum_9x9.md"]
    text = summary.table()
    assert "2 cells: 2 done, 0 failed" in text and "0.996" in text
    # the provenance of a cell is the `empbench run` it is equivalent to
    r = json.loads((root / "board" / "results" / "pendulum_9x9" / "analytic" / "default-seed0.json").read_text())
    assert r["provenance"]["command"][:3] == ["empbench", "run", "analytic"]
    assert not _processes(str(root / "sw"))


def test_a_cell_is_exactly_empbench_run(local_sweep, data_dir, tmp_path):
    summary, root = local_sweep
    direct = run(RunConfig("analytic", str((data_dir / "pendulum_9x9.xml").resolve()), out=tmp_path / "runs",
                           progress=False, leaderboard=tmp_path / "board"))
    swept = _content(root / "sw", root / "board")[CELLS[0]]
    with np.load(direct.run_dir / "landscape.npz") as npz:
        assert all(np.array_equal(npz[n], swept[1][n], equal_nan=True) for n in ARRAYS)
    assert direct.metrics["metrics"] == swept[0]["metrics"]


def test_a_new_sweep_never_overwrites_an_old_one(local_sweep, data_dir):
    from empbench.base.errors import EmpbenchError

    _, root = local_sweep
    with pytest.raises(EmpbenchError, match="already holds a sweep.*--resume"):
        run_sweep(SweepConfig(grid=_grid(data_dir / "pendulum_9x9.xml"), out=root / "sw", progress=False))
    with pytest.raises(EmpbenchError, match="another grid"):
        run_sweep(SweepConfig(grid=build_grid(estimators="analytic", envs="pendulum"), out=root / "sw",
                              resume=True, progress=False))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "empbench.cli", "sweep", *args]


def _wait_for(path: Path, proc: subprocess.Popen, test, timeout: float = 120.0) -> list[dict]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        events = read_events(path)
        if test(events):
            return events
        assert proc.poll() is None, f"the sweep ended early (status {proc.returncode})"
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"timed out waiting on {path}")


def test_a_failed_cell_is_recorded_the_sweep_goes_on_and_sigterm_cancels_cleanly(tmp_path, data_dir):
    broken = tmp_path / "broken.xml"  # no actuator, no channel block: the cell fails inside its process
    broken.write_text("<mujoco><worldbody><geom type='sphere' size='1'/></worldbody></mujoco>")
    out = tmp_path / "sw"
    proc = subprocess.Popen(_cli("--estimators", "analytic", "--envs", f"{broken},{data_dir / 'pendulum_9x9.xml'}",
                                 "--workers", "1", "--out", str(out), "--no-leaderboard", "--no-progress"),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _wait_for(out / "manifest.jsonl", proc, lambda ev: sum(e["event"] == "running" for e in ev) == 2)
    proc.send_signal(signal.SIGTERM)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143, output.decode()
    assert b"cancelled by: SIGTERM" in output
    events = read_events(out / "manifest.jsonl")
    assert events[-1]["event"] == "end" and events[-1]["signal"] == "SIGTERM"
    states = cell_states(events)
    failed = states["broken/analytic/default-seed0"]
    assert failed["event"] == "failed" and "channel block" in failed["error"] and failed["traceback"]
    assert states["pendulum_9x9/analytic/default-seed0"]["event"] == "cancelled"
    _assert_none_left(str(out), wait=5.0)


# ----------------------------------------------------------------------------------------------- Ray
@needs_ray
def test_a_two_node_ray_cluster_gives_identical_results(local_sweep, tmp_path_factory, data_dir, monkeypatch):
    from ray.cluster_utils import Cluster

    _, local_root = local_sweep
    root = tmp_path_factory.mktemp("c")
    monkeypatch.setenv("RAY_TMPDIR", str(root))  # the simulated nodes' temp dirs (not /tmp/ray)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        out = root / "sw"
        summary = run_sweep(SweepConfig(grid=_grid(data_dir / "pendulum_9x9.xml"), out=out, engine="ray",
                                        address=cluster.address, leaderboard=root / "board", progress=False))
    finally:
        cluster.shutdown()
    assert [r.status for r in summary.rows] == ["done", "done"]
    done = [e for e in read_events(out / "manifest.jsonl") if e["event"] == "done"]
    assert len({e["node_id"] for e in done}) == 2  # one cell on each node
    assert _sweep_event(out)["engine"]["cluster_resources"]["CPU"] == 2.0
    _assert_same(_content(out, root / "board"), _content(local_root / "sw", local_root / "board"))
    _assert_none_left(str(root))


@needs_ray
def test_sigkill_of_the_driver_then_resume_loses_nothing(local_sweep, tmp_path_factory, data_dir):
    """The Ray engine on a local instance of its own: killed mid-sweep, resumed, and every cell the same as the
    local engine's (so this is also the single-machine Ray engine's equality test), with no Ray process left."""
    _, local_root = local_sweep
    root = tmp_path_factory.mktemp("k")
    out, board = root / "sw", root / "board"
    log = (root / "driver.log").open("wb")
    proc = subprocess.Popen(_cli("--estimators", ESTIMATORS, "--envs", str(data_dir / "pendulum_9x9.xml"),
                                 "--seeds", "0", "--engine", "ray", "--workers", "1", "--out", str(out),
                                 "--leaderboard", str(board), "--no-progress"), stdout=log, stderr=subprocess.STDOUT)
    # kill it while the second cell is in flight on a Ray worker
    _wait_for(out / "manifest.jsonl", proc, lambda ev: sum(e["event"] == "running" for e in ev) == 2)
    proc.kill()
    proc.wait()
    events = read_events(out / "manifest.jsonl")
    states = cell_states(events)
    assert states[CELLS[0]]["event"] == "done" and states[CELLS[1]]["event"] == "running"
    engine = _sweep_event(out)["engine"]
    assert engine["engine"] == "ray" and engine["temp_dir"]  # a local Ray instance of the sweep's own
    temp = engine["temp_dir"]
    _assert_none_left(temp, str(out))  # a killed driver takes its Ray instance with it

    resumed = subprocess.run(_cli("--resume", "--engine", "ray", "--workers", "1", "--out", str(out),
                                  "--no-progress"), capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "2 cells: 2 done, 0 failed" in resumed.stdout and "done*" in resumed.stdout
    events = read_events(out / "manifest.jsonl")
    assert [e["event"] for e in events].count("done") == 2  # every cell done exactly once
    assert [e["cell"] for e in events if e["event"] == "running"] == [CELLS[0], CELLS[1], CELLS[1]]
    assert _sweep_event(out)["todo"] == [CELLS[1]]  # the resume redid only the unfinished cell
    assert len(list((board / "results").glob("*/*/*.json"))) == 2
    finished = [p for p in (out / "runs").iterdir() if (p / "metrics.json").exists()]
    assert sorted(json.loads((p / "metrics.json").read_text())["estimator"] for p in finished) == \
        ["analytic", "latent-state"]
    _assert_same(_content(out, board), _content(local_root / "sw", local_root / "board"))
    _assert_none_left(temp, _sweep_event(out)["engine"]["temp_dir"], str(out))
