"""The training callback: per-rollout learning curves into the recording, and periodic evaluations."""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class TrainingLog(BaseCallback):
    """Logs, at the end of every PPO rollout, the means over the episodes finished in it: ``train/episode/
    extrinsic_return`` (Monitor's), ``intrinsic_return`` (sum of beta * E), ``mean_empowerment`` and ``length``;
    after each PPO update, its losses under ``train/ppo/...``; and, at the first rollout end past every
    ``eval_every`` env steps, the task metrics of ``eval_episodes`` evaluation episodes under ``train/eval/...``
    (kept in :attr:`curve`; echoed to stderr when ``echo``)."""

    def __init__(self, task: Any, scene: Any, source: Any, recording: Any, *, eval_every: int, eval_episodes: int,
                 seed: int, sde_sample_freq: int = -1, obs: str = "state", echo: bool = False) -> None:
        super().__init__(verbose=0)
        self.task = task
        self.scene = scene
        self.source = source
        self.recording = recording
        self.eval_every = int(eval_every)
        self.eval_episodes = int(eval_episodes)
        self.seed = int(seed)
        self.sde_sample_freq = sde_sample_freq
        self.obs = obs
        self.echo = echo
        self.curve: list[dict[str, Any]] = []
        self.eval_seconds = 0.0
        self._next_eval = self.eval_every
        self._episodes: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            if "episode" in info and "episode_intrinsic" in info:
                ep, ei = info["episode"], info["episode_intrinsic"]
                self._episodes.append({"extrinsic_return": float(ep["r"]), "intrinsic_return": ei["r"],
                                       "mean_empowerment": ei["e_mean"], "length": float(ep["l"])})
        return True

    def _on_rollout_start(self) -> None:
        values = {f"ppo/{k.split('/', 1)[-1]}": v for k, v in self.model.logger.name_to_value.items()
                  if k.startswith("train/") and np.isfinite(v)}
        if values:
            self.recording.log_scalars(self.num_timesteps, values)

    def _on_rollout_end(self) -> None:
        if self._episodes:
            keys = self._episodes[0].keys()
            self.recording.log_scalars(self.num_timesteps, {f"episode/{k}": float(np.mean([e[k] for e in
                                                                                     self._episodes]))
                                                            for k in keys})
            self._episodes = []
        # evaluate between rollouts only: an evaluation resamples gSDE noise, which must not leak into a rollout
        if self.eval_every and self.num_timesteps >= self._next_eval:
            while self._next_eval <= self.num_timesteps:
                self._next_eval += self.eval_every
            self._evaluate()

    def _evaluate(self) -> None:
        from empbench.rl.evaluate import run_episode

        t0 = time.perf_counter()
        episodes = [run_episode(self.model, self.scene, self.source, seed=self.seed * 1000 + 500 + i,
                                deterministic=False, sde_sample_freq=self.sde_sample_freq, obs=self.obs)
                    for i in range(self.eval_episodes)]
        self.add_point(self.num_timesteps, self.task.metrics(episodes))
        self.eval_seconds += time.perf_counter() - t0

    def add_point(self, step: int, scores: dict[str, float]) -> None:
        """Add one point to the evaluation curve (and the recording)."""
        self.curve.append({"step": int(step), **{k: float(v) for k, v in scores.items()}})
        self.recording.log_scalars(int(step), {f"eval/{k}": v for k, v in scores.items()})
        self.recording.flush()
        if self.echo:
            shown = ", ".join(f"{k} {scores[k]:.3g}" for k in (*self.task.headline, "mean_empowerment") if k in scores)
            print(f"[empbench rl] step {int(step)}: {shown}", file=sys.stderr, flush=True)
