"""Write faults injected at every write site: ENOSPC, EIO and EACCES on run folders, the recording, a plugin's own files
in its work folder, checkpoints, result files, leaderboard tables and figures, the leaderboard lock, caches and the
sweep manifest; and a full disk under `empbench sweep`.

Each becomes one line naming the path, the stage and the fix, with exit status 2 and no traceback; nothing that looks
like a result is left (no metrics.json, landscape or result file of a failed run, no temporary file); the run's
error.json is there wherever it could be written; a cache that cannot be written is a warning, and the run completes.
The faults come from tests/data/sitecustomize_hooks/sitecustomize.py, in this process (monkeypatch) or, as
sitecustomize, in every process of a sweep.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from empbench.base.cache import ArrayCache, CacheWriteWarning
from empbench.base.errors import WRITE_FAULTS, WriteError
from empbench.cli import main
from empbench.contract.registry import get_plugins

DATA = Path(__file__).parent / "data"
PENDULUM_9 = str(DATA / "pendulum_9x9.xml")
HOOKS = DATA / "sitecustomize_hooks"
ERRNOS = (errno.ENOSPC, errno.EIO, errno.EACCES)
RESULT_LIKE = ("metrics.json", "landscape.npz", "landscape.png")



class Writer:
    """An estimator that writes its own files into the run's work folder while it fits, as a plugin may."""

    def __init__(self, scene, *, preset, seed, device):
        self.scene = scene

    def fit(self, context):
        from empbench.learning.checkpoints import write_tensors

        with open(Path(context.work_dir) / "notes.txt", "w") as f:
            f.write("what the fit saw\n")
        import torch

        write_tensors(Path(context.work_dir) / "model.safetensors", {"w": torch.zeros(3)})

    def evaluate(self, batch):
        return np.abs(batch.states).sum(axis=1)


@pytest.fixture()
def writer(monkeypatch, warm_cache, stub_figures):
    """The writer estimator registered, the warm cache, and figures stubbed (matplotlib is not what is tested)."""
    monkeypatch.setenv("EMPBENCH_CACHE", str(warm_cache))
    system = get_plugins()
    system._add_estimator("writer", Writer, plugin_name="faults-test", observation="state")
    yield
    system.estimators.pop("writer", None)


def _run(out: Path, board: Path):
    return CliRunner().invoke(main, ["run", "writer", PENDULUM_9, "--out", str(out), "--leaderboard", str(board),
                                     "--no-progress"])


