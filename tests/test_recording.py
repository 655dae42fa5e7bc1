"""Tests for empbench.viewing.recording: real .rrd files written, read back with rerun's RrdReader, verified by the
CLI."""

from __future__ import annotations

import inspect
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings

import matplotlib
import numpy as np
import pytest

from empbench.contract.estimator import Recorder
from empbench.viewing import recording
from empbench.viewing.recording import Recording, read_recording, rerun_command

NX, NY = 7, 5
AXES = (np.linspace(-np.pi, np.pi, NX), np.linspace(-8.0, 8.0, NY))
LABELS = ("theta", "theta_dot")


def _rerun_binary() -> str | None:
    exe = recording._bundled_binary()
    return str(exe) if exe is not None else shutil.which("rerun")


def _landscape() -> tuple[np.ndarray, np.ndarray]:
    values = np.add.outer(np.arange(NX) * 0.1, np.arange(NY) * 0.01) + 1.0
    values[1, NY - 1] = 5.0  # unique maximum: second column, top row of the picture
    values[NX - 1, 0] = 0.0  # unique minimum: last column, bottom row
    values[3, 2] = np.nan  # a non-finite cell (grey)
    mask = np.ones((NX, NY), dtype=bool)
    mask[0, 0] = False  # masked cell: first column, bottom row
    return values, mask


def _scalars(step: int) -> dict[str, float]:
    return {"loss": 1.0 / (step + 1), "recon/obs": 2.0 * step, "bad": float("nan") if step % 2 else float("inf")}


STEPS = (0, 1, 5, 10)


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Recording, dict[str, list]]:
    path = tmp_path_factory.mktemp("rec") / "deep" / "er" / "run.rrd"  # parent folders do not exist yet
    values, mask = _landscape()
    with Recording(path, run_id="pendulum-latent-seed0", description="a *test* run") as rec:
        for step in STEPS:
            rec.log_scalars(step, _scalars(step))
        rec.log_scalars(3, {"lr": 1e-3}, prefix="opt")
        rec.log_image("obs/rgb", np.full((6, 4, 3), 200, dtype=np.uint8))
        rec.log_image("obs/gray", np.arange(12, dtype=np.uint8).reshape(3, 4, 1))
        rec.log_image("obs/float", np.full((2, 3), 1.0))
        rec.log_landscape("estimate", values, axes=AXES, labels=LABELS, mask=mask)
        error = np.linspace(-3.0, 1.0, NX * NY).reshape(NX, NY)
        error[2, 2] = 0.0
        rec.log_landscape("error", error, axes=AXES, labels=LABELS, signed=True)
        traj = np.array([[AXES[0][0], AXES[1][-1]], [0.0, 0.0], [AXES[0][-1], AXES[1][0]],
                         [-3.0, 0.0],  # jump across the wrapped angle: breaks the strip
                         [-2.9, 0.5]])
        rec.log_trajectory("swing", traj, axes=AXES, landscape="estimate")
        rec.log_trajectory("free", traj[:2], axes=AXES)
        rec.log_metrics({"spearman": 0.83, "argmax_error": 0.25, "broken": float("nan"), "seed": 0,
                         "note": "cpu preset"})
        rec.log_text("training done", level="warning")
    return path, rec, read_recording(path)


def test_parent_dirs_and_file_written(written):
    path, rec, _ = written
    assert path.is_file() and path.stat().st_size > 0
    assert rec.path == path
    assert rec.closed


def test_entity_paths(written):
    _, _, data = written
    expected = {
        "train/loss", "train/recon/obs", "opt/lr", "obs/rgb", "obs/gray", "obs/float",
        "landscape/estimate/image", "landscape/estimate/values", "landscape/estimate/axes",
        "landscape/error/image", "landscape/error/values", "landscape/error/axes",
        "landscape/estimate/image/swing", "trajectories/free",
        "metrics/spearman", "metrics/argmax_error", "metrics/seed", "summary", "log", "description",
    }
    assert expected <= set(data), expected - set(data)
    assert "train/bad" not in data  # only non-finite values were logged there
    assert "metrics/broken" not in data and "metrics/note" not in data


def test_training_scalars_round_trip(written):
    _, rec, data = written
    for name in ("loss", "recon/obs"):
        rows = data[f"train/{name}"]
        assert [r["step"] for r in rows] == list(STEPS)
        assert all(not r["static"] for r in rows)
        got = [float(r["Scalars:scalars"][0]) for r in rows]
        assert got == pytest.approx([_scalars(s)[name] for s in STEPS])
    assert [r["step"] for r in data["opt/lr"]] == [3]
    assert rec.skipped_nonfinite == len(STEPS) + 1  # one "bad" per step, plus the nan metric


def test_images_round_trip(written):
    _, _, data = written
    rgb = data["obs/rgb"][0]
    assert rgb["static"]
    assert rgb["image"].shape == (6, 4, 3) and (rgb["image"] == 200).all()
    np.testing.assert_array_equal(data["obs/gray"][0]["image"], np.arange(12, dtype=np.uint8).reshape(3, 4))
    assert (data["obs/float"][0]["image"] == 255).all()


