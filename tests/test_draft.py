"""Drafting a channel for models that have none (empbench.sim.draft, `empbench scene draft`, `empbench run ...
gymnasium:ID`): real Gymnasium models, the real reference, real runs."""

from __future__ import annotations

import json
import math

import gymnasium
import mujoco
import numpy as np
import pytest
from click.testing import CliRunner

from empbench.base.errors import EmpbenchError
from empbench.cli import main
from empbench.contract.registry import get_plugins
from empbench.contract.scene import Scene
from empbench.contract.spec import ChannelSpecError
from empbench.maths import alphabets
from empbench.rl.gym_reward import EmpowermentReward, scene_of
from empbench.rl.sources import make_source
from empbench.running.runner import reference_estimator
from empbench.sim.draft import draft
from empbench.sim.envs import PixelRenderer

BUDGET = 4.0  # seconds of reference a test draft may cost: small grids


@pytest.fixture(scope="module", params=["InvertedPendulum-v5", "Reacher-v5"])
def drafted(request):
    env = gymnasium.make(request.param)
    yield request.param, env, draft(f"gymnasium:{request.param}", budget=BUDGET)
    env.close()


def test_the_draft_reads_the_env(drafted):
    env_id, env, d = drafted
    base = env.unwrapped
    scene = d.scene()
    assert scene.spec.control_dt == pytest.approx(base.frame_skip * base.model.opt.timestep)
    limited = base.model.actuator_ctrllimited.astype(bool)
    assert np.allclose(np.asarray(scene.spec.action_low)[limited], base.model.actuator_ctrlrange[limited, 0])
    assert np.allclose(np.asarray(scene.spec.action_high)[limited], base.model.actuator_ctrlrange[limited, 1])
    # every state component is a joint the actions move: Reacher's target joints are left out, and said so
    joints = {c.joint for c in scene.spec.state}
    if env_id == "Reacher-v5":
        assert joints == {"joint0", "joint1"} and "target_x" in d.notes["state"]
    for c in scene.spec.state:
        j = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_JOINT, c.joint)
        unlimited_hinge = (scene.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and not scene.model.jnt_limited[j])
        i = scene.spec.state_labels.index(c.label)
        assert bool(scene.spec.state_wrap[i]) == (unlimited_hinge and c.kind == "pos")
    # the grid varies in two coordinates, within the reset box; the episode length is the env's
    assert len(scene.grid().varying) == 2
    assert scene.spec.episode_steps == env.spec.max_episode_steps
    # every field carries its reason, and the written file is the same channel
    explained_elsewhere = {"grid_low", "grid_high", "grid_mask", "action_high", "reset_high", "alphabet_hold"}
    assert set(d.channel) - explained_elsewhere <= set(d.notes)
    for field in ("state_scale", "grid_low", "grid_high", "reset_low", "start"):
        assert np.allclose(np.asarray(d.channel[field]), scene.channel_fields[field], rtol=1e-5, atol=1e-6)
    assert d.mjcf().count("<!--") >= len(d.notes)