def _error_line(result, code: int, stage: str, names: str) -> str:
    """The run's one line of error: exit 2, no traceback, the path, the stage, the errno and its fix."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, result.stderr
    (line,) = lines
    assert names in line and f"(stage: {stage})" in line, line
    assert f"[{errno.errorcode[code]}]" in line and WRITE_FAULTS[code] in line, line
    return line


def _no_temporaries(root: Path) -> None:
    left = [p for p in root.rglob("*") if p.name.endswith(".tmp")]
    assert not left, left


# site: the parts of the paths refused, the stage named, the file named in the message, and what must be left
SITES = {
    "writability probe": ((".probe-",), "setup", "board/results", "nothing"),  # --leaderboard's, checked first
    "staging folder": ((".partial",), "setup", ".partial", "nothing"),
    "recording": (("run.rrd",), "setup", "run.rrd", "nothing"),
    "plugin's own file in the work folder": (("notes.txt",), "fit", "notes.txt", "error.json"),
    "checkpoint": (("model.safetensors",), "fit", "model.safetensors", "error.json"),
    "landscape.npz": (("landscape.npz",), "score", "landscape.npz", "error.json"),
    "landscape.png": (("landscape.png",), "score", "landscape.png", "error.json"),
    "metrics.json": (("metrics.json",), "score", "metrics.json", "error.json"),
    "landscape.npz, then error.json": (("landscape.npz", "error.json"), "score", "landscape.npz", "partial"),
    "leaderboard lock": ((".empbench.lock",), "lock", ".empbench.lock", "run complete"),
    "leaderboard result file": (("/results/pendulum_9x9/",), "record", "default-seed0.json", "run complete"),
    "leaderboard table": (("pendulum_9x9.md",), "leaderboard", "pendulum_9x9.md", "recorded"),
    "leaderboard figure": (("pendulum_9x9.png",), "leaderboard", "pendulum_9x9.png", "recorded"),
}


@pytest.mark.parametrize("code", ERRNOS, ids=[errno.errorcode[c] for c in ERRNOS])
@pytest.mark.parametrize("site", list(SITES))
def test_a_refused_write_at_every_site_of_a_run_is_one_line_and_leaves_no_result(tmp_path, writer, refusing, site,
                                                                                  code):
    parts, stage, names, left = SITES[site]
    out, board = tmp_path / "out", tmp_path / "board"
    with refusing(code, *parts) as hits:
        result = _run(out, board)
    assert hits, f"no write to {parts} was refused: the site is not where the test expects it"
    line = _error_line(result, code, stage, names)
    folders = sorted(out.iterdir()) if out.is_dir() else []
    results = sorted((board / "results").rglob("*.json")) if (board / "results").is_dir() else []
    if left == "nothing":
        assert folders == [] and results == []
    elif left in ("error.json", "partial"):
        (folder,) = folders
        assert not any((folder / name).exists() for name in RESULT_LIKE)  # nothing that looks like a result
        if left == "error.json":
            assert not folder.name.startswith(".") and f"error.json is in {folder}" in line
            error = json.loads((folder / "error.json").read_text())
            assert error["stage"] == stage and names in error["error"] and error["estimator"] == "writer"
        else:
            assert folder.name.endswith(".partial") and not (folder / "error.json").exists()
            assert "error.json could not be written either" in line and "holds no result" in line
        assert results == []
    elif left == "run complete":  # the run folder is whole; the leaderboard has no row of it
        (folder,) = folders
        assert (folder / "metrics.json").is_file() and f"the run itself is complete in {folder}" in line
        assert results == []
    else:  # recorded: the result file is whole; the message says how to regenerate the tables
        (folder,) = folders
        assert (folder / "metrics.json").is_file() and len(results) == 1
        assert f"empbench leaderboard --dir {board}" in line
    _no_temporaries(tmp_path)


@pytest.mark.parametrize("code", ERRNOS, ids=[errno.errorcode[c] for c in ERRNOS])
def test_a_recording_whose_writer_fails_mid_run_fails_the_run_with_error_json(tmp_path, writer, code):
    import rerun as rr

    def flush(self, *, timeout_sec=1e38):  # as rerun-sdk 0.41's file sink fails when the disk fills
        raise RuntimeError(f"Failed to flush: Failed to write: {os.strerror(code)} (os error {code})")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rr.RecordingStream, "flush", flush)
        result = _run(tmp_path / "out", tmp_path / "board")
    line = _error_line(result, code, "fit", "run.rrd")
    (folder,) = sorted((tmp_path / "out").iterdir())
    assert json.loads((folder / "error.json").read_text())["stage"] == "fit" and "error.json is in" in line
    assert not any((folder / name).exists() for name in RESULT_LIKE)


def test_a_recording_is_not_started_on_a_nearly_full_disk(tmp_path, writer):
    """rerun-sdk 0.41's file sink can hang when the disk fills under it, so a recording needs MIN_FREE_BYTES free."""
    import empbench.viewing.recording as recording

    real = os.statvfs

    class Stat:
        def __init__(self, path):
            self._stat = real(path)
            self.f_frsize, self.f_bavail = 4096, 10  # 40 KiB free

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(recording.os, "statvfs", Stat)
        result = _run(tmp_path / "out", tmp_path / "board")
    line = _error_line(result, errno.ENOSPC, "setup", "run.rrd")
    assert "a recording needs 16 MiB" in line and list((tmp_path / "out").iterdir()) == []


def test_a_sink_that_dies_without_saying_why_is_diagnosed_from_the_free_space(tmp_path):
    import empbench.viewing.recording as recording

    rec = recording.Recording(tmp_path / "r.rrd", run_id="r")
    dead = RuntimeError("File-writer thread shut down prematurely")
    assert rec._sink_error(dead).errno == errno.EIO  # space left: the device failed
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(recording.os, "statvfs", lambda p: type("S", (), {"f_bavail": 0, "f_frsize": 4096})())
        assert rec._sink_error(dead).errno == errno.ENOSPC
    rec.close()


# ------------------------------------------------------------------------------------------------- caches
@pytest.mark.parametrize("code", ERRNOS, ids=[errno.errorcode[c] for c in ERRNOS])
def test_a_cache_that_cannot_be_written_warns_and_leaves_no_entry(tmp_path, refusing, code):
    cache = ArrayCache("encoders", root=tmp_path)
    with refusing(code, str(tmp_path)), pytest.warns(
            CacheWriteWarning, match=rf"computed but not cached: could not write {tmp_path}.*\(stage: cache\).*"
                                     rf"\[{errno.errorcode[code]}\].*EMPBENCH_CACHE"):
        assert cache.put("k", {"a": np.arange(3)}, {"m": 1}) is None
    assert cache.get("k") is None and not list(tmp_path.rglob("*.npz")) and not list(tmp_path.rglob("*.tmp"))
    # the sidecar failing after the arrays were written: the orphaned arrays are removed too
    with refusing(code, "k.json"), pytest.warns(CacheWriteWarning):
        cache.put("k", {"a": np.arange(3)})
    assert not list(tmp_path.rglob("k.*"))


