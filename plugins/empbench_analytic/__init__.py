"""The ``analytic`` estimator (Salge, Glackin & Polani 2013): linearise the k-step dynamics and water-fill.

At each state the channel matrix is J = d s_{t+k} / d (a_t, ..., a_{t+k-1}), the Jacobian of the scaled final
state with respect to the flattened action sequence around the zero-action (nominal) rollout, computed by
central finite differences of full rollouts in MuJoCo (``mujoco.rollout``; this works with every integrator,
RK4 included, which ``mjd_transitionFD`` refuses). Empowerment = Gaussian channel capacity of J with the
scene's declared power P and noise variance N = noise_std**2 (closed-form water-filling on squared singular
values), in nats. A local linearisation cannot see a wall it is not already touching: expect it to miss the
tunnel effect; that is a finding, not a bug.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

import empbench
from empbench.contract.estimator import FitContext, StateBatch
from empbench.contract.presets import PresetInfo
from empbench.contract.scene import Scene
from empbench.maths.channel import gaussian_capacity

PRESETS = (PresetInfo("default", "recommended", "the linearised k-step channel of the known dynamics, water-filled",
                      "no fit; about 2,000 states/s"),)
EPSILON = 1e-3  # finite-difference step, in action units (actions span ~[-1, 1])


def channel_matrices(scene: Scene, states: np.ndarray, *, epsilon: float = EPSILON,
                     chunk: int = 256) -> np.ndarray:
    """Jacobians (n, d, k*nu) of the scaled final state w.r.t. the flattened action sequence at raw states."""
    states = np.atleast_2d(states)
    k, nu = scene.horizon, scene.nu
    n_in = k * nu
    nominal = np.zeros((k, nu))
    nominal = np.clip(nominal, scene.spec.action_low, scene.spec.action_high)
    eye = np.eye(n_in).reshape(n_in, k, nu) * epsilon
    perturbed = np.concatenate([nominal + eye, nominal - eye])  # (2 n_in, k, nu)
    out = np.empty((len(states), scene.state_dim, n_in))
    for lo in range(0, len(states), chunk):
        block = states[lo: lo + chunk]
        b = len(block)
        finals = scene.scaled(scene.rollout(np.repeat(block, 2 * n_in, axis=0), np.tile(perturbed, (b, 1, 1))))
        finals = finals.reshape(b, 2, n_in, -1)
        out[lo: lo + b] = np.swapaxes((finals[:, 0] - finals[:, 1]) / (2 * epsilon), 1, 2)
    return out


class AnalyticEstimator:
    """Linearised k-step channel + water-filling (see module docstring)."""

    def __init__(self, scene: Scene, *, preset: str = "default", seed: int = 0) -> None:
        self.scene = scene
        self.report: dict[str, float] = {}

    def fit(self, context: FitContext) -> None:
        """Nothing to learn: the Jacobians come from the simulator at evaluation time."""

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        spec = self.scene.spec
        jac = channel_matrices(self.scene, batch.states)
        rollouts = len(jac) * 2 * self.scene.action_dim
        self.report["eval_transitions"] = self.report.get("eval_transitions", 0) + rollouts * self.scene.horizon
        # states whose finite-difference rollouts were unstable (NaN, see Scene.rollout) get NaN, never a number
        ok = np.all(np.isfinite(jac), axis=(1, 2))
        out = np.full(len(jac), np.nan)
        if ok.any():
            out[ok] = gaussian_capacity(jac[ok], spec.power, noise=spec.noise_variance)
        return out


def _factory(scene: Scene, *, preset: str, seed: int, device: str) -> AnalyticEstimator:
    return AnalyticEstimator(scene, preset=preset, seed=seed)


@empbench.hookimpl
def register_estimators(register: Callable[..., None]) -> None:
    register("analytic", _factory, observation="state", needs_simulator=True, presets=PRESETS, channel="gaussian",
             description="Salge et al. 2013: finite-difference linearisation of the k-step dynamics + water-filling")
