"""The analytic (linearisation + water-filling) estimator."""

from __future__ import annotations

import numpy as np
import pytest

from empbench.contract.estimator import StateBatch
from empbench.contract.registry import get_plugins
from empbench.maths.channel import gaussian_capacity
from empbench.sim.scenes import load_scene
from empbench_analytic import channel_matrices


def exact_point_mass_jacobian(scene) -> np.ndarray:
    """d (x, y, vx, vy)/scale after k control steps w.r.t. the actions, from the semi-implicit Euler recurrence
    v += h F/m, x += h v written out in numpy (independent of MuJoCo)."""
    h, n_sub, k = scene.model.opt.timestep, scene.n_substeps, scene.horizon
    mass = scene.model.body_mass[1]
    gears = scene.model.actuator_gear[:, 0]
    jac = np.zeros((4, 2 * k))
    for axis in range(2):
        for step in range(k):
            x = v = 0.0
            for t in range(k * n_sub):
                force = gears[axis] if t // n_sub == step else 0.0
                v += h * force / mass
                x += h * v
            jac[axis, 2 * step + axis] = x
            jac[2 + axis, 2 * step + axis] = v
    return jac / scene.spec.state_scale[:, None]


def test_free_point_mass_gives_a_flat_landscape_equal_to_the_closed_form(data_dir):
    scene = load_scene(str(data_dir / "point_mass.xml"))
    grid = scene.grid()
    est = get_plugins().estimator("analytic").build(scene)
    values = est.evaluate(StateBatch.from_states(scene, grid.points))
    expected = gaussian_capacity(exact_point_mass_jacobian(scene), scene.spec.power, noise=scene.spec.noise_variance)
    assert np.ptp(values) < 1e-6
    assert values == pytest.approx(np.full(len(values), expected), rel=1e-5)


def test_jacobian_of_the_tunnel_in_open_space_is_a_row_of_identity_blocks(tunnel):
    jac = channel_matrices(tunnel, np.array([[-5.0, 8.0]]))[0]
    # each action step moves the ball by (almost exactly) 0.5 * a units = 0.05 * a normalised
    blocks = jac.reshape(2, tunnel.horizon, 2).transpose(1, 0, 2)
    for b in blocks:
        assert b == pytest.approx(0.05 * np.eye(2), abs=2e-3)


def test_analytic_pendulum_ranks_upright_rest_above_hanging_rest(pendulum):
    est = get_plugins().estimator("analytic").build(pendulum)
    up, down = est.evaluate(StateBatch.from_states(pendulum, np.array([[0.0, 0.0], [np.pi, 0.0]])))
    assert up > down > 0