def test_landscape_values_and_picture(written):
    _, _, data = written
    values, _ = _landscape()
    tensor = data["landscape/estimate/values"][0]
    assert tensor["static"]
    np.testing.assert_array_equal(tensor["Tensor:data"], values)  # nan compares equal here
    assert tensor["Tensor:names"] == list(LABELS)

    pic = data["landscape/estimate/image"][0]["image"]
    assert pic.shape == (NY, NX, 3)  # rows = y, columns = x
    viridis = matplotlib.colormaps["viridis"]
    top = np.array(viridis(1.0, bytes=True)[:3])
    bottom = np.array(viridis(0.0, bytes=True)[:3])
    np.testing.assert_array_equal(pic[0, 1], top)  # max at x index 1, largest y -> top row
    np.testing.assert_array_equal(pic[NY - 1, NX - 1], bottom)  # min at last x, smallest y -> bottom row
    np.testing.assert_array_equal(pic[NY - 1, 0], recording.MASK_GREY)  # masked cell
    np.testing.assert_array_equal(pic[NY - 1 - 2, 3], recording.MASK_GREY)  # nan cell
    assert (pic != np.array(recording.MASK_GREY)).any(axis=-1).sum() == NX * NY - 2

    doc = data["landscape/estimate/axes"][0]["TextDocument:text"][0]
    for needle in ("theta", "theta_dot", "nats", "-3.14159", "3.14159", "-8", "[0, 5]", "viridis"):
        assert needle in doc, needle


def test_signed_landscape_is_centred_at_zero(written):
    _, _, data = written
    pic = data["landscape/error/image"][0]["image"]
    centre = np.array(matplotlib.colormaps[recording.SIGNED_CMAP](0.5, bytes=True)[:3])
    np.testing.assert_array_equal(pic[NY - 1 - 2, 2], centre)  # the zero cell gets the middle colour
    lowest = np.array(matplotlib.colormaps[recording.SIGNED_CMAP](0.0, bytes=True)[:3])
    np.testing.assert_array_equal(pic[NY - 1, 0], lowest)  # -3 at (0, 0) is the end of the symmetric range
    doc = data["landscape/error/axes"][0]["TextDocument:text"][0]
    assert "[-3, 3]" in doc and "centred at 0" in doc


def test_trajectory_in_image_pixels(written):
    _, _, data = written
    row = data["landscape/estimate/image/swing"][0]
    pos = row["Points2D:positions"]
    assert pos.shape == (5, 2)
    np.testing.assert_allclose(pos[0], [0.5, 0.5], atol=1e-5)  # (min x, max y) -> centre of top-left pixel
    np.testing.assert_allclose(pos[1], [NX / 2, NY / 2], atol=1e-5)
    np.testing.assert_allclose(pos[2], [NX - 0.5, NY - 0.5], atol=1e-5)  # (max x, min y) -> bottom-right
    strips = row["LineStrips2D:strips"]
    assert [len(s) for s in strips] == [3, 2]  # broken at the wrap-around jump
    free = data["trajectories/free"][0]["Points2D:positions"]
    np.testing.assert_allclose(free, pos[:2], atol=1e-5)


def test_metrics_summary_and_text(written):
    _, _, data = written
    spearman = data["metrics/spearman"][0]
    assert spearman["static"] and float(spearman["Scalars:scalars"][0]) == pytest.approx(0.83)
    assert float(data["metrics/seed"][0]["Scalars:scalars"][0]) == 0.0
    summary = data["summary"][0]["TextDocument:text"][0]
    for needle in ("| spearman | 0.83 |", "| argmax_error | 0.25 |", "| broken | nan |", "| note | cpu preset |",
                   "pendulum-latent-seed0", "nats"):
        assert needle in summary, needle
    log = data["log"][0]
    assert log["TextLog:text"] == ["training done"] and log["TextLog:level"] == ["WARNING"]
    assert data["description"][0]["TextDocument:text"] == ["a *test* run"]


def test_blueprint_is_stored(written):
    from rerun.chunk import RrdReader

    path, rec, _ = written
    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1
    [store] = reader.recordings()
    assert store.application_id == "empbench" and store.recording_id == rec.recording_id


