"""``empbench rl``: train PPO with r = r_ext + beta * E(s) and evaluate it on the env's downstream task.

The intrinsic reward's form (``--intrinsic``, :data:`empbench.rl.wrapper.INTRINSIC_FORMS`): ``raw`` (default, the
seed's) adds beta * E(s'); ``penalty`` adds beta * (E(s') - E_max), where E_max is the maximum of the estimator's
landscape over the scene's lookup grid (:func:`empbench.rl.sources.landscape_max`). Under goal termination a
positive per-step bonus pays the agent for staying out of the goal anywhere; the penalty keeps the differences
between states and makes every step cost, except at the landscape's maximum itself (so a large enough beta still
makes parking there beat reaching the goal; see docs/rl.md). E_max is recorded in metrics.json
(``empowerment_max``) for every lookup run.

A run writes, like ``empbench run``, into ``OUT/.<run-id>.partial`` and renames it to ``OUT/<run-id>`` when it is
complete; a failed run leaves ``OUT/<run-id>/error.json``. The folder holds ``metrics.json`` (task metrics over
the evaluation episodes, the learning curve, PPO settings, cost, provenance), ``rl.png`` (trajectories over the
landscape, evaluation curves), ``trajectories.npz`` and ``run.rrd`` (learning curves under ``train/``, the
landscape under ``landscape/estimate`` with every evaluation trajectory drawn over it as Points2D + LineStrips2D).

Everything is seeded: the estimator, PPO (``seed``), the training envs and the evaluation episodes; with one
torch thread (the default here) a run is reproducible on CPU.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import shutil
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from empbench import atomic
from empbench.errors import EmpbenchError
from empbench.estimator import FitContext
from empbench.plugins import get_plugins
from empbench.runner import (DEFAULT_OUT, check_writable, env_slug, git_commit, hardware, package_versions,
                             peak_rss_mb, seed_everything)
from empbench.scenes import load_scene

DEFAULT_STEPS = 200_000
DEFAULT_EVALS = 10  # evaluations during training (the learning curve)


@dataclasses.dataclass
class RLConfig:
    """Everything that defines an RL run (the CLI's flags). ``None`` fields take the task's default."""

    estimator: str
    env: str
    beta: float | None = None
    steps: int = DEFAULT_STEPS
    seed: int = 0
    preset: str | None = None
    reward_source: str = "lookup"
    intrinsic: str = "raw"
    lookup_refine: int = 3
    eval_episodes: int = 10
    evals: int = DEFAULT_EVALS
    train_reset: str | None = None
    gamma: float | None = None
    n_envs: int | None = None
    n_steps: int | None = None
    batch_size: int | None = None
    threads: int = 1
    out: Path = DEFAULT_OUT
    leaderboard: Path | None = None
    progress: bool = True
    command: list[str] | None = None

    def validate(self) -> None:
        """Raise :class:`EmpbenchError` naming the bad flag."""
        from empbench.rl.sources import REWARD_SOURCES
        from empbench.rl.wrapper import INTRINSIC_FORMS

        def whole(name: str, v: Any, lo: int) -> None:
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise EmpbenchError(f"--{name} must be a whole number >= {lo}, got {v!r}")

        whole("seed", self.seed, 0)
        whole("steps", self.steps, 1)
        whole("eval-episodes", self.eval_episodes, 1)
        whole("evals", self.evals, 0)
        whole("threads", self.threads, 1)
        whole("lookup-refine", self.lookup_refine, 1)
        for name in ("n_envs", "n_steps", "batch_size"):
            if getattr(self, name) is not None:
                whole(name.replace("_", "-"), getattr(self, name), 1)
        if self.beta is not None and (not np.isfinite(self.beta) or self.beta < 0):
            raise EmpbenchError(f"--beta must be a finite number >= 0, got {self.beta!r}")
        if self.reward_source not in REWARD_SOURCES:
            raise EmpbenchError(f"--reward-source must be one of {', '.join(REWARD_SOURCES)}, "
                                f"got {self.reward_source!r}")
        if self.intrinsic not in INTRINSIC_FORMS:
            raise EmpbenchError(f"--intrinsic must be one of {', '.join(INTRINSIC_FORMS)}, got {self.intrinsic!r}")
        if self.train_reset not in (None, "start", "random"):
            raise EmpbenchError(f"--train-reset must be 'start' or 'random', got {self.train_reset!r}")
        if self.gamma is not None and not 0 < self.gamma <= 1:
            raise EmpbenchError(f"--gamma must lie in (0, 1], got {self.gamma!r}")


@dataclasses.dataclass
class RLResult:
    """A finished RL run: its folder and its metrics.json content."""

    run_dir: Path
    metrics: dict[str, Any]


def beta_label(beta: float) -> str:
    """``0``, ``1/800`` (when 1/beta is a whole number) or the number itself."""
    if beta == 0:
        return "0"
    inv = 1.0 / beta
    if abs(inv - round(inv)) < 1e-6 * inv and round(inv) > 1:
        return f"1/{int(round(inv))}"
    return f"{beta:g}"


def beta_slug(beta: float) -> str:
    """A file-name-safe beta (``1/800`` -> ``1over800``)."""
    return beta_label(beta).replace("/", "over")


def intrinsic_slug(form: str) -> str:
    """The file-name part of an intrinsic-reward form: empty for ``raw`` (existing names stay valid), else
    ``-<form>`` (``-penalty``)."""
    return "" if form == "raw" else f"-{form}"


def reward_label(beta: float, form: str) -> str:
    """How the intrinsic reward reads in titles: ``1/800 x E`` or ``1/800 x (E - E_max)``."""
    return f"{beta_label(beta)} x " + ("E" if form == "raw" else "(E - E_max)")


def train(config: RLConfig) -> RLResult:
    """Train and evaluate one PPO agent (see module docstring)."""
    config.validate()
    import torch

    torch.set_num_threads(config.threads)
    from empbench.rl.tasks import task_for

    info = get_plugins().estimator(config.estimator)
    preset = info.resolve_preset(config.preset)
    scene = load_scene(config.env)
    task = task_for(scene)
    beta = task.default_beta if config.beta is None else float(config.beta)
    slug = env_slug(config.env)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S")
    run_id = (f"{stamp}-rl-{info.name}-{slug}-{config.reward_source}-{preset}{intrinsic_slug(config.intrinsic)}"
              f"-beta{beta_slug(beta)}-seed{config.seed}")
    out = Path(config.out)
    check_writable(out, "--out")
    staging, final = out / f".{run_id}.partial", out / run_id
    staging.mkdir(parents=True)
    from empbench.recording import Recording

    recording = Recording(staging / "run.rrd", run_id=run_id, layout="rl",
                          description=f"PPO on {config.env} ({task.name}) with intrinsic reward "
                                      f"{reward_label(beta, config.intrinsic)}, E = {info.name} empowerment "
                                      f"({config.reward_source}), seed {config.seed}")
    started = time.perf_counter()
    try:
        metrics = _stages(config, info, preset, scene, task, beta, slug, run_id, staging, recording, started)
        recording.close()
        os.replace(staging, final)
        if config.leaderboard is not None:
            from empbench.rl.leaderboard import write_result

            write_result(config.leaderboard, metrics)
        return RLResult(final, metrics)
    except BaseException as exc:
        recording.log_text(f"run failed: {type(exc).__name__}: {exc}", level="ERROR")
        recording.close()
        atomic.write_json(staging / "error.json", {
            "run_id": run_id, "kind": "rl", "estimator": info.name, "plugin": info.plugin, "env": config.env,
            "seed": config.seed, "preset": preset, "beta": beta, "reward_source": config.reward_source,
            "intrinsic": config.intrinsic, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
            "command": config.command or sys.argv,
        })
        if final.exists():
            shutil.rmtree(final)
        os.replace(staging, final)
        raise


def _make_venv(scene: Any, settings: Any, seed: int):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from empbench.envs import EmpowermentEnv

    def make():
        return Monitor(EmpowermentEnv(scene, obs="state", reset=settings.train_reset))

    venv = DummyVecEnv([make for _ in range(settings.n_envs)])
    venv.seed(seed)
    return venv


def _stages(config: RLConfig, info: Any, preset: str, scene: Any, task: Any, beta: float, slug: str, run_id: str,
            staging: Path, recording: Any, started: float) -> dict[str, Any]:
    from stable_baselines3 import PPO

    from empbench.rl.callback import TrainingLog
    from empbench.rl.evaluate import evaluate_policy
    from empbench.rl.sources import landscape_max, landscape_on, make_source
    from empbench.rl.wrapper import EmpowermentReward

    seed_everything(config.seed)
    # 1. the estimator (fitted as in `empbench run`) and the reward source built on it
    estimator = info.build(scene, preset=preset, seed=config.seed)
    context = FitContext(scene=scene, seed=config.seed, work_dir=staging / "work", recorder=recording,
                         progress=config.progress)
    context.work_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    estimator.fit(context)
    fit_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    source = make_source(config.reward_source, estimator, info, scene, refine=config.lookup_refine,
                         progress=config.progress)
    # E_max over the lookup grid: free for the lookup source, one grid evaluation for the direct one (penalty only)
    e_max = (landscape_max(source, estimator, info, scene, refine=config.lookup_refine, progress=config.progress)
             if config.reward_source == "lookup" or config.intrinsic == "penalty" else None)
    offset = e_max if config.intrinsic == "penalty" else 0.0
    source_seconds = time.perf_counter() - t0
    if config.reward_source == "lookup":
        land_grid, land_values = source.grid, source.raw.ravel()
    else:
        land_grid = scene.grid()
        land_values, _ = landscape_on(estimator, info, scene, land_grid, progress=config.progress)
    shutil.rmtree(context.work_dir, ignore_errors=True)  # checkpoints of the estimator are not part of the result

    # 2. PPO on the wrapped vector env
    settings = task.ppo()
    overrides = {k: getattr(config, k) for k in ("train_reset", "gamma", "n_envs", "n_steps", "batch_size")
                 if getattr(config, k) is not None}
    settings = dataclasses.replace(settings, **overrides)
    if settings.batch_size > settings.n_steps * settings.n_envs:
        settings = dataclasses.replace(settings, batch_size=settings.n_steps * settings.n_envs)
    venv = EmpowermentReward(_make_venv(scene, settings, config.seed), source, beta=beta, scene=scene,
                             offset=offset)
    model = PPO("MlpPolicy", venv, seed=config.seed, device="cpu", verbose=0, **settings.ppo_kwargs())
    every = max(1, config.steps // config.evals) if config.evals else 0
    log = TrainingLog(task, scene, source, recording, eval_every=every, eval_episodes=min(config.eval_episodes, 5),
                      seed=config.seed, sde_sample_freq=settings.sde_sample_freq, echo=config.progress)
    t0 = time.perf_counter()
    model.learn(total_timesteps=config.steps, callback=log, progress_bar=False)
    train_seconds = time.perf_counter() - t0 - log.eval_seconds
    env_steps = int(model.num_timesteps)
    venv.close()

    # 3. final evaluation from the fixed start
    t0 = time.perf_counter()
    episodes, greedy = evaluate_policy(model, scene, source, episodes=config.eval_episodes, seed=config.seed,
                                       sde_sample_freq=settings.sde_sample_freq)
    eval_seconds = time.perf_counter() - t0
    scores = task.metrics(episodes)
    det = task.metrics([greedy])
    log.add_point(env_steps, scores)

    metrics: dict[str, Any] = {
        "run_id": run_id, "kind": "rl", "task": task.name, "estimator": info.name, "plugin": info.plugin,
        "observation": info.observation, "needs_simulator": info.needs_simulator, "env": config.env,
        "env_slug": slug, "scene_hash": scene.content_hash, "seed": config.seed, "preset": preset,
        "beta": beta, "beta_label": beta_label(beta), "reward_source": config.reward_source,
        "intrinsic": config.intrinsic, "empowerment_max": e_max, "empowerment_offset": offset,
        "units": "nats", "headline": list(task.headline),
        "metrics": scores, "deterministic": det,
        "episodes": [task.episode_summary(e) for e in episodes],
        "deterministic_episode": task.episode_summary(greedy),
        "learning_curve": log.curve,
        "source": source.describe(),
        "ppo": {"algorithm": "PPO (stable-baselines3)", "policy": "MlpPolicy", "observation": "state",
                "total_timesteps": env_steps, "eval_episodes": config.eval_episodes,
                "evaluation": "actions sampled from the policy, episode i seeded seed*1000+i; fixed start",
                **dataclasses.asdict(settings)},
        "cost": {"fit_seconds": fit_seconds, "source_seconds": source_seconds, "train_seconds": train_seconds,
                 "env_steps": env_steps, "env_steps_per_s": env_steps / train_seconds if train_seconds > 0 else 0.0,
                 "reward_seconds": float(source.seconds), "eval_seconds": eval_seconds + log.eval_seconds,
                 "peak_rss_mb": peak_rss_mb()},
        "channel": scene.spec.as_dict(),
        "provenance": {"command": config.command or sys.argv, "git_commit": git_commit(),
                       "versions": package_versions(), "hardware": hardware(), "torch_threads": config.threads,
                       "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")},
    }
    metrics["cost"]["wall_seconds"] = time.perf_counter() - started

    # 4. files: trajectories, figure, recording, metrics
    traj = {f"episode_{i}": e.states for i, e in enumerate(episodes)}
    atomic.write_npz(staging / "trajectories.npz", deterministic=greedy.states, **traj,
                     landscape=land_values.reshape(land_grid.shape), mask=land_grid.mask,
                     **{f"axis_{i}": a for i, a in enumerate(land_grid.axes)})
    from empbench.rl.figure import rl_figure

    atomic.write_bytes(staging / "rl.png", rl_figure(
        scene, land_grid, land_values, episodes, greedy, log.curve, task.curve_keys,
        title=f"PPO, {info.name} empowerment ({config.reward_source}), reward {reward_label(beta, config.intrinsic)} "
              f"on {config.env}, {env_steps} steps, seed {config.seed}"))
    _record(recording, scene, land_grid, land_values, episodes, greedy, metrics)
    atomic.write_json(staging / "metrics.json", metrics)
    return metrics


def _record(recording: Any, scene: Any, grid: Any, values: np.ndarray, episodes: list, greedy: Any,
            metrics: dict[str, Any]) -> None:
    varying = grid.varying
    if len(varying) == 2:
        i, j = varying
        axes = (grid.axes[i], grid.axes[j])
        shape2 = (len(axes[0]), len(axes[1]))
        recording.log_landscape("estimate", values.reshape(shape2), axes=axes,
                                labels=(grid.labels[i], grid.labels[j]), mask=grid.mask.reshape(shape2))
        for k, ep in enumerate(episodes):
            recording.log_trajectory(f"eval-{k}", scene.wrap(ep.states)[:, [i, j]], axes=axes, landscape="estimate")
        recording.log_trajectory("deterministic", scene.wrap(greedy.states)[:, [i, j]], axes=axes,
                                 landscape="estimate")
    flat = {k: v for k, v in metrics["metrics"].items()}
    flat.update({f"deterministic_{k}": v for k, v in metrics["deterministic"].items()})
    flat.update({k: metrics["cost"][k] for k in ("env_steps", "env_steps_per_s", "train_seconds", "wall_seconds")})
    flat["beta"] = metrics["beta"]
    flat["empowerment_offset"] = metrics["empowerment_offset"]
    recording.log_metrics(flat)
    recording.log_text(json.dumps({k: metrics[k] for k in ("estimator", "env", "seed", "beta", "reward_source",
                                                            "intrinsic", "empowerment_max")}))
