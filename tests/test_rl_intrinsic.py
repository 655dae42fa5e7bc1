"""The form of the intrinsic reward (``empbench rl --intrinsic raw|penalty``): the wrapper's offset on real tunnel
steps, unstable steps, E_max in metrics.json and the result file, names that do not collide, bad input."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from empbench.base.errors import EmpbenchError
from empbench.cli import main
from empbench.contract.registry import get_plugins
from empbench.contract.scene import Scene
from empbench.rl.leaderboard import render
from empbench.rl.sources import DirectSource, LookupSource, landscape_max
from empbench.rl.train import RLConfig
from empbench.rl.wrapper import EmpowermentReward
from empbench.running.records import RLRecord, rl_records
from empbench.sim.envs import EmpowermentEnv

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tunnel_lookup(tunnel):
    # the reference, not the analytic estimator: its tunnel landscape is not flat (walls lower E), so E - E_max < 0
    info = get_plugins().estimator("reference")
    est = info.build(tunnel)
    return LookupSource.build(est, info, tunnel, grid=tunnel.grid((8, 8))), est, info


def _tunnel_venv(scene, n, episode_steps):
    def make():
        env = EmpowermentEnv(scene, obs="state", reset="random")
        return Monitor(gymnasium.wrappers.TimeLimit(env, max_episode_steps=episode_steps))

    venv = DummyVecEnv([make for _ in range(n)])
    venv.seed(7)
    return venv


def _roll(scene, source, *, beta, offset, steps=40):
    """Per-step (rewards, infos, dones) of a seeded random-action run of the wrapper on the tunnel."""
    venv = EmpowermentReward(_tunnel_venv(scene, 3, episode_steps=15), source, beta=beta, scene=scene,
                             offset=offset)
    rng = np.random.default_rng(0)
    out = []
    try:
        venv.reset()
        for _ in range(steps):
            action = rng.uniform(-1, 1, size=(3, 2)).astype(np.float32)
            _, rewards, dones, infos = venv.step(action)
            out.append((rewards.copy(), [dict(i) for i in infos], dones.copy()))
    finally:
        venv.close()
    return out


def test_penalty_is_beta_times_e_minus_e_max_and_never_positive(tunnel, tunnel_lookup):
    source, est, info = tunnel_lookup
    e_max = landscape_max(source, est, info, tunnel)
    assert e_max == pytest.approx(float(np.nanmax(source.raw)))
    beta = 1 / 50
    penalty = _roll(tunnel, source, beta=beta, offset=e_max)
    raw = _roll(tunnel, source, beta=beta, offset=0.0)
    ints, ep_sums, ends = [], [np.zeros(3)], 0
    for (r_pen, i_pen, d_pen), (_r_raw, i_raw, _) in zip(penalty, raw):
        for k in range(3):
            e = i_pen[k]["empowerment"]
            assert e == i_raw[k]["empowerment"] > 0  # same seeded run, same states, E in nats unchanged
            assert i_pen[k]["empowerment_offset"] == e_max and i_raw[k]["empowerment_offset"] == 0.0
            assert i_pen[k]["reward_intrinsic"] == pytest.approx(beta * (e - e_max), abs=1e-12)
            assert i_raw[k]["reward_intrinsic"] == pytest.approx(beta * e, abs=1e-12)  # raw unchanged
            assert r_pen[k] == pytest.approx(i_pen[k]["reward_extrinsic"] + i_pen[k]["reward_intrinsic"], abs=1e-6)
            ints.append(i_pen[k]["reward_intrinsic"])
            ep_sums[-1][k] += i_pen[k]["reward_intrinsic"]
            if d_pen[k]:  # the episode's intrinsic return is the sum of the penalties actually added
                assert i_pen[k]["episode_intrinsic"]["r"] == pytest.approx(ep_sums[-1][k], abs=1e-9)
                ep_sums[-1][k] = 0.0
                ends += 1
    ints = np.array(ints)
    assert ends >= 3 and (ints <= 1e-12).all()
    assert (ints < -1e-4).mean() > 0.5  # a real cost, not a zero reward: the random states lie below E_max


def test_an_unstable_step_earns_no_penalty(data_dir):
    wall = Scene.from_xml_path(data_dir / "unstable_wall.xml")
    info = get_plugins().estimator("analytic")
    source = DirectSource(info.build(wall), info, wall)
    venv = EmpowermentReward(DummyVecEnv([lambda: EmpowermentEnv(wall, obs="state")] * 2), source, beta=1.0,
                             scene=wall, offset=5.0)
    try:
        venv.reset()
        for i, state in enumerate(([0.0, 0.0], [1.1, 0.0])):  # the second env starts pressed into the wall
            venv.env_method("set_state", np.array(state), indices=[i])
        _, rewards, dones, infos = venv.step(np.array([[1.0], [1.0]], dtype=np.float32))
        assert not dones[0] and infos[0]["empowerment"] > 0  # a stable step pays E - offset (< 0 here)
        assert rewards[0] == pytest.approx(infos[0]["empowerment"] - 5.0, abs=1e-6) and rewards[0] < 0
        assert dones[1] and infos[1]["simulation_unstable"] and rewards[1] == 0.0
        assert infos[1]["reward_intrinsic"] == 0.0
    finally:
        venv.close()


def test_bad_forms_and_offsets_are_refused(tmp_path, tunnel, tunnel_lookup):
    source = tunnel_lookup[0]
    r = CliRunner().invoke(main, ["rl", "analytic", "double_tunnel", "--intrinsic", "bonus", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--intrinsic" in r.output and "penalty" in r.output
    assert not list(tmp_path.iterdir())
    with pytest.raises(EmpbenchError, match="--intrinsic must be one of raw, penalty"):
        RLConfig("analytic", "double_tunnel", intrinsic="Penalty").validate()
    for bad in (float("nan"), float("inf"), "2.0", True):
        with pytest.raises(ValueError, match="offset must be a finite number"):
            EmpowermentReward(_tunnel_venv(tunnel, 1, 5), source, beta=0.1, scene=tunnel, offset=bad)


def _cli_run(tmp_path, board, *extra):
    out = tmp_path / "runs"
    res = CliRunner().invoke(main, ["rl", "analytic", "double_tunnel", "--beta", "1/800", "--steps", "256",
                                    "--n-envs", "1", "--eval-episodes", "1", "--evals", "0", "--lookup-refine", "1",
                                    "--out", str(out), "--leaderboard", str(board), "--no-progress", *extra])
    assert res.exit_code == 0, res.output
    return res


def test_e_max_is_recorded_and_forms_do_not_collide(tmp_path):
    board = tmp_path / "board"
    _cli_run(tmp_path, board)
    res = _cli_run(tmp_path, board, "--intrinsic", "penalty")
    assert "E_max" in res.output
    runs = sorted(p for p in (tmp_path / "runs").iterdir() if p.is_dir())
    assert len(runs) == 2 and sum("-penalty-n-envs-1-beta1over800-" in p.name for p in runs) == 1
    by_form = {}
    for run in runs:
        m = json.loads((run / "metrics.json").read_text())
        by_form[m["intrinsic"]] = m
        land = np.load(run / "trajectories.npz")["landscape"]
        assert m["empowerment_max"] == pytest.approx(float(np.nanmax(land)))  # the landscape the lookup holds
        assert m["empowerment_max"] == pytest.approx(m["source"]["lookup_value_range"][1])
    assert by_form["raw"]["empowerment_offset"] == 0.0
    assert by_form["penalty"]["empowerment_offset"] == by_form["penalty"]["empowerment_max"] > 1.0
    # two result files side by side; the raw one without a form in its name (--n-envs 1 is in both: a PPO change)
    names = sorted(p.name for p in (board / "results" / "rl" / "double_tunnel" / "analytic").iterdir())
    assert names == ["lookup-default-n-envs-1-beta1over800-seed0.json",
                     "lookup-default-penalty-n-envs-1-beta1over800-seed0.json"]
    assert RLRecord.from_json(by_form["penalty"]).path(board).name == names[1]
    results = rl_records(board)
    assert {r.intrinsic for r in results} == {"raw", "penalty"}
    text = render(results)
    assert "| estimator | source | preset | intrinsic | PPO changes | beta |" in text  # (--n-envs 1)
    assert "| analytic | lookup | default | penalty | n_envs=1 | 1/800 | 0 |" in text
    assert "| analytic | lookup | default | raw | n_envs=1 | 1/800 | 0 |" in text
    assert f"{by_form['penalty']['empowerment_max']:.3f}" in text
    # without the penalty row the table is the raw-only one: no intrinsic column
    raw_only = render([r for r in results if r.intrinsic == "raw"])
    assert "intrinsic |" not in raw_only and "E_max" not in raw_only
    assert "| analytic | lookup | default | n_envs=1 | 1/800 | 0 |" in raw_only


def test_direct_source_evaluates_the_lookup_grid_for_e_max(tmp_path, tunnel):
    info = get_plugins().estimator("analytic")
    est = info.build(tunnel)
    direct = DirectSource(est, info, tunnel)
    lookup = LookupSource.build(est, info, tunnel, refine=1)
    assert landscape_max(direct, est, info, tunnel, refine=1) == pytest.approx(float(np.nanmax(lookup.raw)))
    out = tmp_path / "runs"
    res = CliRunner().invoke(main, ["rl", "analytic", "double_tunnel", "--steps", "128", "--n-envs", "1",
                                    "--eval-episodes", "1", "--evals", "0", "--lookup-refine", "1",
                                    "--reward-source", "direct", "--intrinsic", "penalty", "--out", str(out),
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    m = json.loads((run / "metrics.json").read_text())
    assert m["reward_source"] == "direct" and m["empowerment_max"] == pytest.approx(float(np.nanmax(lookup.raw)))


def test_the_committed_downstream_table_regenerates_unchanged():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "leaderboards"
    results = rl_records(root)
    if not results:
        pytest.skip("no committed downstream results")
    assert render(results) == (root / "downstream.md").read_text(), "run `empbench leaderboard`"
