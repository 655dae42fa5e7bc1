"""The built-in scenes: declared channels, physics as specified, exact state access, masks."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from empbench.contract.scene import Scene
from empbench.sim.scenes import builtin_xml_path, load_scene


def test_scene_files_ship_inside_the_package():
    for name in ("pendulum", "double_tunnel"):
        path = builtin_xml_path(name)
        assert path.is_file() and path.suffix == ".xml"


def test_pendulum_channel_is_declared_as_the_guide_says(pendulum):
    spec = pendulum.spec
    assert spec.control_dt == pytest.approx(0.1) and spec.horizon == 5
    assert pendulum.n_substeps * pendulum.model.opt.timestep == pytest.approx(0.1)
    assert spec.state_labels == ("hinge.pos", "hinge.vel")
    assert spec.noise_std == pytest.approx(0.05) and spec.noise_variance == pytest.approx(0.0025)
    assert np.allclose(spec.state_scale, [math.pi, 8])
    assert spec.grid_shape == (21, 21) and spec.frames == 2
    assert pendulum.model.opt.gravity[2] == pytest.approx(-10)
    assert pendulum.model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4  # mjd_transitionFD needs it
    assert pendulum.model.actuator_gear[0, 0] * spec.action_high[0] == pytest.approx(2.0)  # max torque 2


def test_pendulum_physics_upright_unstable_hanging_stable(pendulum):
    zero = np.zeros((1, 1, 1))
    up = pendulum.rollout(np.array([[0.05, 0.0]]), zero)[0]
    assert abs(up[0]) > 0.05  # falls away from upright
    down = pendulum.rollout(np.array([[math.pi, 0.0]]), zero)[0]
    assert down == pytest.approx([math.pi, 0.0], abs=1e-9)  # hanging at rest stays


def test_pendulum_is_a_unit_point_mass_with_g_10(pendulum):
    # theta_ddot = (g / l) sin(theta) + torque / (m l^2) with m = l = 1, g = 10, torque = 2 u
    m, d = pendulum.model, mujoco.MjData(pendulum.model)
    for theta, u in ((0.3, 0.0), (1.0, 0.5), (-2.0, -1.0)):
        pendulum.write_state(d, np.array([theta, 0.0]))
        d.ctrl[:] = u
        mujoco.mj_forward(m, d)
        assert d.qacc[0] == pytest.approx(10 * math.sin(theta) + 2 * u, rel=1e-6)


def test_tunnel_moves_half_a_unit_per_step_and_walls_push_back(tunnel):
    free = tunnel.rollout(np.array([[-5.0, 8.0]]), np.array([[[1.0, -1.0]] * 3]), every_step=True)[0]
    steps = np.abs(np.diff(np.vstack([[-5.0, 8.0], free]), axis=0))
    assert np.all(steps <= 0.5 + 1e-6) and np.all(steps >= 0.49)
    # driving down into the dividing wall (top surface y = 5, ball radius 1) stops at the surface
    blocked = tunnel.rollout(np.array([[-5.0, 7.0]]), np.array([[[0.0, -1.0]] * 5]))[0]
    assert blocked[1] == pytest.approx(6.0, abs=0.05)
    # inside the narrow tunnel (|x| <= 1.5, radius 1) the ball cannot get past x = 0.5
    pushed = tunnel.rollout(np.array([[0.0, 0.0]]), np.array([[[1.0, 0.0]] * 5]))[0]
    assert pushed[0] == pytest.approx(0.5, abs=0.05)


def test_tunnel_rollouts_stay_in_the_box(tunnel):
    rng = np.random.default_rng(0)
    starts = tunnel.sample_reset(rng, 300)
    traj = tunnel.rollout(starts, rng.choice([-1.0, 0.0, 1.0], size=(300, 10, 2)), every_step=True)
    assert np.all(np.abs(traj) <= 9.0 + 0.15)


def test_tunnel_mask_excludes_walls_and_resets_are_collision_free(tunnel):
    grid = tunnel.grid()
    inside_wall = np.array([[-5.5, 0.5], [3.5, -0.5]])
    assert not tunnel.collision_free(inside_wall).any()
    assert 0 < grid.mask.sum() < grid.mask.size
    resets = tunnel.sample_reset(np.random.default_rng(1), 50)
    assert tunnel.collision_free(resets).all()
    assert {"narrow_tunnel", "wide_tunnel", "open_top", "open_bottom"} <= set(tunnel.spec.regions)


def test_state_write_read_is_exact(pendulum):
    d = mujoco.MjData(pendulum.model)
    state = np.array([1.2345678901, -3.21])
    pendulum.write_state(d, state)
    assert np.array_equal(pendulum.read_state(d), state)


def test_normalise_wraps_angles(pendulum):
    norm = pendulum.normalise(np.array([[math.pi + 0.1, 8.0], [-math.pi - 0.1, -4.0]]))
    assert norm[0, 0] == pytest.approx(-1 + 0.1 / math.pi) and norm[0, 1] == pytest.approx(1.0)
    assert norm[1, 0] == pytest.approx(1 - 0.1 / math.pi)


def test_rollout_matches_stepping_by_hand(pendulum):
    m, d = pendulum.model, mujoco.MjData(pendulum.model)
    actions = np.array([[[0.5], [-1.0], [0.2]]])
    pendulum.write_state(d, np.array([0.7, 1.0]))
    for a in actions[0]:
        d.ctrl[:] = a
        mujoco.mj_step(m, d, nstep=pendulum.n_substeps)
    assert np.allclose(pendulum.rollout(np.array([[0.7, 1.0]]), actions)[0], pendulum.read_state(d), atol=1e-12)


@pytest.mark.parametrize("task", ["dmc:pendulum-swingup", "dmc:cartpole-balance"])
def test_dm_control_tasks_load_with_an_empbench_channel(task):
    scene = load_scene(task)
    assert isinstance(scene, Scene) and scene.nu == 1
    grid = scene.grid()
    assert len(grid.varying) == 2
    final = scene.rollout(grid.points[:3], np.zeros((3, scene.horizon, scene.nu)))
    assert final.shape == (3, scene.state_dim) and np.all(np.isfinite(final))