def test_a_reference_cache_that_cannot_be_written_warns_and_the_run_completes(tmp_path, writer, monkeypatch,
                                                                             refusing):
    monkeypatch.setenv("EMPBENCH_CACHE", str(tmp_path / "cold"))  # the reference is computed, then not cached
    with refusing(errno.ENOSPC, "/reference/"), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(main, ["run", "writer", PENDULUM_9, "--out", str(tmp_path / "out"),
                                           "--no-progress"])
    assert result.exit_code == 0, result.output
    (folder,) = sorted((tmp_path / "out").iterdir())
    assert (folder / "metrics.json").is_file()
    messages = [str(w.message) for w in caught if issubclass(w.category, CacheWriteWarning)]
    assert len(messages) == 1 and "/reference/" in messages[0] and "[ENOSPC]" in messages[0]
    assert not list((tmp_path / "cold").rglob("*.npz"))


# ----------------------------------------------------------------------------------------------- sweeps
def test_the_sweep_manifest_refused_is_one_line_exit_2(tmp_path, monkeypatch, warm_cache, refusing):
    monkeypatch.setenv("EMPBENCH_CACHE", str(warm_cache))
    out = tmp_path / "sweep"
    with refusing(errno.EIO, "manifest.jsonl"):
        result = CliRunner().invoke(main, ["sweep", "--estimators", "analytic", "--envs", PENDULUM_9, "--out",
                                           str(out), "--no-progress"])
    _error_line(result, errno.EIO, "sweep manifest", "manifest.jsonl")
    assert not list(out.rglob("runs/*"))  # no cell was started


def _sweep_process(tmp_path: Path, refused: str, warm_cache: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "EMPBENCH_CACHE": str(warm_cache), "EMPBENCH_TEST_REFUSE": f"ENOSPC:{refused}",
           "PYTHONPATH": os.pathsep.join([str(HOOKS), *filter(None, [os.environ.get("PYTHONPATH")])]),
           "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "empbench.cli", "sweep", "--estimators", "analytic", "--envs",
                           PENDULUM_9, "--seeds", "0,1", "--workers", "1", "--out", str(tmp_path / "sweep"),
                           "--no-progress", *extra], capture_output=True, text=True, env=env, timeout=300)


def test_a_sweep_on_a_full_disk_is_one_line_and_exit_2(tmp_path, warm_cache):
    """A real sweep, its driver and cells in their own processes, on a folder that refuses every write (the driver's
    stop on a cell's full disk, and on a result file, is in tests/test_row_replacement.py)."""
    done = _sweep_process(tmp_path, str(tmp_path / "sweep"), warm_cache)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "[ENOSPC]" in lines[0] and WRITE_FAULTS[errno.ENOSPC] in lines[0], done.stderr
    assert "(stage: sweep setup)" in lines[0] and "pass --out a folder on another file system" in lines[0]
    assert not (tmp_path / "sweep" / "manifest.jsonl").exists()


# ----------------------------------------------------------------------------------------------- devices
def test_a_cuda_device_without_cuda_is_one_line(tmp_path):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    result = CliRunner().invoke(main, ["run", "latent-state", PENDULUM_9, "--preset", "tiny", "--device", "cuda",
                                       "--out", str(tmp_path), "--no-progress"])
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    (line,) = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert "--device 'cuda'" in line and "CPU-only build of torch" in line and "--device cpu" in line
    (folder,) = sorted(tmp_path.iterdir())
    assert json.loads((folder / "error.json").read_text())["stage"] == "build"


def test_write_error_is_an_os_error_with_its_path(tmp_path):
    exc = WriteError(tmp_path / "x", OSError(errno.EROFS, "Read-only file system"), stage="score")
    assert isinstance(exc, OSError) and exc.errno == errno.EROFS and exc.filename == str(tmp_path / "x")
    assert str(exc) == (f"could not write {tmp_path / 'x'} (stage: score): Read-only file system [EROFS]; the file "
                        "system is read-only")
