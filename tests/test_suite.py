"""The suite: tasks with known empowerment (empbench.suite).

Each family's smallest task is built through the env registry and its truth is checked against a computation of
the test's own: the linear tasks' matrix by rolling MuJoCo itself out (not the recurrence the truth uses) and the
capacity by the estimators' water-filling (not the suite's bisection); every bad task parameter is refused by name.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from empbench.base.errors import EmpbenchError
from empbench.contract.spec import ChannelSpecError
from empbench.maths.channel import gaussian_capacity
from empbench.sim.scenes import is_path, load_scene
from empbench.suite import linear, nonlinear
from empbench.suite.linear import LinearParams
from empbench.suite.params import ParamError
from empbench.suite.score import score_task
from empbench.suite.tasks import FAMILIES, all_tasks, select, task

REPO = Path(__file__).resolve().parents[1]


def smallest(family: str):
    tasks = [t for t in all_tasks().values() if t.family == family]
    return min(tasks, key=lambda t: (t.state_dim * t.horizon * t.actuators, t.name))


def mujoco_k_step_matrix(scene) -> np.ndarray:
    """G by MuJoCo itself: the response of the final declared state to each unit action, from rest (exact for a
    linear scene; no finite-difference step, no recurrence)."""
    n_in = scene.action_dim
    actions = np.concatenate([np.zeros((1, n_in)), np.eye(n_in)]).reshape(n_in + 1, scene.horizon, scene.nu)
    finals = scene.scaled(scene.rollout(np.zeros((n_in + 1, scene.state_dim)), actions))
    return (finals[1:] - finals[0]).T


def test_ladder_has_at_least_20_tasks_over_3_families_and_lists_them():
    tasks = all_tasks()
    assert len(tasks) >= 20
    assert len({t.family for t in tasks.values()}) >= 3 and {t.family for t in tasks.values()} <= set(FAMILIES)
    out = CliRunner().invoke(__import__("empbench.cli", fromlist=["main"]).main, ["suite", "--list"])
    assert out.exit_code == 0, out.output
    for name, t in tasks.items():
        line = next(ln for ln in out.output.splitlines() if ln.startswith(name + " "))
        assert t.family in line and t.truth_kind in line
        if t.truth_value is not None:  # docs/suite.md: --list prints the truth
            assert f"{t.truth_value():.6f}" in line
        else:
            assert "landscape: the reference (certified bracket)" in line
    flat = [t.truth_value() for t in tasks.values() if t.family == "linear"]
    assert min(flat) < 0.2 and max(flat) > 10  # the linear ladder spans ~0.1 to 10+ nats


@pytest.mark.parametrize("family", ["linear", "warped", "pixels"])
def test_linear_closed_form_matches_mujoco_and_the_analytic_estimator(family):
    from empbench_analytic import channel_matrices

    t = smallest(family)
    scene = load_scene(t.name)  # through the registry, like any env
    assert not is_path(t.name) and scene.spec.truth == "gaussian"
    g_mujoco = mujoco_k_step_matrix(scene)
    g_numpy = linear.k_step_matrix(t.linear)
    np.testing.assert_allclose(g_numpy, g_mujoco, rtol=1e-10, atol=1e-13)
    # the truth (SVD + bisection) against the estimators' water-filling on MuJoCo's own matrix
    independent = float(gaussian_capacity(g_mujoco, scene.spec.power, noise=scene.spec.noise_variance))
    assert abs(t.truth_value() - independent) < 1e-9
    states = scene.grid().points
    analytic = gaussian_capacity(channel_matrices(scene, states), scene.spec.power, noise=scene.spec.noise_variance)
    assert np.max(np.abs(analytic - t.truth_value())) <= 1e-6
    # the response does not depend on the start state (a flat landscape): shift the start, same finals - offset
    shifted = scene.scaled(scene.rollout(np.full((1, scene.state_dim), 0.3), np.ones((1, scene.horizon, scene.nu))))
    free = scene.scaled(scene.rollout(np.full((1, scene.state_dim), 0.3), np.zeros((1, scene.horizon, scene.nu))))
    np.testing.assert_allclose(shifted - free, g_mujoco.sum(axis=1)[None], atol=1e-12)


def test_analytic_matches_the_closed_form_on_every_linear_task():
    from empbench_analytic import channel_matrices

    for t in all_tasks().values():
        if t.truth_kind != "gaussian":
            continue
        scene = load_scene(t.name)
        jac = channel_matrices(scene, scene.grid().points)
        values = gaussian_capacity(jac, scene.spec.power, noise=scene.spec.noise_variance)
        assert np.max(np.abs(values - t.truth_value())) <= 1e-6, t.name


def test_water_filling_uses_squared_singular_values():
    from empbench.suite.truth import waterfill_capacity

    k, power, sigma = 4, 2.0, 0.3
    ball = np.hstack([np.eye(2)] * k)  # a kinematic ball: C = ln(1 + kP / (2N))
    assert abs(waterfill_capacity(ball, power, sigma) - np.log(1 + k * power / (2 * sigma**2))) < 1e-12


def test_alphabet_truth_lies_inside_the_references_certified_bounds():
    from empbench_reference.compute import reference_landscape

    t = smallest("alphabet")
    scene = load_scene(t.name)
    lo, hi = t.truth_bounds()
    assert hi - lo < 1e-5
    land = reference_landscape(scene, scene.grid().points[:1], progress=False)
    assert land.lower[0] <= lo and hi <= land.upper[0]
    assert land.sequences == t.linear.levels ** t.horizon
    # the truth's means are MuJoCo's end points (from rest) for the declared alphabet
    from empbench.maths.alphabets import action_alphabet
    from empbench.suite.tasks import alphabet_means

    alpha = action_alphabet(scene, t.linear.levels)
    finals = scene.scaled(scene.rollout(np.zeros((len(alpha), scene.state_dim)), alpha))
    np.testing.assert_allclose(finals, alphabet_means(t.linear), atol=1e-12)


@pytest.mark.parametrize("family", ["pendulum", "acrobot", "gap", "contact"])
def test_nonlinear_smallest_task_builds_with_an_enumerable_declared_alphabet(family):
    from empbench.maths.alphabets import default_levels, sequence_count

    t = smallest(family)
    scene = load_scene(t.name)
    assert scene.spec.truth == "alphabet" and not t.flat and t.truth_value is None
    assert scene.horizon == t.horizon and scene.nu == t.actuators
    assert sequence_count(scene, default_levels(scene)) <= 4096
    assert scene.grid().mask.sum() >= 20


def test_gap_widths_are_a_dose_of_free_space():
    free = [int(load_scene(t.name).grid().mask.sum()) for t in select("suite/gap-*")]
    assert free == sorted(free) and free[0] < free[-1]  # wider gaps free more grid states


GOOD = LinearParams(2, 1, 5, 4.0, 0.2, 0.02, 5 / 3)
BAD = {"dof": 0, "actuated": 3, "horizon": 21, "stiffness": -1.0, "damping": float("nan"), "noise_std": 0.0,
       "power": -2.0, "observe": "speed", "levels": 1, "hold": 6, "warp": "swirl", "grid": 1, "grid_axes": 3}


@pytest.mark.parametrize("field", sorted(BAD))
def test_each_bad_linear_parameter_is_refused_by_name(field):
    bad = dataclasses.replace(GOOD, **{field: BAD[field]})
    with pytest.raises(ParamError, match=rf"suite/x.*parameter '{field}'"):
        bad.validate("suite/x")


def test_other_bad_task_parameters_are_refused_by_name():
    with pytest.raises(ParamError, match="parameter 'hold'"):
        LinearParams(2, 2, 10, 4.0, 0.2, 0.02, 1.0).validate("suite/big")  # 2**20 sequences
    with pytest.raises(ParamError, match="parameter 'observe'"):
        LinearParams(8, 1, 1, 1.0, 0.1, 0.1, 1.0).validate("suite/wide")  # 16-d state
    with pytest.raises(ParamError, match="parameter 'gap'"):
        nonlinear.gap_mjcf(1.5, name="suite/gap-closed")
    with pytest.raises(ParamError, match="parameter 'hold'"):
        nonlinear.pendulum_mjcf("<custom></custom>", horizon=20, levels=2, hold=1)
    with pytest.raises(ParamError, match="parameter 'horizon'"):
        nonlinear.pendulum_mjcf("<custom></custom>", horizon=0, levels=2, hold=1)
    with pytest.raises(ParamError, match="parameter 'warp'"):
        LinearParams(1, 1, 5, 2.0, 0.5, 0.05, 1.0, observe="pos", warp="spiral").validate("suite/flat")  # 1-d
    with pytest.raises(ParamError, match="parameter 'warp'"):
        LinearParams(1, 1, 5, 2.0, 0.5, 0.05, 1.0, warp="asinh", pixels=True).validate("suite/seen")
    with pytest.raises(ParamError, match="parameter 'hold'"):
        nonlinear.acrobot_mjcf(name="suite/acrobot-x", horizon=20, levels=3, hold=1)
    with pytest.raises(ParamError, match="parameter 'grid'"):
        nonlinear.acrobot_mjcf(name="suite/acrobot-x", horizon=5, levels=3, hold=1, grid=1)
    with pytest.raises(ParamError, match="parameter 'friction'"):
        nonlinear.contact_mjcf(name="suite/contact-x", friction=4.0)  # the motor could never move the box
    with pytest.raises(ParamError, match="parameter 'levels'"):
        nonlinear.contact_mjcf(name="suite/contact-x", friction=1.0, horizon=10, levels=3)
    with pytest.raises(EmpbenchError, match="matches no suite task"):
        select("suite/nothing-*")


def test_bad_declared_alphabet_and_truth_fields_are_refused_by_name():
    scene = load_scene("suite/linear-1dof-k1")
    for field, value in (("alphabet_hold", 2), ("alphabet_levels", 1), ("truth", "exact")):
        with pytest.raises(ChannelSpecError, match=f"empbench:{field}"):
            scene.with_channel(**{field: value})


def test_the_reference_refuses_an_alphabet_it_cannot_enumerate(tunnel):
    from empbench.maths.alphabets import AlphabetTooLarge, action_alphabet

    long = tunnel.with_channel(horizon=20)  # 2**40 sequences
    with pytest.raises(AlphabetTooLarge, match="empbench:alphabet_hold"):
        action_alphabet(long, 2)
    held = long.with_channel(alphabet_hold=4)  # 2**10, each action held for 4 steps
    alpha = action_alphabet(held, 2)
    assert alpha.shape == (1024, 20, 2)
    assert np.all(alpha[:, 0::4] == alpha[:, 3::4]) and len(np.unique(alpha.reshape(1024, -1), axis=0)) == 1024


def test_scores_are_undefined_not_zero_on_constant_landscapes():
    flat = np.full(10, 1.5)
    ramp = np.arange(10.0)
    s = score_task(flat=False, estimate=flat, truth=ramp, estimate_channel="gaussian", truth_channel="alphabet")
    assert s["spearman"] is None and s["top10_iou"] is None and s["error_nats"] is None
    assert "constant" in s["undefined"]["spearman"] and "another channel" in s["undefined"]["error_nats"]
    assert s["collapsed"]
    # a reference flat to end-point merging noise (1.6e-6 nats) is constant too: no rank correlation exists there
    s = score_task(flat=False, estimate=ramp, truth=1.5 + 1.6e-6 * np.sin(ramp), estimate_channel="alphabet",
                   truth_channel="alphabet")
    assert s["spearman"] is None and "truth is constant" in s["undefined"]["spearman"]
    assert s["error_nats"] is not None  # an absolute error of the same channel exists on any landscape
    s = score_task(flat=False, estimate=ramp, truth=ramp**2, estimate_channel="own", truth_channel="alphabet")
    assert s["spearman"] == pytest.approx(1.0) and s["top10_iou"] == 1.0 and not s["collapsed"]
    s = score_task(flat=True, estimate=flat * 1.1, truth=flat, estimate_channel="gaussian", truth_channel="gaussian")
    assert s["error_nats"] == pytest.approx(0.15) and s["log_ratio"] == pytest.approx(np.log(1.1))
    assert not s["collapsed"] and s["undefined"] == {}  # a constant estimate of a flat truth is right


def test_an_estimate_of_zero_everywhere_is_collapsed_even_on_a_flat_truth():
    zeros, flat = np.zeros(3), np.full(3, 1.6)
    s = score_task(flat=True, estimate=zeros, truth=flat, estimate_channel="own", truth_channel="gaussian")
    assert s["collapsed"] and s["error_nats"] is None


def test_inside_bracket_is_the_fraction_of_states_in_the_certified_bracket_of_the_same_channel():
    truth = np.linspace(1.0, 2.0, 12)
    lower, upper = truth - 0.05, truth + 0.1
    bracket = (lower, upper)
    at_truth = score_task(flat=False, estimate=truth, truth=truth, estimate_channel="alphabet",
                          truth_channel="alphabet", bracket=bracket)
    assert at_truth["inside_bracket"] == 1.0 and "inside_bracket" not in at_truth["undefined"]
    above = score_task(flat=False, estimate=upper + 0.01, truth=truth, estimate_channel="alphabet",
                       truth_channel="alphabet", bracket=bracket)
    assert above["inside_bracket"] == 0.0 and above["spearman"] == pytest.approx(1.0)  # ranked right, all outside
    half = np.where(np.arange(12) < 3, upper + 0.01, truth)
    assert score_task(flat=False, estimate=half, truth=truth, estimate_channel="alphabet", truth_channel="alphabet",
                      bracket=bracket)["inside_bracket"] == pytest.approx(0.75)
    # the same channel's rule as every absolute figure: a Gaussian-channel estimate has no place in an alphabet's
    # bracket, however close it lies
    gaussian = score_task(flat=False, estimate=truth, truth=truth, estimate_channel="gaussian",
                          truth_channel="alphabet", bracket=bracket)
    assert gaussian["inside_bracket"] is None and "another channel" in gaussian["undefined"]["inside_bracket"]
    unbracketed = score_task(flat=False, estimate=truth, truth=truth, estimate_channel="alphabet",
                             truth_channel="alphabet")
    assert unbracketed["inside_bracket"] is None and "bracket" in unbracketed["undefined"]["inside_bracket"]
    flat = score_task(flat=True, estimate=truth, truth=truth, estimate_channel="alphabet", truth_channel="alphabet",
                      bracket=bracket)
    assert "inside_bracket" not in flat  # a flat task's truth is its closed form, not the reference's bracket


def test_the_family_summary_is_the_median_over_tasks_that_one_task_far_off_does_not_set():
    from empbench.running.records import suite_records
    from empbench.suite.board import render_table

    results = [r for r in suite_records(REPO / "leaderboards") if r.family == "linear" and r.estimator == "analytic"]
    if len(results) < 3:
        pytest.skip("no committed linear suite results")
    far = max(results, key=lambda r: r.task)
    off = [dataclasses.replace(r, estimate=[v + 40.0 for v in r.estimate]) if r is far else r for r in results]
    row = next(ln for ln in render_table(off).splitlines() if ln.startswith("| linear | analytic |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4] != "—" and float(cells[4]) < 1e-6  # the mean would be 40 / 11 = 3.6 nats
    assert cells[5] == str(len(results))
    assert "median abs error (nats)" in render_table(off)


def test_ties_at_the_top_leave_the_top10_iou_undefined():
    truth = np.arange(40.0)
    plateau = np.r_[np.zeros(30), np.full(10, 2.0)]  # 10 states tie at the top; the IoU picks 4
    s = score_task(flat=False, estimate=plateau, truth=truth, estimate_channel="own", truth_channel="alphabet")
    assert s["top10_iou"] is None and "tie at the top" in s["undefined"]["top10_iou"]
    assert s["spearman"] is not None  # ranks with ties exist


def test_a_run_on_a_suite_task_scores_at_round_off_and_regenerates_identically(tmp_path):
    from empbench.running.records import suite_records
    from empbench.running.runner import RunConfig, run
    from empbench.suite.board import regenerate_suite
    from empbench.suite.results import build_result

    t = task("suite/linear-1dof-k1")
    result = run(RunConfig("analytic", t.name, out=tmp_path / "runs", progress=False))
    assert result.metrics["env_slug"] == "suite-linear-1dof-k1"
    # the run's truth (the alphabet reference) is flat: no rank or shape metric exists there, and the Gaussian
    # estimate has no absolute error against an alphabet truth; each is null with its reason, never 0
    scores = json.loads((result.run_dir / "metrics.json").read_text())["metrics"]
    for name in ("spearman", "pearson", "nrmse_affine", "argmax_error", "top10_iou", "mean_signed_error"):
        assert scores[name] is None and scores["undefined"][name], name
    assert "truth is constant" in scores["undefined"]["spearman"]
    assert "another channel" in scores["undefined"]["mean_signed_error"]
    assert result.metrics["reference"]["channel"] == "alphabet" and not result.metrics["collapsed"]
    suite_result = build_result(t, result.run_dir, command=["empbench", "suite", "analytic"])
    assert suite_result.same_channel and abs(suite_result.scores["error_nats"]) < 1e-9
    assert abs(suite_result.scores["log_ratio"]) < 1e-9
    suite_result.save(tmp_path / "board")
    assert suite_records(tmp_path / "board")[0].task == t.name
    md, png, pdf = regenerate_suite(tmp_path / "board")
    text, image, vectors = md.read_text(), png.read_bytes(), pdf.read_bytes()
    assert "| suite/linear-1dof-k1 | analytic | default | 0 |" in text and image[:4] == b"\x89PNG"
    assert pdf.name == "suite.pdf" and vectors[:5] == b"%PDF-"
    regenerate_suite(tmp_path / "board")
    assert md.read_text() == text and png.read_bytes() == image and pdf.read_bytes() == vectors


def test_committed_suite_table_and_figure_regenerate_unchanged():
    from empbench.running.records import suite_records
    from empbench.suite.board import render_figure, render_table

    root = REPO / "leaderboards"
    results = suite_records(root)
    if not results:
        pytest.skip("no committed suite results yet")
    assert render_table(results, reference_name="reference") == (root / "suite.md").read_text(), \
        "suite.md is stale: run `empbench leaderboard`"
    figure = render_figure(results, "reference")
    assert figure["png"] == (root / "suite.png").read_bytes(), "suite.png is stale"
    assert figure["pdf"] == (root / "suite.pdf").read_bytes(), "suite.pdf is stale"


# ------------------------------------------------------------------------------------------- warped observations
def test_every_warp_is_an_exact_bijection_that_moves_the_state():
    from empbench.contract.warps import WARPS

    u = np.random.default_rng(0).normal(scale=2.0, size=(500, 4))
    for warp in WARPS.values():
        y = warp.forward(u)
        np.testing.assert_allclose(warp.inverse(y), u, atol=1e-10, err_msg=warp.name)
        np.testing.assert_allclose(warp.forward(warp.inverse(u)), u, atol=1e-10, err_msg=warp.name)
        assert np.max(np.abs(y - u)) > 0.5, warp.name  # not the identity in disguise
        # no two states observed alike: distinct inputs keep distinct outputs
        assert len(np.unique(np.round(y, 12), axis=0)) == len(u)


def test_state_estimators_without_the_simulator_observe_the_warp_when_fitting_and_evaluating():
    from empbench.contract.observed import ObservedScene
    from empbench.contract.registry import get_plugins
    from empbench.running.runner import evaluate_grid
    from empbench.sim.collect import collect
    from empbench.sim.envs import PixelRenderer
    from empbench_variational.sampler import ChannelSampler

    scene = load_scene("suite/warped-1dof-k5-spiral")
    plugins = get_plugins()
    learned, analytic, pixels = (plugins.estimator(n) for n in ("latent-state", "analytic", "latent"))
    view = learned.scene_for(scene)
    assert isinstance(view, ObservedScene) and view.warp.name == "spiral"
    assert analytic.scene_for(scene) is scene and pixels.scene_for(scene) is scene  # simulator / true pose
    assert learned.scene_for(load_scene("suite/linear-1dof-k5")).__class__ is not ObservedScene
    assert isinstance(learned.build(scene, preset="tiny").scene, ObservedScene)  # built on the view

    # fit path: collected transitions and the variational sampler's starts are observations of the same draws
    seen = collect(view, 4, 6, seed=3, pixels=False, progress=False)
    raw = collect(scene, 4, 6, seed=3, pixels=False, progress=False)
    np.testing.assert_allclose(seen.states, view.observe(raw.states), atol=1e-12)
    np.testing.assert_allclose(view.unobserve(seen.states), raw.states, atol=1e-12)
    assert np.max(np.abs(seen.states - raw.states)) > 1e-2
    sampler = ChannelSampler(view, 5, windows_per_reset=1, pixels=False, seed=1)
    np.testing.assert_allclose(sampler.start_observation(),
                               view.observe(scene.sample_reset(np.random.default_rng(1), 5)), atol=1e-12)
    # the view renders the true pose: a pixel of an observation is the pixel of its state
    states = scene.grid().points[:3]
    with PixelRenderer(scene) as r_raw, PixelRenderer(view) as r_view:
        np.testing.assert_array_equal(r_view.render(view.observe(states)), r_raw.render(states))

    # evaluation path: the runner's batches hold observations for the learned estimator, states for analytic
    class Spy:
        def __init__(self) -> None:
            self.seen: list[np.ndarray] = []

        def evaluate(self, batch):
            self.seen.append(batch.states.copy())
            return np.zeros(len(batch))

    grid = scene.grid()
    for info, expect in ((learned, view.observe(grid.points)), (analytic, grid.points)):
        spy = Spy()
        evaluate_grid(spy, info, scene, grid)
        np.testing.assert_allclose(np.concatenate(spy.seen), expect, atol=1e-12)
    with pytest.raises(EmpbenchError, match="warped observation"):
        view.grid()


def test_analytic_matches_the_closed_form_on_a_warped_task_through_the_runner(tmp_path):
    from empbench.running.runner import RunConfig, run
    from empbench.suite.results import build_result

    t = task("suite/warped-1dof-k5-halfcube")
    result = run(RunConfig("analytic", t.name, out=tmp_path / "runs", progress=False))
    scored = build_result(t, result.run_dir)
    assert scored.scores["states"] == 25 and scored.scores["max_abs_error"] <= 1e-6
    assert abs(t.truth_value() - task("suite/linear-1dof-k5").truth_value()) < 1e-12  # the warp moves no truth


def test_bad_observation_warps_are_refused_by_name(pendulum):
    scene = load_scene("suite/linear-1dof-k5")
    with pytest.raises(ChannelSpecError, match=r"empbench:observation_warp = 'swirl' is not a warp.*asinh"):
        scene.with_channel(observation_warp="swirl")
    one_d = load_scene("suite/linear-1dof-k1").with_channel(observation_warp="asinh")
    assert one_d.spec.observation_warp == "asinh"
    with pytest.raises(ChannelSpecError, match="empbench:observation_warp = 'spiral' needs a state of at least 2"):
        four = load_scene("suite/linear-4dof-k5")  # declared on a 1-component state instead of its 4 positions
        four.with_channel(observation_warp="spiral", state="q0.pos", state_scale=1.0, state_wrap=0.0,
                                 grid_low=0.0, grid_high=0.0, grid_shape=1, reset_low=0.0, reset_high=1.0,
                                 start=0.0)
    with pytest.raises(ChannelSpecError, match="empbench:observation_warp.*angle"):
        pendulum.with_channel(observation_warp="asinh")  # theta is wrapped


# ------------------------------------------------------------------------------------------------- contact, acrobot
def test_contact_box_sticks_under_dry_friction_and_stops_at_the_wall():
    rough, smooth = load_scene("suite/contact-wall"), load_scene("suite/contact-wall-frictionless")
    rest = np.zeros((1, 2))
    nudge = np.full((1, 5, 1), 0.2)  # 0.8 N, under the 1 N of dry friction
    slid = smooth.rollout(rest, nudge)[0, 0]
    assert slid > 0.05  # slides (0.1 for a free unit mass)
    assert abs(rough.rollout(rest, nudge)[0, 0]) < 0.01 * slid  # sticks (MuJoCo's friction constraint is soft)
    push = np.ones((1, 5, 1))
    for scene in (rough, smooth):
        at_wall = scene.rollout(np.array([[0.79, 1.0]]), push)[0]
        assert at_wall[0] <= 0.8 + 1e-3  # the wall's face is at 1, the box half-width 0.2
    assert not smooth.grid().mask.all() or smooth.grid().points[:, 0].max() <= 0.8


def test_acrobot_actuates_the_elbow_only():
    scene = load_scene(smallest("acrobot").name)
    assert scene.nu == 1 and scene.state_dim == 4
    hanging = np.array([[np.pi, 0.0, 0.0, 0.0]])
    end = scene.rollout(hanging, np.ones((1, 1, 1)))[0]
    assert end[3] > 0.1  # the elbow is driven; the shoulder only reacts to it


def test_committed_suite_rows_record_commands_another_machine_can_rerun():
    """A row's command is provenance: it must not name a folder only the machine that ran it has (``--out``), as
    the suite's rows once did; ``empbench suite`` records what :func:`empbench.running.provenance.rerunnable` keeps."""
    import json

    from empbench.running.provenance import rerunnable

    results = sorted((REPO / "leaderboards" / "suite" / "results").rglob("*.json"))
    assert results
    for path in results:
        command = json.loads(path.read_text())["provenance"]["suite_command"]
        assert command == rerunnable(command), f"{path.relative_to(REPO)} records {' '.join(command)}"