def test_the_drafted_camera_sees_the_bodies_move(drafted):
    _, _, d = drafted
    scene = d.scene()
    grid = scene.grid()
    poses = grid.points[[0, len(grid.points) // 3]]  # two poses apart on both varying coordinates
    with PixelRenderer(scene) as renderer:
        frames = renderer.render(poses).astype(float)
    assert frames.std() > 0  # not a blank frame
    changed = np.abs(frames[0] - frames[1]).max(axis=-1) > 10
    assert changed.mean() > 0.005  # the moving bodies are in the picture: two poses look different


def test_analytic_and_a_small_reference_on_the_draft(drafted):
    _, _, d = drafted
    scene = d.scene()
    grid = scene.grid()
    info = get_plugins().estimator("analytic")
    estimator = info.build(scene, preset=None, seed=0)
    from empbench.contract.estimator import StateBatch

    points = grid.points[:: max(1, len(grid.points) // 6)][:6]
    values = np.asarray(estimator.evaluate(StateBatch.from_states(scene, points)))
    assert values.shape == (len(points),) and np.all(np.isfinite(values)) and np.all(values > 0)
    ref = reference_estimator(scene)
    cost = ref.cost_estimate(grid)
    # what the estimate multiplies; its seconds are a measurement, which depends on the machine's load
    assert cost.per_state > 0 and cost.states == int(grid.mask.sum())
    assert cost.sequences == alphabets.sequence_count(scene, ref.levels)
    from empbench_reference.compute import reference_landscape

    land = reference_landscape(scene, points[:3], levels=ref.levels, progress=False)
    assert np.all(land.lower <= land.value + 1e-9) and np.all(land.value <= land.upper + 1e-9)
    assert np.all(land.value > 0)


def test_the_drafted_scene_drives_the_gymnasium_reward(drafted):
    env_id, _, d = drafted
    scene = d.scene()
    env = gymnasium.make(env_id)
    info = get_plugins().estimator("analytic")
    source = make_source("direct", info.build(scene, preset=None, seed=0), info, scene)
    wrapped = EmpowermentReward(env, source, beta=0.1, scene=scene)
    plain = gymnasium.make(env_id)
    wrapped.reset(seed=0)
    plain.reset(seed=0)
    action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    for _ in range(3):
        _, reward, _, _, step_info = wrapped.step(action)
        _, r_plain, *_ = plain.step(action)
        assert step_info["empowerment"] > 0
        assert reward == pytest.approx(r_plain + 0.1 * step_info["empowerment"])
    wrapped.close()
    plain.close()


def test_a_gymnasium_env_without_a_channel_says_how_to_draft_one():
    with pytest.raises(ChannelSpecError, match=r"load_scene\('gymnasium:InvertedPendulum-v5'\)"):
        scene_of(gymnasium.make("InvertedPendulum-v5"))


def test_half_cheetah_drafts_runs_analytic_and_the_reference_refuses_it():
    d = draft("gymnasium:HalfCheetah-v5", budget=BUDGET)
    scene = d.scene()
    assert scene.nu == 6 and scene.state_dim == 18
    assert "refuses" in d.notes["grid_shape"]
    with pytest.raises(EmpbenchError, match="18 dimensions"):
        reference_estimator(scene)
    info = get_plugins().estimator("analytic")
    from empbench.contract.estimator import StateBatch

    values = info.build(scene, preset=None, seed=0).evaluate(StateBatch.from_states(scene, scene.grid().points[:2]))
    assert np.all(np.isfinite(values)) and np.all(np.asarray(values) > 0)


def test_scene_draft_writes_a_file_that_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "pendulum.xml"
    cli = CliRunner()
    first = cli.invoke(main, ["scene", "draft", "gymnasium:InvertedPendulum-v5", "-o", str(out),
                              "--reference-budget", str(BUDGET)])
    assert first.exit_code == 0, first.output
    assert "control_dt: the env's frame_skip" in first.output and out.is_file()
    written = out.read_text()
    again = cli.invoke(main, ["scene", "draft", "gymnasium:InvertedPendulum-v5", "-o", str(out)])
    assert again.exit_code == 2 and "--force" in again.output and out.read_text() == written  # nothing lost
    ran = cli.invoke(main, ["run", "analytic", str(out), "--out", str(tmp_path / "runs"), "--no-progress"])
    assert ran.exit_code == 0, ran.output
    assert "reference:" in ran.output and "spearman" in ran.output


def test_run_accepts_an_id_keeps_the_draft_and_bounds_the_reference(tmp_path):
    cli = CliRunner()
    runs = tmp_path / "runs"
    refused = cli.invoke(main, ["run", "analytic", "gymnasium:InvertedPendulum-v5", "--out", str(runs),
                                "--reference-budget", "0.001", "--no-progress"])
    assert refused.exit_code == 2 and "over --reference-budget 0.001 s" in refused.output
    assert "alphabet_levels" in refused.output and "--no-reference" in refused.output
    assert not runs.exists() or not any(p.name.endswith("seed0") for p in runs.iterdir())
    plain = cli.invoke(main, ["run", "analytic", "gymnasium:InvertedPendulum-v5", "--out", str(runs),
                              "--no-reference", "--no-progress"])
    assert plain.exit_code == 0, plain.output
    assert "drafted" in plain.output and "no scores (--no-reference)" in plain.output
    (run_dir,) = [p for p in runs.iterdir() if p.is_dir()]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["metrics"] == {} and metrics["reference"]["computed"] is False
    assert metrics["scene"]["drafted_from"] == "gymnasium:InvertedPendulum-v5"
    kept = Scene.from_xml_path(run_dir / "scene.xml")  # the drafted channel, as the run used it
    assert kept.content_hash == metrics["scene_hash"]
    assert (run_dir / "landscape.png").is_file() and (run_dir / "landscape.pdf").is_file()
    with np.load(run_dir / "landscape.npz") as npz:
        assert "reference" not in npz.files and np.isfinite(npz["estimate"]).all()
    both = cli.invoke(main, ["run", "analytic", "pendulum", "--no-reference", "--leaderboard", str(tmp_path / "lb")])
    assert both.exit_code == 2 and "--no-reference" in both.output


def test_a_one_dimensional_landscape_is_a_line_plot(tmp_path):
    from empbench.sim.scenes import builtin_xml_path
    from empbench.viewing.recording import read_recording

    xml = builtin_xml_path("pendulum").read_text()
    path = tmp_path / "pendulum_1d.xml"
    path.write_text(xml.replace('name="empbench:grid_shape" data="21 21"', 'name="empbench:grid_shape" data="15 1"'))
    result = CliRunner().invoke(main, ["run", "analytic", str(path), "--out", str(tmp_path / "runs"),
                                       "--no-progress"])
    assert result.exit_code == 0, result.output
    (run_dir,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    import matplotlib.image

    png = matplotlib.image.imread(run_dir / "landscape.png")[..., :3]
    estimate_blue = np.array([0x00, 0x72, 0xB2]) / 255
    assert (np.abs(png - estimate_blue).sum(axis=-1) < 0.05).sum() > 50  # the estimate's line is drawn
    rows = read_recording(run_dir / "run.rrd")
    for name in ("estimate", "reference", "error"):
        (chart,) = rows[f"landscape/{name}/profile"]
        assert any(k.startswith("BarChart") for k in chart)
    values = rows["landscape/estimate/values"][0]["Tensor:data"]
    assert np.asarray(values).size == 15 and math.isfinite(float(np.asarray(values).ravel()[0]))
