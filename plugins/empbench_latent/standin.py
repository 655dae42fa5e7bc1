"""A development stand-in for the reference landscape: exact linearised water-filling in true normalised state
coordinates (GUIDE section 4: it ranks like the Blahut-Arimoto reference).

J = d s_{t+k} / d a (normalised final state w.r.t. the flattened k-step action sequence) by central finite
differences of ``scene.rollout`` around the zero-action rollout, then ``gaussian_capacity(J, P, N)`` with the
scene's declared power P and noise variance N = noise_std^2. Nats.
"""

from __future__ import annotations

import numpy as np

from empbench.channel import gaussian_capacity
from empbench.scene import Scene


def linearised_jacobians(scene: Scene, raw_states: np.ndarray, *, eps: float = 1e-4) -> np.ndarray:
    raw_states = np.atleast_2d(np.asarray(raw_states, dtype=np.float64))
    n, k, nu = len(raw_states), scene.horizon, scene.nu
    m = k * nu
    base = np.zeros((m, k, nu))
    pert = np.concatenate([base + eps * np.eye(m).reshape(m, k, nu), base - eps * np.eye(m).reshape(m, k, nu)])
    acts = np.broadcast_to(pert, (n,) + pert.shape).reshape(n * 2 * m, k, nu)
    starts = np.repeat(raw_states, 2 * m, axis=0)
    out = scene.rollout(starts, acts).reshape(n, 2, m, -1)
    diff = scene.wrap(out[:, 0] - out[:, 1]) / scene.spec.state_scale  # (n, m, d)
    return np.swapaxes(diff / (2 * eps), -1, -2)  # (n, d, m)


def linearised_landscape(scene: Scene, raw_states: np.ndarray, *, eps: float = 1e-4) -> np.ndarray:
    J = linearised_jacobians(scene, raw_states, eps=eps)
    return gaussian_capacity(J, scene.spec.power, scene.spec.noise_std ** 2)
