"""Experience for the variational bound: k-step action sequences from the source, executed in the env.

:class:`ChannelSampler` runs ``n`` envs side by side. Each starts from the scene's own random-reset distribution
(``scene.sample_reset``, as :func:`empbench.sim.collect.collect` does), executes the k-step sequence it is given with
``scene.rollout`` (exact MuJoCo physics, no derivatives read), and then passes the end point through the channel
the scene declares: Gaussian noise of std ``noise_std`` on the end state in the declared *scaled* coordinates
(raw / state_scale, angles not wrapped), exactly as the Blahut-Arimoto reference adds it
(``plugins/empbench_reference/compute.py``). What the estimator observes of the end point is

* pixels: the rendered observation of the noisy end state (the same renderer the runner uses for grid states);
* state: the noisy end point as a displacement from the start, in scaled coordinates.

An env runs ``windows_per_reset`` windows before it is reset: the noisy end state becomes the next start (the
noise then acts as process noise on the simulator state, like ``collect(process_noise=...)``). With
``windows_per_reset=1`` the noise only ever touches the observation. No state outside the reset distribution or a
trajectory from it is ever written. ``transitions`` counts the control steps executed.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from empbench.contract.scene import Scene


class ChannelSampler:
    """``n`` envs of one scene, stepped one k-step window at a time (see module docstring)."""

    def __init__(self, scene: Scene, n: int, *, windows_per_reset: int, pixels: bool, seed: int) -> None:
        if n < 1 or windows_per_reset < 1:
            raise ValueError(f"need n >= 1 envs and windows_per_reset >= 1; got {n}, {windows_per_reset}")
        self.scene = scene
        self.n = int(n)
        self.windows_per_reset = int(windows_per_reset)
        self.pixels = bool(pixels)
        self.rng = np.random.default_rng(seed)
        self.transitions = 0
        self.resets = 0
        self._renderer = None
        if self.pixels:
            from empbench.sim.envs import PixelRenderer

            self._renderer = PixelRenderer(scene)
        self.states = np.empty((self.n, scene.state_dim))
        self.age = np.zeros(self.n, dtype=np.int64)
        self.obs: np.ndarray | None = None
        if self.pixels:
            self.obs = np.empty((self.n,) + self._renderer.shape, dtype=np.uint8)  # type: ignore[union-attr]
        self._reset(np.arange(self.n))

    # ------------------------------------------------------------------------------------------ stepping
    def _reset(self, idx: np.ndarray) -> None:
        if len(idx) == 0:
            return
        self.states[idx] = self.scene.sample_reset(self.rng, len(idx))
        self.age[idx] = 0
        self.resets += len(idx)
        if self.obs is not None:
            self.obs[idx] = self._renderer.render(self.states[idx])  # type: ignore[union-attr]

    def start_observation(self) -> np.ndarray:
        """The current start observations: uint8 frames (n, H, W, C) or raw states (n, d) (copies)."""
        return self.obs.copy() if self.obs is not None else self.states.copy()

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Execute action sequences (n, k, nu) from the current starts. Returns ``start`` (the observations the
        sequences were chosen from), ``end`` (the channel's output: frames or scaled displacements) and
        ``start_states`` / ``end_states`` (raw; for diagnostics only, never given to the networks of a pixel
        estimator). Then advances the envs, resetting those that ran ``windows_per_reset`` windows."""
        scene = self.scene
        start_obs = self.start_observation()
        start = self.states.copy()
        final = scene.rollout(start, actions)
        self.transitions += actions.shape[0] * actions.shape[1]
        noisy = final + self.rng.standard_normal(final.shape) * (scene.spec.noise_std * scene.spec.state_scale)
        if self.obs is not None:
            end = self._renderer.render(noisy)  # type: ignore[union-attr]
        else:
            end = scene.scaled(noisy) - scene.scaled(start)
        self.states[:] = scene.wrap(noisy)
        if self.obs is not None:
            self.obs[:] = end
        self.age += 1
        self._reset(np.flatnonzero(self.age >= self.windows_per_reset))
        return {"start": start_obs, "end": end, "start_states": start, "end_states": noisy}

    # -------------------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, str]]:
        """(arrays, strings) that restore this sampler exactly with :meth:`load_state_dict`."""
        arrays = {"states": self.states.copy(), "age": self.age.copy()}
        if self.obs is not None:
            arrays["obs"] = self.obs.copy()
        meta = {"rng": json.dumps(self.rng.bit_generator.state), "transitions": str(self.transitions),
                "resets": str(self.resets)}
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, Any], meta: dict[str, str]) -> None:
        self.states[:] = np.asarray(arrays["states"])
        self.age[:] = np.asarray(arrays["age"])
        if self.obs is not None:
            self.obs[:] = np.asarray(arrays["obs"])
        self.rng.bit_generator.state = json.loads(meta["rng"])
        self.transitions = int(meta["transitions"])
        self.resets = int(meta["resets"])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
