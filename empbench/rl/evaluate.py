"""Evaluation episodes of a trained policy from the scene's fixed start, with the empowerment along the way."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from empbench.contract.scene import Scene
from empbench.rl.tasks import Episode
from empbench.sim.envs import EmpowermentEnv, PixelRenderer


def source_values(source: Any, scene: Scene, states: np.ndarray) -> np.ndarray:
    """Empowerment (nats) from a reward source at raw states, rendering pixels when the source needs them."""
    states = np.atleast_2d(states)
    if source.needs == "pixels":
        with PixelRenderer(scene) as renderer:
            return source.values(pixels=renderer.render(states))
    return source.values(states=states)


def run_episode(model: Any, scene: Scene, source: Any, *, seed: int, deterministic: bool,
                sde_sample_freq: int = -1, obs: str = "state") -> Episode:
    """One episode from the fixed start. A sampling policy draws its actions from torch seeded with ``seed``
    (and, with gSDE, a fresh exploration matrix every ``sde_sample_freq`` steps); the global torch RNG is
    restored afterwards so evaluating never changes what training does next. ``obs``: what the policy observes
    (:data:`empbench.sim.envs.OBSERVATIONS`, as in training)."""
    env = EmpowermentEnv(scene, obs=obs, reset="start")
    rng_state = torch.get_rng_state()
    try:
        torch.manual_seed(seed)
        obs, info = env.reset(seed=seed)
        states, rewards = [info["state"]], []
        uses_sde = bool(getattr(model, "use_sde", False))
        reached = False
        t = 0
        while True:
            if uses_sde and not deterministic and (t == 0 or (sde_sample_freq > 0 and t % sde_sample_freq == 0)):
                model.policy.reset_noise(1)
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            states.append(info["state"])
            rewards.append(float(reward))
            t += 1
            if terminated or truncated:
                reached = bool(terminated)
                break
    finally:
        torch.set_rng_state(rng_state)
        env.close()
    states_arr = np.asarray(states)
    return Episode(states_arr, np.asarray(rewards), source_values(source, scene, states_arr[1:]), reached)


def evaluate_policy(model: Any, scene: Scene, source: Any, *, episodes: int, seed: int,
                    sde_sample_freq: int = -1, obs: str = "state") -> tuple[list[Episode], Episode]:
    """``episodes`` sampled-action episodes (episode i seeded ``seed * 1000 + i``) and one deterministic one."""
    sampled = [run_episode(model, scene, source, seed=seed * 1000 + i, deterministic=False,
                           sde_sample_freq=sde_sample_freq, obs=obs) for i in range(episodes)]
    greedy = run_episode(model, scene, source, seed=seed * 1000, deterministic=True, obs=obs)
    return sampled, greedy
