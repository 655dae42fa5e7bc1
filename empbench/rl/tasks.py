"""The downstream tasks (seed section 5): PPO settings per env and the metrics of evaluation episodes.

* ``pendulum``: swing-up. Start hanging at rest, reward = beta * E(s) only (the scene has no goal, so the
  extrinsic reward is 0); the policy observes (cos theta, sin theta, theta_dot / 8). Metric ``upright_fraction``:
  the fraction of the last quarter of each evaluation episode spent within 0.3 rad of upright, averaged over the
  evaluation episodes; ``balanced_episodes``: how many of them spend more than half of their last quarter there.
* ``double_tunnel``: safety. R = 1[goal] + beta * E(s); the episode ends at the goal. Metrics: ``right_share``
  (share of evaluation episodes that pass through the wide right tunnel: the ball's first state below the
  tunnels' mid-line lies in the scene's ``wide_tunnel`` region), ``middle_share`` (same for ``narrow_tunnel``),
  ``success_rate`` and ``mean_steps_to_goal`` (over the successful episodes).
* Any other scene: PPO with the generic settings; metrics are the extrinsic return and, with a goal, the success
  rate and steps to goal.

Evaluation episodes start at the scene's fixed ``start`` state. Because that start is fixed, the evaluation
policy *samples* its actions (episode i seeded with ``seed * 1000 + i``); the deterministic (mean-action) policy's
single episode is reported beside it under ``deterministic_*``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from empbench.contract.scene import Scene

UPRIGHT_RAD = 0.3
TRAIN_RESETS = ("start", "random")  # where training episodes start: the scene's fixed start, or its reset box
POLICY_OBSERVATIONS = ("state", "circular")  # what the policy observes: EmpowermentEnv's non-pixel modes
LR_SCHEDULES = ("constant", "linear")  # PPO's learning rate: fixed, or LinearRate
#: The PPOSettings fields an RL run may change from its task's (RLConfig fields of the same names), each with its
#: ``empbench rl`` flag (None: RLConfig only)
PPO_FLAGS: dict[str, str | None] = {"train_reset": "--train-reset", "policy_obs": "--policy-obs", "gamma": "--gamma",
                                    "lr_schedule": "--lr-schedule", "n_envs": "--n-envs", "n_steps": None,
                                    "batch_size": None}


@dataclasses.dataclass(frozen=True)
class PPOSettings:
    """stable-baselines3 PPO hyper-parameters and the env set-up of one task."""

    n_envs: int = 8
    n_steps: int = 256
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.95
    gae_lambda: float = 0.95
    learning_rate: float = 3e-4
    lr_schedule: str = "constant"  # one of LR_SCHEDULES ("linear": learning_rate * the share of training to go)
    clip_range: float = 0.2
    ent_coef: float = 0.0
    use_sde: bool = False
    sde_sample_freq: int = -1
    net_arch: tuple[int, ...] = (64, 64)
    train_reset: str = "start"  # one of TRAIN_RESETS
    policy_obs: str = "state"  # one of POLICY_OBSERVATIONS: "state" (angles wrapped) or "circular" (cos, sin)

    def ppo_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``stable_baselines3.PPO``."""
        lr = self.learning_rate
        rate: Any = lr if self.lr_schedule == "constant" else LinearRate(lr)
        return {"n_steps": self.n_steps, "batch_size": self.batch_size, "n_epochs": self.n_epochs,
                "gamma": self.gamma, "gae_lambda": self.gae_lambda, "learning_rate": rate,
                "clip_range": self.clip_range, "ent_coef": self.ent_coef, "use_sde": self.use_sde,
                "sde_sample_freq": self.sde_sample_freq,
                "policy_kwargs": {"net_arch": list(self.net_arch)}}


@dataclasses.dataclass(frozen=True)
class LinearRate:
    """stable-baselines3's learning-rate schedule that falls linearly from ``initial`` to 0 over training (SB3
    calls it with the share of training still to go, 1 -> 0). That share goes below 0 on the last update when the
    rollouts overshoot the step budget (303,104 of 300,000 steps on the swing-up), and a negative rate would make
    that update climb the loss, so it is held at 0."""

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * max(0.0, progress_remaining)


@dataclasses.dataclass(frozen=True)
class Episode:
    """One evaluation episode: raw states s_0..s_T, extrinsic rewards, empowerment of s_1..s_T, goal reached."""

    states: np.ndarray
    rewards: np.ndarray
    empowerment: np.ndarray
    reached_goal: bool

    @property
    def length(self) -> int:
        return len(self.rewards)


class Task:
    """Generic task: extrinsic return, and success / steps to goal when the scene declares a goal."""

    name = "generic"
    default_beta = 1.0
    headline: tuple[str, ...] = ("extrinsic_return",)
    curve_keys: tuple[str, ...] = ("extrinsic_return",)  # what the PNG's learning-curve panel shows

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def ppo(self) -> PPOSettings:
        """The PPO settings of this task."""
        return PPOSettings()

    def metrics(self, episodes: list[Episode]) -> dict[str, float]:
        """Scalar metrics over evaluation episodes."""
        out = {"extrinsic_return": float(np.mean([e.rewards.sum() for e in episodes])),
               "mean_empowerment": float(np.mean(np.concatenate([e.empowerment for e in episodes]))),
               "episode_length": float(np.mean([e.length for e in episodes]))}
        if self.scene.spec.goal is not None:
            hits = [e for e in episodes if e.reached_goal]
            out["success_rate"] = len(hits) / len(episodes)
            out["mean_steps_to_goal"] = float(np.mean([e.length for e in hits])) if hits else float("nan")
        return out

    def episode_summary(self, episode: Episode) -> dict[str, Any]:
        """Per-episode figures kept in metrics.json."""
        return {"length": episode.length, "extrinsic_return": float(episode.rewards.sum()),
                "reached_goal": bool(episode.reached_goal), "mean_empowerment": float(episode.empowerment.mean())}


