"""Faults injected on purpose: hanging and crashing plugins and estimators, hostile and damaged checkpoints,
pickle anywhere in the code, and a run killed with SIGKILL. Each is reported by name; nothing else breaks."""

from __future__ import annotations

import json
import os
import pickle
import re
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import numpy as np
import pytest

import empbench
from empbench.base.deadline import DeadlineExceeded, deadline
from empbench.contract.registry import PluginSystem, get_plugins
from empbench.learning.checkpoints import CheckpointError, read_tensors, write_tensors
from empbench.running.runner import EstimatorOutputError, RunConfig, run
from empbench.viewing.recording import read_recording

REPO = Path(__file__).resolve().parents[1]
PENDULUM_9 = Path(__file__).parent / "data" / "pendulum_9x9.xml"


class Scripted:
    """An estimator whose fit/evaluate misbehave as told (``behaviour`` set per test)."""

    behaviour = "ok"

    def __init__(self, scene, *, preset, seed, device):
        self.scene = scene

    def fit(self, context):
        if self.behaviour == "fit-raises":
            raise RuntimeError("fit exploded on purpose")
        if self.behaviour == "fit-hangs":
            time.sleep(3600)

    def evaluate(self, batch):
        n = len(batch)
        if self.behaviour == "evaluate-hangs":
            time.sleep(3600)
        if self.behaviour == "wrong-shape":
            return np.zeros((n, 2))
        if self.behaviour == "negative":
            return -np.ones(n)
        if self.behaviour == "strings":
            return ["a"] * n
        return np.ones(n)


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("faults-cache")


@pytest.fixture()
def scripted(shared_cache, monkeypatch):
    monkeypatch.setenv("EMPBENCH_CACHE", str(shared_cache))  # one reference for every case below
    system = get_plugins()
    system._add_estimator("scripted", Scripted, plugin_name="faults-test", observation="state")
    yield Scripted
    Scripted.behaviour = "ok"
    system.estimators.pop("scripted", None)


# ------------------------------------------------------------------------------------------- plugin faults
def _module(**hooks):
    mod = types.ModuleType("faulty")
    for name, fn in hooks.items():
        setattr(mod, name, empbench.hookimpl(fn))
    return mod


def test_a_hook_that_hangs_is_cut_off_and_reported_while_others_load(monkeypatch):
    monkeypatch.setenv("EMPBENCH_PLUGIN_TIMEOUT", "0.5")
    system = PluginSystem()

    def hangs(register):
        register("half-registered", Scripted)
        time.sleep(3600)

    t0 = time.monotonic()
    record = system.add_plugin(_module(register_estimators=hangs), name="sleepy")
    assert time.monotonic() - t0 < 30
    assert "did not finish within 0.5 s" in record.error and "sleepy" in record.error
    assert "half-registered" not in system.estimators  # its partial registration was rolled back
    ok = system.add_plugin(_module(register_estimators=lambda register: register("fine", Scripted)), name="fine")
    assert ok.error is None and "fine" in system.estimators
    assert set(system.failures) == {"sleepy"}


