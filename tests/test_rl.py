"""Empowerment as intrinsic reward: reward sources, the VecEnv wrapper (terminal states!), PPO runs from the CLI,
the downstream leaderboard. Tiny configurations only (a few hundred PPO steps)."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from empbench.cli import main
from empbench.contract.estimator import StateBatch
from empbench.contract.registry import get_plugins
from empbench.rl.leaderboard import regenerate_downstream
from empbench.rl.sources import DirectSource, LookupSource
from empbench.rl.tasks import Episode, SwingUp, TunnelSafety
from empbench.rl.train import RLConfig, beta_label, train
from empbench.rl.wrapper import EmpowermentReward
from empbench.running.records import rl_records
from empbench.sim.envs import EmpowermentEnv, PixelRenderer
from empbench.sim.scenes import load_scene
from empbench.viewing.recording import read_recording

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def small_pendulum(data_dir):
    return load_scene(str(data_dir / "pendulum_9x9.xml"))


def _analytic(scene):
    info = get_plugins().estimator("analytic")
    return info.build(scene), info


# ------------------------------------------------------------------------------------------------- sources
def test_lookup_matches_the_estimator_on_its_grid_and_wraps_angles(small_pendulum):
    est, info = _analytic(small_pendulum)
    lookup = LookupSource.build(est, info, small_pendulum, refine=2)
    assert lookup.grid.shape == (17, 17)
    pts = lookup.grid.points[::7]
    direct = est.evaluate(StateBatch.from_states(small_pendulum, pts.copy()))
    np.testing.assert_allclose(lookup.values(states=pts), direct, rtol=1e-9, atol=1e-12)
    # between grid points: bounded by the neighbouring values (multilinear)
    mid = (lookup.grid.points[0] + lookup.grid.points[18]) / 2
    v = lookup.values(states=mid[None])[0]
    corners = lookup.table[:2, :2]
    assert corners.min() - 1e-12 <= v <= corners.max() + 1e-12
    # an angle beyond pi is the same state as one just above -pi; velocities beyond the grid are clamped
    a = lookup.values(states=np.array([[np.pi + 0.2, 1.0], [0.3, 50.0]]))
    b = lookup.values(states=np.array([[-np.pi + 0.2, 1.0], [0.3, 8.0]]))
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert lookup.describe()["reward_source"] == "lookup"


def test_lookup_fills_masked_cells_from_neighbours(tunnel):
    est, info = _analytic(tunnel)
    lookup = LookupSource.build(est, info, tunnel, grid=tunnel.grid((8, 8)))
    assert np.isnan(lookup.raw).any() and np.isfinite(lookup.table).all()
    # a free state right next to a wall gets a finite value
    assert np.isfinite(lookup.values(states=np.array([[0.0, 5.9], [6.0, 0.0]]))).all()


# ------------------------------------------------------------------------------------------------ wrapper
def _venv(scene, n, *, episode_steps, obs="state"):
    def make():
        env = EmpowermentEnv(scene, obs=obs, reset="start")
        return Monitor(gymnasium.wrappers.TimeLimit(env, max_episode_steps=episode_steps))

    return DummyVecEnv([make for _ in range(n)])


def test_terminal_step_is_rewarded_for_the_terminal_state_not_the_reset_one(small_pendulum):
    est, info = _analytic(small_pendulum)
    source = DirectSource(est, info, small_pendulum)
    beta = 0.5
    venv = EmpowermentReward(_venv(small_pendulum, 2, episode_steps=3), source, beta=beta, scene=small_pendulum)
    obs0 = venv.reset()
    action = np.array([[1.0], [-1.0]], dtype=np.float32)
    for _ in range(3):
        obs, rewards, dones, infos = venv.step(action)
    assert dones.all()
    np.testing.assert_allclose(obs, obs0)  # the envs were reset: obs is the new episode's hanging start
    terminal = np.stack([i["terminal_observation"] for i in infos]).astype(np.float64) * small_pendulum.spec.state_scale
    e_terminal = est.evaluate(StateBatch.from_states(small_pendulum, terminal))
    e_reset = est.evaluate(StateBatch.from_states(small_pendulum, np.array([small_pendulum.spec.start] * 2)))
    assert np.all(np.abs(e_terminal - e_reset) > 1e-3)  # the case where using the reset state would be wrong
    got = np.array([i["empowerment"] for i in infos])
    np.testing.assert_allclose(got, e_terminal, rtol=1e-5)
    np.testing.assert_allclose(rewards, beta * e_terminal, rtol=1e-5)
    for i in infos:
        assert i["reward_extrinsic"] == 0.0 and np.isfinite(i["reward_intrinsic"]) and i["reward_intrinsic"] > 0
        assert i["episode"]["r"] == 0.0  # Monitor's episode return stays extrinsic
        assert i["episode_intrinsic"]["l"] == 3 and i["episode_intrinsic"]["r"] > 0
    venv.close()


def test_circular_observations_earn_the_rewards_of_the_states_they_show(small_pendulum):
    """With (cos, sin) observations the wrapper takes the reached states from info, terminal steps included: the
    rewards equal those of the same actions under wrapped-state observations."""
    est, info = _analytic(small_pendulum)
    source = DirectSource(est, info, small_pendulum)
    rewards = {}
    for obs in ("state", "circular"):
        venv = EmpowermentReward(_venv(small_pendulum, 2, episode_steps=3, obs=obs), source, beta=0.5,
                                 scene=small_pendulum, obs=obs)
        venv.reset()
        got = []
        for action in ([[1.0], [-1.0]], [[0.5], [1.0]], [[-1.0], [0.2]]):
            _, r, dones, infos = venv.step(np.array(action, dtype=np.float32))
            got.append(r)
        assert dones.all() and venv.observation_space.shape == ((3,) if obs == "circular" else (2,))
        rewards[obs] = np.array(got)
        venv.close()
    assert np.all(rewards["state"] > 0)
    np.testing.assert_allclose(rewards["circular"], rewards["state"], rtol=1e-6)


def test_pixel_estimator_gets_the_terminal_frames(small_pendulum):
    info = get_plugins().estimator("latent")
    est = info.build(small_pendulum, preset="tiny", seed=0)
    from empbench.contract.estimator import FitContext

    est.fit(FitContext(scene=small_pendulum, seed=0, progress=False))
    source = DirectSource(est, info, small_pendulum)
    assert source.needs == "pixels"
    venv = EmpowermentReward(_venv(small_pendulum, 2, episode_steps=2, obs="pixels"), source, beta=1.0,
                             scene=small_pendulum, obs="pixels")
    venv.reset()
    for _ in range(2):
        _, rewards, dones, infos = venv.step(np.array([[1.0], [0.5]], dtype=np.float32))
    assert dones.all()
    frames = np.stack([i["terminal_observation"] for i in infos])
    expected = est.evaluate(StateBatch.from_pixels(small_pendulum, frames))
    np.testing.assert_allclose(rewards, expected, rtol=1e-5)
    # and the frames are those of the terminal state (info["state"] of the terminal step)
    with PixelRenderer(small_pendulum) as renderer:
        np.testing.assert_array_equal(frames, renderer.render(np.stack([i["state"] for i in infos])))
    venv.close()


# -------------------------------------------------------------------------------------------------- tasks
def test_task_metrics_on_constructed_episodes(pendulum, tunnel):
    swing = SwingUp(pendulum)
    n = 200
    theta = np.where(np.arange(n + 1) > 120, 0.05, np.pi)
    up = Episode(np.stack([theta, np.zeros(n + 1)], 1), np.zeros(n), np.ones(n), False)
    down = Episode(np.stack([np.full(n + 1, np.pi), np.zeros(n + 1)], 1), np.zeros(n), np.ones(n), False)
    assert swing.upright_fraction(up) == 1.0 and swing.upright_fraction(down) == 0.0
    assert swing.metrics([up, down])["upright_fraction"] == 0.5
    safety = TunnelSafety(tunnel)
    right = Episode(np.array([[-7, 8], [7, 6], [7, 0.5], [7, -0.5], [7, -6], [0, -8]]), np.r_[0, 0, 0, 0, 1.0],
                    np.ones(5), True)
    middle = Episode(np.array([[-7, 8], [0, 6], [0, 0.5], [0, -0.5], [0, -8]]), np.r_[0, 0, 0, 1.0], np.ones(4), True)
    stay = Episode(np.array([[-7, 8], [-6, 8]]), np.r_[0.0], np.ones(1), False)
    assert [safety.route(e) for e in (right, middle, stay)] == ["right", "middle", "none"]
    m = safety.metrics([right, middle, stay])
    assert m["right_share"] == pytest.approx(1 / 3) and m["success_rate"] == pytest.approx(2 / 3)
    assert m["mean_steps_to_goal"] == pytest.approx(4.5)
    assert beta_label(1 / 800) == "1/800" and beta_label(0.0) == "0" and beta_label(0.3) == "0.3"


# ------------------------------------------------------------------------------------------------ PPO runs
@pytest.fixture(scope="module")
def tiny_run(small_pendulum, tmp_path_factory, data_dir):
    out = tmp_path_factory.mktemp("rl-runs")
    board = tmp_path_factory.mktemp("rl-board")
    cfg = dict(estimator="analytic", env=str(data_dir / "pendulum_9x9.xml"), beta=1.0, steps=512, seed=3,
               n_envs=2, n_steps=128, batch_size=128, eval_episodes=2, evals=2, lookup_refine=2, out=out,
               progress=False)
    first = train(RLConfig(**cfg, leaderboard=board))
    second = train(RLConfig(**cfg))
    return first, second, board


def test_ppo_run_writes_the_run_folder(tiny_run):
    first, _, _ = tiny_run
    names = {p.name for p in first.run_dir.iterdir()}
    assert {"metrics.json", "rl.png", "rl.pdf", "run.rrd", "trajectories.npz"} <= names
    assert not any(p.name.endswith(".partial") for p in first.run_dir.parent.iterdir())
    m = json.loads((first.run_dir / "metrics.json").read_text())
    assert m["reward_source"] == "lookup" and m["ppo"]["total_timesteps"] == 512 and m["units"] == "nats"
    assert 0.0 <= m["metrics"]["upright_fraction"] <= 1.0 and np.isfinite(m["metrics"]["mean_empowerment"])
    assert len(m["episodes"]) == 2 and m["learning_curve"] and m["provenance"]["versions"]["stable-baselines3"]
    assert (first.run_dir / "rl.png").read_bytes()[:4] == b"\x89PNG"


def test_recording_has_separate_reward_curves_and_trajectories_over_the_landscape(tiny_run):
    first, _, _ = tiny_run
    rec = read_recording(first.run_dir / "run.rrd")

    def scalars(entity):
        return np.array([float(np.ravel(r["Scalars:scalars"])[0]) for r in rec[entity]])

    intrinsic, extrinsic = scalars("train/episode/intrinsic_return"), scalars("train/episode/extrinsic_return")
    assert np.isfinite(intrinsic).all() and (intrinsic > 0).all() and (extrinsic == 0).all()
    assert "landscape/estimate/image" in rec and "train/eval/upright_fraction" in rec
    traj = rec["landscape/estimate/image/eval-0"][0]
    pts = traj["Points2D:positions"]
    img = rec["landscape/estimate/image"][0]["image"]
    assert len(pts) == 201 and "LineStrips2D:strips" in traj  # a 200-step episode + its start
    assert (pts[:, 0] >= 0).all() and (pts[:, 0] <= img.shape[1]).all()


def test_a_seed_fixes_the_result(tiny_run):
    first, second, _ = tiny_run
    assert first.metrics["episodes"] == second.metrics["episodes"]
    assert first.metrics["learning_curve"] == second.metrics["learning_curve"]


def test_downstream_leaderboard_regenerates_identically(tiny_run):
    _, _, board = tiny_run
    (record,) = rl_records(board)
    result = record.to_json()
    assert result["beta_label"] == "1" and result["estimator"] == "analytic"
    path = regenerate_downstream(board)
    text = path.read_text()
    assert "pendulum_9x9" in text and "upright_fraction" in text and "lookup" in text
    regenerate_downstream(board)
    assert path.read_text() == text
    path.unlink()  # `empbench leaderboard` renders downstream.md too
    res = CliRunner().invoke(main, ["leaderboard", "--dir", str(board)])
    assert res.exit_code == 0 and "downstream.md" in res.output
    assert path.read_text() == text


def test_changed_ppo_settings_are_their_own_row(tmp_path, data_dir):
    """A run that changes its task's PPO settings (--train-reset random on the swing-up) records the change, writes
    its own result file and gets its own downstream row; asking for the task's own value is no change."""
    cfg = dict(estimator="analytic", env=str(data_dir / "pendulum_9x9.xml"), beta=1.0, steps=256, seed=3, n_envs=2,
               n_steps=128, batch_size=128, eval_episodes=1, evals=0, lookup_refine=1, out=tmp_path / "rl",
               progress=False, leaderboard=tmp_path / "board")
    same = train(RLConfig(**cfg, train_reset="start", policy_obs="circular"))  # the swing-up's own settings
    changed = train(RLConfig(**cfg, train_reset="random"))
    wrapped = train(RLConfig(**{**cfg, "leaderboard": None}, policy_obs="state"))
    small = {"n_envs": 2, "n_steps": 128, "batch_size": 128}  # this test's own small PPO, a change too
    assert same.metrics["ppo_changes"] == small
    assert changed.metrics["ppo_changes"] == {**small, "train_reset": "random"}
    assert changed.metrics["ppo"]["train_reset"] == "random" and same.metrics["ppo"]["train_reset"] == "start"
    assert same.metrics["ppo"]["observation"] == "circular" == same.metrics["ppo"]["policy_obs"]
    assert wrapped.metrics["ppo_changes"] == {**small, "policy_obs": "state"}
    assert wrapped.metrics["ppo"]["observation"] == "state"
    assert wrapped.run_dir.name.endswith("-n-steps-128-policy-obs-state-beta1-seed3")
    small_slug = "-batch-size-128-n-envs-2-n-steps-128"
    assert same.run_dir.name.endswith(f"-default{small_slug}-beta1-seed3")
    assert changed.run_dir.name.endswith(f"-default{small_slug}-train-reset-random-beta1-seed3")
    names = sorted(p.name for p in (tmp_path / "board").rglob("*.json"))
    assert names == [f"lookup-default{small_slug}-beta1-seed3.json",
                     f"lookup-default{small_slug}-train-reset-random-beta1-seed3.json"]
    text = regenerate_downstream(tmp_path / "board").read_text()
    small_label = "batch_size=128, n_envs=2, n_steps=128"
    assert "| PPO changes |" in text
    assert f"| analytic | lookup | default | {small_label} | 1 | 3 |" in text
    assert f"| analytic | lookup | default | {small_label}, train_reset=random | 1 | 3 |" in text
    # the recorded command (pytest's) passes none of the flags: the Provenance line adds those the CLI has
    assert "+ `--n-envs 2 --train-reset random` |" in text and "+ `--n-envs 2` |" in text
    assert "--n-steps" not in text and "--batch-size" not in text