def test_rerun_cli_verifies_files(written, tmp_path):
    exe = _rerun_binary()
    if exe is None:
        pytest.skip("rerun CLI binary not found")
    minimal = tmp_path / "minimal.rrd"  # blueprint views whose entities never arrive must not break it
    with Recording(minimal, run_id="minimal") as rec:
        rec.log_scalars(0, {"loss": 1.0})
    result = subprocess.run([exe, "rrd", "verify", str(written[0]), str(minimal)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_two_recordings_in_one_process(tmp_path):
    a = Recording(tmp_path / "a.rrd", run_id="a")
    b = Recording(tmp_path / "b.rrd", run_id="b")
    for step in range(3):
        a.log_scalars(step, {"loss": float(step)})
        b.log_scalars(step, {"loss": 100.0 + step})
    b.log_text("only in b")
    a.close()
    b.close()
    da, db = read_recording(a.path), read_recording(b.path)
    assert [float(r["Scalars:scalars"][0]) for r in da["train/loss"]] == [0.0, 1.0, 2.0]
    assert [float(r["Scalars:scalars"][0]) for r in db["train/loss"]] == [100.0, 101.0, 102.0]
    assert "log" in db and "log" not in da
    assert a.recording_id != b.recording_id


def test_close_is_idempotent_and_final(tmp_path):
    rec = Recording(tmp_path / "c.rrd", run_id="c")
    rec.log_scalars(0, {"x": 1.0})
    rec.close()
    rec.close()
    rec.flush()  # harmless after close
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_scalars(1, {"x": 2.0})
    assert [r["step"] for r in read_recording(rec.path)["train/x"]] == [0]


def test_bad_inputs_are_rejected(tmp_path):
    with Recording(tmp_path / "d.rrd", run_id="d") as rec:
        with pytest.raises(ValueError, match="shape"):
            rec.log_landscape("estimate", np.zeros((NY, NX)), axes=AXES, labels=LABELS)
        with pytest.raises(ValueError, match="mask"):
            rec.log_landscape("estimate", np.zeros((NX, NY)), axes=AXES, labels=LABELS, mask=np.ones((2, 2)))
        with pytest.raises(ValueError):
            rec.log_image("obs", np.zeros((4, 4, 6), dtype=np.uint8))
        with pytest.raises(ValueError):
            rec.log_trajectory("t", np.zeros((4, 3)), axes=AXES)
        with pytest.raises(TypeError):
            rec.log_scalars(0, {"x": "not a number"})


def test_satisfies_recorder_protocol():
    for name in ("log_scalars", "log_image"):
        assert inspect.signature(getattr(Recording, name)).parameters.keys() == \
            inspect.signature(getattr(Recorder, name)).parameters.keys()
    assert inspect.signature(Recording.log_scalars).parameters["prefix"].default == "train"


def test_killed_process_leaves_readable_file(tmp_path):
    path = tmp_path / "killed.rrd"
    script = tmp_path / "child.py"
    # The child flushes, logs more, then SIGKILLs itself at once: without a real flush the batcher would
    # still hold the first scalars and nothing would reach the file.
    script.write_text(textwrap.dedent("""
        import os, signal, sys
        from empbench.viewing.recording import Recording
        rec = Recording(sys.argv[1], run_id="killed")
        for step in range(5):
            rec.log_scalars(step, {"loss": 10.0 - step})
        rec.flush()
        print("FLUSHED", flush=True)
        for step in range(5, 8):
            rec.log_scalars(step, {"loss": 10.0 - step})  # not flushed: may or may not survive
        os.kill(os.getpid(), signal.SIGKILL)
    """))
    child = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=60)
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert child.stdout.strip() == "FLUSHED"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # read_recording handles the missing footer quietly
        data = read_recording(path)
    rows = data["train/loss"]
    assert [r["step"] for r in rows][:5] == [0, 1, 2, 3, 4]
    assert [float(r["Scalars:scalars"][0]) for r in rows][:5] == [10.0, 9.0, 8.0, 7.0, 6.0]
    exe = _rerun_binary()
    if exe is not None:  # no footer (never closed), but the chunks themselves are intact
        result = subprocess.run([exe, "rrd", "verify", "--check-footers", "false", str(path)],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stdout + result.stderr


def test_rerun_command_and_viewer(tmp_path, monkeypatch):
    path = tmp_path / "v.rrd"
    cmd = rerun_command(path)
    assert cmd[-1] == str(path)
    assert os.path.basename(cmd[0]).startswith("rerun") or cmd[1:3] == ["-m", "rerun"]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert recording.open_in_viewer(path) is False
    spawned: list[list[str]] = []
    monkeypatch.setattr(recording.subprocess, "Popen", lambda args, **kw: spawned.append(args))
    monkeypatch.setenv("DISPLAY", ":0")
    assert recording.open_in_viewer(path) is True
    assert spawned == [cmd]


def test_layouts_have_their_own_application_id(tmp_path):
    from rerun.chunk import RrdReader

    from empbench.viewing.recording import Layout

    with Recording(tmp_path / "rl.rrd", run_id="rl", layout="rl") as rec:
        rec.log_trajectory("eval-0", np.array([[0.0, 0.0], [1.0, 1.0]]), axes=(np.arange(3.0), np.arange(3.0)),
                           landscape="estimate")
    [store] = RrdReader(tmp_path / "rl.rrd").recordings()
    assert store.application_id == "empbench-rl"
    assert "landscape/estimate/image/eval-0" in read_recording(tmp_path / "rl.rrd")
    with pytest.raises(ValueError, match="layout"):
        Layout("nonsense")