def test_a_plugin_whose_import_hangs_is_listed_as_failed_and_the_rest_load(tmp_path):
    dist = tmp_path / "hanging_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: hanging-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[empbench]\nhanging = hanging_plugin_mod\n")
    (tmp_path / "hanging_plugin_mod.py").write_text("import time\ntime.sleep(3600)\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "EMPBENCH_PLUGIN_TIMEOUT": "2"}
    out = subprocess.run([sys.executable, "-m", "empbench.cli", "plugins", "--json"], capture_output=True,
                         text=True, env=env, timeout=240)
    assert out.returncode == 0, out.stderr
    records = {r["name"]: r for r in json.loads(out.stdout)}
    assert "did not finish within 2 s" in records["hanging"]["error"]
    assert records["hanging"]["distribution"] == "hanging-plugin"
    assert all(records[n]["error"] is None for n in ("analytic", "reference", "scenes", "metrics"))


def test_deadlines_nest_and_restore_the_outer_one():
    with deadline(5, "outer") as enforced:
        assert enforced
        with deadline(0.2, "inner"):
            pass
        with pytest.raises(DeadlineExceeded, match="inner did not finish within 0.2 s"):
            with deadline(0.2, "inner"):
                time.sleep(2)
        remaining = __import__("signal").getitimer(__import__("signal").ITIMER_REAL)[0]
        assert 0 < remaining <= 5
    assert __import__("signal").getitimer(__import__("signal").ITIMER_REAL)[0] == 0


# ---------------------------------------------------------------------------------------- estimator faults
@pytest.mark.parametrize("behaviour, error, stage, expected", [
    ("fit-raises", RuntimeError, "fit", "fit exploded on purpose"),
    ("wrong-shape", EstimatorOutputError, "evaluate", "shape (81, 2)"),
    ("negative", EstimatorOutputError, "evaluate", "negative empowerment"),
    ("strings", EstimatorOutputError, "evaluate", "not an array of numbers"),
    ("fit-hangs", DeadlineExceeded, "fit", "did not finish within 1 s"),
    ("evaluate-hangs", DeadlineExceeded, "evaluate", "--timeout 1 s in all"),
])
def test_a_misbehaving_estimator_fails_its_run_with_error_json(tmp_path, scripted, behaviour, error, stage,
                                                               expected):
    scripted.behaviour = behaviour
    with pytest.raises(error, match=re.escape(expected)):
        run(RunConfig("scripted", str(PENDULUM_9), out=tmp_path, progress=False, timeout=1.0))
    (run_dir,) = list(tmp_path.iterdir())
    assert not run_dir.name.startswith(".") and not (run_dir / "metrics.json").exists()
    failure = json.loads((run_dir / "error.json").read_text())
    assert failure["stage"] == stage and expected in failure["error"] and failure["plugin"] == "faults-test"
    assert read_recording(run_dir / "run.rrd")  # the recording is closed and readable, holding the error log
    # the other estimators are unaffected, in the same process
    ok = run(RunConfig("analytic", str(PENDULUM_9), out=tmp_path / "after", progress=False))
    assert ok.metrics["metrics"]["spearman"] > 0.9


# ------------------------------------------------------------------------------------------- checkpoints
class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('pwned')",))


def test_a_hostile_pickle_checkpoint_is_refused_and_never_runs(tmp_path, pendulum):
    import torch

    marker = tmp_path / "MARKER"
    blob = pickle.dumps(_Payload(marker))
    for name in ("hostile.safetensors", "hostile.pt"):
        (tmp_path / name).write_bytes(blob)
    torch.save({"weights": _Payload(marker)}, tmp_path / "hostile_zip.pt")

    with pytest.raises(CheckpointError, match="hostile.safetensors"):
        read_tensors(tmp_path / "hostile.safetensors")
    from empbench_latent.estimator import LatentEstimator
    from empbench_variational.estimator import VariationalEstimator

    learned = (LatentEstimator(pendulum, preset="tiny", seed=0, observation="state"),
               VariationalEstimator(pendulum, preset="tiny", seed=0, observation="state"))
    for est in learned:
        for name in ("hostile.safetensors", "hostile.pt", "hostile_zip.pt"):
            with pytest.raises(CheckpointError, match="never unpickles"):
                est.load_checkpoint(tmp_path / name)
    # even torch's own loader, in the only mode empbench would ever allow, refuses it
    with pytest.raises(pickle.UnpicklingError):
        torch.load(tmp_path / "hostile_zip.pt", weights_only=True)
    assert not marker.exists()
    # and the payload is live: unpickling it for real does write the marker (so the checks above mean something)
    live = tmp_path / "LIVE"
    pickle.loads(pickle.dumps(_Payload(live)))
    assert live.read_text() == "pwned"


def test_a_truncated_checkpoint_names_the_file(tmp_path):
    import torch

    path = write_tensors(tmp_path / "ok.safetensors", {"w": torch.arange(1000.0)}, {"estimator": "x"})
    tensors, meta = read_tensors(path)
    assert torch.equal(tensors["w"], torch.arange(1000.0)) and meta == {"estimator": "x"}
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(CheckpointError, match="cut.safetensors.*truncated"):
        read_tensors(cut)
    empty = tmp_path / "empty.safetensors"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty.safetensors"):
        read_tensors(empty)


FORBIDDEN = {
    r"\bimport\s+(c?pickle|dill|cloudpickle|joblib)\b": "pickle-family import",
    r"\bfrom\s+(c?pickle|dill|cloudpickle|joblib)\b": "pickle-family import",
    r"allow_pickle\s*=\s*True": "numpy pickle loading",
    r"torch\.load\((?![^)]*weights_only\s*=\s*True)": "torch.load without weights_only=True",
    r"\b(PPO|BaseAlgorithm|OnPolicyAlgorithm)\.load\(": "stable-baselines3 load (cloudpickle inside)",
    r"\bload_from_zip_file\(": "stable-baselines3 zip loading (cloudpickle inside)",
}


def test_no_pickle_based_loading_anywhere_in_the_code():
    sources = [p for p in (REPO / "empbench").rglob("*.py")] + [p for p in (REPO / "plugins").rglob("*.py")]
    assert len(sources) > 20
    hits = []
    for path in sources:
        text = path.read_text()
        for pattern, what in FORBIDDEN.items():
            for m in re.finditer(pattern, text):
                line = text[: m.start()].count("\n") + 1
                hits.append(f"{path.relative_to(REPO)}:{line}: {what}")
    assert not hits, "pickle-based loading found:\n" + "\n".join(hits)


# ------------------------------------------------------------------------------------------ killed runs
SLOW_PLUGIN = '''
import time
import numpy as np
import empbench


class Slow:
    def __init__(self, scene, *, preset, seed, device):
        pass

    def fit(self, context):
        for step in range(10_000):
            context.recorder.log_scalars(step, {"loss": 1.0 / (step + 1)})
            if step == 20:
                context.recorder.flush()
                open(context.work_dir / "FLUSHED", "w").close()
            time.sleep(0.01 if step < 20 else 1.0)

    def evaluate(self, batch):
        return np.ones(len(batch))


@empbench.hookimpl
def register_estimators(register):
    register("slow", Slow, observation="state")
'''


def test_a_run_killed_with_sigkill_leaves_a_readable_recording_and_no_result(tmp_path):
    dist = tmp_path / "site" / "slow_plugin-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: slow-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[empbench]\nslow = slow_plugin_mod\n")
    (tmp_path / "site" / "slow_plugin_mod.py").write_text(textwrap.dedent(SLOW_PLUGIN))
    out = tmp_path / "runs"
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    child = subprocess.Popen([sys.executable, "-m", "empbench.cli", "run", "slow", str(PENDULUM_9), "--out",
                              str(out), "--no-progress"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline_at = time.monotonic() + 180
        while not list(out.glob(".*.partial/work/FLUSHED")):
            assert child.poll() is None, child.communicate()[1].decode()[-2000:]
            assert time.monotonic() < deadline_at, "the child never reached its flush"
            time.sleep(0.1)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    (staging,) = list(out.iterdir())
    assert staging.name.startswith(".") and staging.name.endswith(".partial")  # never renamed into a result
    assert not (staging / "metrics.json").exists()
    entities = read_recording(staging / "run.rrd")
    losses = [row for path, rows in entities.items() if path.endswith("train/loss") for row in rows]
    assert len(losses) >= 21  # everything up to the last flush is there