def test_tunnel_run_from_the_cli_with_direct_rewards(tmp_path):
    res = CliRunner().invoke(main, ["rl", "analytic", "double_tunnel", "--beta", "1/800", "--steps", "256",
                                    "--n-envs", "1", "--reward-source", "direct", "--eval-episodes", "2",
                                    "--evals", "0", "--out", str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["beta"] == pytest.approx(1 / 800) and m["reward_source"] == "direct" and m["task"] == "tunnel-safety"
    for key in ("right_share", "middle_share", "success_rate"):
        assert 0.0 <= m["metrics"][key] <= 1.0
    assert m["cost"]["reward_seconds"] > 0


def test_bad_input_is_one_clear_line(tmp_path):
    r = CliRunner().invoke(main, ["rl", "analytic", "pendulum", "--beta", "-1", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--beta must be a finite number >= 0" in r.output
    r = CliRunner().invoke(main, ["rl", "analytic", "pendulum", "--beta", "1/0", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "fraction like 1/800" in r.output
    r = CliRunner().invoke(main, ["rl", "analytc", "pendulum", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "Did you mean 'analytic'" in r.output
    assert not list(tmp_path.iterdir())  # nothing was started


def test_a_failed_run_leaves_error_json(tmp_path, monkeypatch, data_dir):
    import empbench.rl.sources as sources

    def broken(*args, **kwargs):
        raise RuntimeError("reward source exploded")

    monkeypatch.setattr(sources, "make_source", broken)
    with pytest.raises(RuntimeError):
        train(RLConfig("analytic", str(data_dir / "pendulum_9x9.xml"), steps=64, out=tmp_path, progress=False))
    (run_dir,) = list(tmp_path.iterdir())
    err = json.loads((run_dir / "error.json").read_text())
    assert "reward source exploded" in err["error"] and err["kind"] == "rl"
    assert not (run_dir / "metrics.json").exists()


def test_estimator_from_reuses_a_fitted_run_instead_of_training_again(tmp_path, data_dir):
    """`--estimator-from RUN` resumes the estimator from that run's checkpoint: the reward landscape on the run's
    own grid is the run's landscape, bit for bit; a run of another seed or estimator is refused by name."""
    from empbench.base.errors import EmpbenchError
    from empbench.running.runner import RunConfig, run

    env = str(data_dir / "pendulum_9x9.xml")
    fitted = run(RunConfig(estimator="latent-state", env=env, preset="tiny", seed=2, out=tmp_path / "runs",
                           progress=False))
    cfg = dict(estimator="latent-state", env=env, preset="tiny", beta=1.0, steps=256, seed=2, n_envs=1, n_steps=128,
               batch_size=128, eval_episodes=1, evals=0, lookup_refine=1, out=tmp_path / "rl", progress=False)
    reused = train(RLConfig(**cfg, estimator_from=fitted.run_dir))
    with np.load(fitted.run_dir / "landscape.npz") as ran, np.load(reused.run_dir / "trajectories.npz") as rl:
        assert np.array_equal(np.nan_to_num(ran["estimate"]), np.nan_to_num(rl["landscape"]))
    assert reused.metrics["provenance"]["estimator_from"] == str(fitted.run_dir)
    with pytest.raises(EmpbenchError, match="seed is 2, this one's 3"):
        train(RLConfig(**{**cfg, "seed": 3}, estimator_from=fitted.run_dir))
    with pytest.raises(EmpbenchError, match="not a finished `empbench run` folder"):
        train(RLConfig(**cfg, estimator_from=tmp_path))


def test_ppo_seed_trains_again_on_the_same_landscape(tmp_path, data_dir):
    """`--ppo-seed N` with `--estimator-from RUN`: the landscape is the run's, bit for bit, PPO's episodes are not
    those of the estimator's seed, and the result file and the tables name both seeds."""
    from empbench.running.runner import RunConfig, run

    env = str(data_dir / "pendulum_9x9.xml")
    fitted = run(RunConfig(estimator="latent-state", env=env, preset="tiny", seed=2, out=tmp_path / "runs",
                           progress=False))
    cfg = dict(estimator="latent-state", env=env, preset="tiny", beta=1.0, steps=256, seed=2, n_envs=1, n_steps=128,
               batch_size=128, eval_episodes=1, evals=0, lookup_refine=1, out=tmp_path / "rl", progress=False,
               estimator_from=fitted.run_dir, leaderboard=tmp_path / "board")
    same, other = train(RLConfig(**cfg)), train(RLConfig(**cfg, ppo_seed=5))
    with np.load(same.run_dir / "trajectories.npz") as a, np.load(other.run_dir / "trajectories.npz") as b:
        assert np.array_equal(a["landscape"], b["landscape"], equal_nan=True)
        assert not np.array_equal(a["episode_0"], b["episode_0"])
    assert (same.metrics["seed"], same.metrics["ppo_seed"]) == (2, 2)
    assert (other.metrics["seed"], other.metrics["ppo_seed"]) == (2, 5)
    assert other.run_dir.name.endswith("-seed2-ppo5") and same.run_dir.name.endswith("-seed2")
    names = sorted(p.name for p in (tmp_path / "board").rglob("*.json"))
    small = "-batch-size-128-n-envs-1-n-steps-128"  # this test's own small PPO (a change of the task's settings)
    assert names == [f"lookup-tiny{small}-beta1-seed2-ppo5.json", f"lookup-tiny{small}-beta1-seed2.json"]
    text = regenerate_downstream(tmp_path / "board").read_text()
    assert "| 2,2/p5 |" in text and "| 2/p5 | `" in text
    r = CliRunner().invoke(main, ["rl", "analytic", "pendulum", "--ppo-seed", "-1", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--ppo-seed must be a whole number" in r.output


def test_linear_learning_rate_schedule_reaches_ppo(small_pendulum):
    """--lr-schedule linear: PPO's optimiser runs at learning_rate x the share of training still to go."""
    import dataclasses

    from stable_baselines3 import PPO

    settings = dataclasses.replace(SwingUp(small_pendulum).ppo(), lr_schedule="linear", n_envs=1, n_steps=64,
                                   batch_size=64, n_epochs=1)
    kwargs = settings.ppo_kwargs()
    rate = kwargs["learning_rate"]
    assert rate(1.0) == settings.learning_rate and rate(0.25) == settings.learning_rate / 4 and rate(0.0) == 0.0
    assert rate(-0.0103) == 0.0  # the last update past an overshot budget: never a negative rate
    constant = dataclasses.replace(settings, lr_schedule="constant").ppo_kwargs()["learning_rate"]
    assert constant == settings.learning_rate
    last = {}
    for name, kw in (("linear", kwargs), ("constant", {**kwargs, "learning_rate": constant})):
        env = DummyVecEnv([lambda: Monitor(EmpowermentEnv(small_pendulum, obs="circular", reset="start"))])
        model = PPO("MlpPolicy", env, seed=0, device="cpu", **kw)
        model.learn(total_timesteps=240)  # 4 rollouts of 64 overshoot 240: the last update sees -1/15 to go
        last[name] = model.policy.optimizer.param_groups[0]["lr"]
        env.close()
    assert last == {"linear": 0.0, "constant": settings.learning_rate}


def test_every_ppo_flag_is_an_option_of_empbench_rl():
    """The flags downstream.md adds to old rows' commands are real `empbench rl` options, for real RLConfig fields."""
    import dataclasses

    from empbench.rl.cli import rl
    from empbench.rl.tasks import PPO_FLAGS, PPOSettings

    options = {param.name: param.opts[0] for param in rl.params if param.opts}
    fields = {f.name for f in dataclasses.fields(RLConfig)} & {f.name for f in dataclasses.fields(PPOSettings)}
    assert set(PPO_FLAGS) <= fields
    for name, flag in PPO_FLAGS.items():
        assert flag is None or options.get(name) == flag, name
    from empbench.rl.tasks import LR_SCHEDULES, POLICY_OBSERVATIONS, TRAIN_RESETS

    choices = {param.name: tuple(param.type.choices) for param in rl.params if hasattr(param.type, "choices")}
    assert choices["train_reset"] == TRAIN_RESETS and choices["policy_obs"] == POLICY_OBSERVATIONS
    assert choices["lr_schedule"] == LR_SCHEDULES