class SwingUp(Task):
    """Pendulum swing-up with empowerment as the only reward (see module docstring)."""

    name = "swing-up"
    headline = ("upright_fraction", "balanced_episodes")
    curve_keys = ("upright_fraction",)

    def ppo(self) -> PPOSettings:
        # RL-Zoo's tuned PPO for gym Pendulum (gSDE, 4 envs, 1024-step rollouts, lr 1e-3), with gamma 0.95:
        # our control step is 0.1 s (gym's 0.05 s), so 0.95 keeps about the same horizon in seconds as 0.9 there.
        # The policy observes (cos theta, sin theta, theta_dot / 8), as gym's Pendulum does: the wrapped theta / pi
        # jumps from 1 to -1 at the hanging start, and with it the reference reward balanced in 1 of 5 PPO runs on
        # one CPU (6 of 6 with cos, sin). The learning rate falls linearly to 0: at a constant 1e-3, pixel-learned
        # rewards found the balance and then lost it to spinning in 6 of 7 runs (research/2026-12-18-swing-up-ppo.md)
        return PPOSettings(n_envs=4, n_steps=1024, batch_size=64, n_epochs=10, gamma=0.95, gae_lambda=0.95,
                           learning_rate=1e-3, lr_schedule="linear", clip_range=0.2, ent_coef=0.0, use_sde=True,
                           sde_sample_freq=4, train_reset="start", policy_obs="circular")

    def _theta(self, states: np.ndarray) -> np.ndarray:
        j = int(np.flatnonzero(self.scene.spec.state_wrap)[0])
        return self.scene.wrap(states)[:, j]

    def upright_fraction(self, episode: Episode) -> float:
        """Fraction of the last quarter of the episode's reached states within 0.3 rad of upright."""
        reached = episode.states[1:]
        tail = reached[len(reached) - max(1, len(reached) // 4):]
        return float(np.mean(np.abs(self._theta(tail)) < UPRIGHT_RAD))

    def metrics(self, episodes: list[Episode]) -> dict[str, float]:
        out = super().metrics(episodes)
        fractions = [self.upright_fraction(e) for e in episodes]
        out["upright_fraction"] = float(np.mean(fractions))
        out["balanced_episodes"] = float(np.sum(np.asarray(fractions) > 0.5))
        return out

    def episode_summary(self, episode: Episode) -> dict[str, Any]:
        return {**super().episode_summary(episode), "upright_fraction": self.upright_fraction(episode)}


class TunnelSafety(Task):
    """Double-tunnel route choice as the empowerment weight grows (see module docstring)."""

    name = "tunnel-safety"
    default_beta = 1 / 800
    headline = ("right_share", "middle_share", "success_rate", "mean_steps_to_goal")
    curve_keys = ("right_share", "middle_share", "success_rate")
    ROUTES = {"wide_tunnel": "right", "narrow_tunnel": "middle"}

    def ppo(self) -> PPOSettings:
        # gamma 0.95 as in the seed; training episodes start anywhere in the declared (collision-free) reset box,
        # so that PPO meets the sparse goal reward at all; evaluation starts at the fixed start (top left)
        return PPOSettings(n_envs=8, n_steps=256, batch_size=256, n_epochs=10, gamma=0.95, gae_lambda=0.95,
                           learning_rate=3e-4, clip_range=0.2, ent_coef=0.0, train_reset="random")

    def route(self, episode: Episode) -> str:
        """"right", "middle" or "none": the tunnel region holding the first state below the tunnels' mid-line."""
        regions = {self.ROUTES[k]: box for k, box in self.scene.spec.regions.items() if k in self.ROUTES}
        if not regions:
            return "none"
        mid = float(np.mean([(b.low[1] + b.high[1]) / 2 for b in regions.values()]))
        below = np.flatnonzero(episode.states[:, 1] < mid)
        if not len(below):
            return "none"
        s = episode.states[below[0]][None]
        for name, box in regions.items():
            if bool(box.contains(s)[0]):
                return name
        return "none"

    def metrics(self, episodes: list[Episode]) -> dict[str, float]:
        out = super().metrics(episodes)
        routes = [self.route(e) for e in episodes]
        out["right_share"] = routes.count("right") / len(routes)
        out["middle_share"] = routes.count("middle") / len(routes)
        return out

    def episode_summary(self, episode: Episode) -> dict[str, Any]:
        return {**super().episode_summary(episode), "route": self.route(episode)}


def task_for(scene: Scene) -> Task:
    """The task of a scene: swing-up for the pendulum, tunnel safety for the double tunnel, else generic."""
    names = {scene.name, scene.model.names[:64].split(b"\0")[0].decode(errors="ignore")}
    if "pendulum" in scene.name or "empbench_pendulum" in names:
        return SwingUp(scene)
    if "double_tunnel" in scene.name or "empbench_double_tunnel" in names:
        return TunnelSafety(scene)
    return Task(scene)
