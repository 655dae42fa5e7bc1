"""``empbench rl``: train PPO with r = r_ext + beta * E(s) and evaluate it on the env's downstream task.

The intrinsic reward's form (``--intrinsic``, :data:`empbench.rl.wrapper.INTRINSIC_FORMS`): ``raw`` (default, the
paper's) adds beta * E(s'); ``penalty`` adds beta * (E(s') - E_max), where E_max is the maximum of the estimator's
landscape over the scene's lookup grid (:func:`empbench.rl.sources.landscape_max`). Under goal termination a
positive per-step bonus pays the agent for staying out of the goal anywhere; the penalty keeps the differences
between states and makes every step cost, except at the landscape's maximum itself (so a large enough beta still
makes parking there beat reaching the goal; see docs/rl.md). E_max is recorded in metrics.json
(``empowerment_max``) for every lookup run.

A run writes, like ``empbench run``, into ``OUT/.<run-id>.partial`` and renames it to ``OUT/<run-id>`` when it is
complete; a failed run leaves ``OUT/<run-id>/error.json``. The folder holds ``metrics.json`` (task metrics over
the evaluation episodes, the learning curve, PPO settings, cost, provenance), ``rl.png`` and ``rl.pdf``
(trajectories over the landscape, evaluation curves), ``trajectories.npz`` and ``run.rrd`` (learning curves under
``train/``, the landscape under ``landscape/estimate`` with every evaluation trajectory drawn over it as Points2D +
LineStrips2D).

Everything is seeded: the estimator (``seed``), and PPO, the training envs and the evaluation episodes (``ppo_seed``,
which defaults to ``seed``); with one torch thread (the default here) a run is reproducible on CPU. With
``estimator_from``, a run of another ``ppo_seed`` trains again on the very same landscape.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.errors import EmpbenchError, writing
from empbench.base.locks import folder_lock
from empbench.contract.estimator import FitContext
from empbench.contract.registry import get_plugins
from empbench.rl.tasks import LR_SCHEDULES, POLICY_OBSERVATIONS, PPO_FLAGS, TRAIN_RESETS
from empbench.running import names, runs
from empbench.running.names import beta_label, env_slug
from empbench.running.provenance import peak_rss_mb, provenance
from empbench.running.records import Recorded, RLRecord, RowConflict, record_into
from empbench.running.runs import DEFAULT_OUT, seed_everything
from empbench.sim.scenes import load_scene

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
    ppo_seed: int | None = None  # PPO's, its envs' and the evaluation's seed (None: ``seed``)
    preset: str | None = None
    reward_source: str = "lookup"
    intrinsic: str = "raw"
    lookup_refine: int = 3
    eval_episodes: int = 10
    evals: int = DEFAULT_EVALS
    train_reset: str | None = None
    policy_obs: str | None = None
    gamma: float | None = None
    lr_schedule: str | None = None
    n_envs: int | None = None
    n_steps: int | None = None
    batch_size: int | None = None
    threads: int = 1
    estimator_from: Path | None = None  # a finished `empbench run` folder whose fitted estimator to reuse
    out: Path = DEFAULT_OUT
    leaderboard: Path | None = None
    progress: bool = True
    command: list[str] | None = None

    @property
    def agent_seed(self) -> int:
        """The seed of PPO, its training envs and the evaluation episodes: ``ppo_seed``, or ``seed`` when unset."""
        return self.seed if self.ppo_seed is None else self.ppo_seed

    def validate(self) -> None:
        """Raise :class:`EmpbenchError` naming the bad flag."""
        from empbench.rl.sources import REWARD_SOURCES
        from empbench.rl.wrapper import INTRINSIC_FORMS

        def whole(name: str, v: Any, lo: int) -> None:
            runs.check_whole(f"--{name}", v, lo)

        runs.check_seed(self.seed)
        if self.ppo_seed is not None:
            runs.check_seed(self.ppo_seed, flag="--ppo-seed")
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
        for field, allowed in (("train_reset", TRAIN_RESETS), ("policy_obs", POLICY_OBSERVATIONS),
                               ("lr_schedule", LR_SCHEDULES)):
            value = getattr(self, field)
            if value is not None and value not in allowed:
                raise EmpbenchError(f"{PPO_FLAGS[field]} must be one of {', '.join(allowed)}, got {value!r}")
        if self.gamma is not None and not 0 < self.gamma <= 1:
            raise EmpbenchError(f"--gamma must lie in (0, 1], got {self.gamma!r}")
        if self.estimator_from is not None:
            fitted_run_work(self)


def fitted_run_work(config: RLConfig) -> Path:
    """The ``work/`` folder of the finished run named by ``--estimator-from``, checked to be a fit of the same
    estimator, env and seed (and preset, when one is given): its checkpoint is what the estimator resumes from."""
    run = Path(config.estimator_from)  # type: ignore[arg-type]
    metrics_file, work = run / "metrics.json", run / "work"
    if not metrics_file.is_file() or not work.is_dir():
        raise EmpbenchError(f"--estimator-from {run}: not a finished `empbench run` folder (it needs metrics.json "
                            "and work/); pass the folder that `empbench run` printed")
    ran = json.loads(metrics_file.read_text())
    wanted = {"estimator": config.estimator, "env": config.env, "seed": config.seed}
    if config.preset is not None:
        wanted["preset"] = config.preset
    for key, value in wanted.items():
        if ran.get(key) != value:
            raise EmpbenchError(f"--estimator-from {run}: that run's {key} is {ran.get(key)!r}, this one's "
                                f"{value!r}; reuse a run of the same estimator, env, preset and seed")
    return work


@dataclasses.dataclass
class RLResult:
    """A finished RL run: its folder and its metrics.json content."""

    run_dir: Path
    metrics: dict[str, Any]
    recorded: Recorded | None = None  # the leaderboard result file written, and the row it replaced, if any


def ppo_changes(config: RLConfig, task: Any) -> dict[str, Any]:
    """The PPO settings this run changes from its task's (``--train-reset``, ``--gamma``, ``--n-envs``, ...), by
    field name: a flag set to the task's own value is no change. Runs that change them are other rows."""
    base = task.ppo()
    asked = {k: getattr(config, k) for k in PPO_FLAGS if getattr(config, k) is not None}
    return {k: v for k, v in asked.items() if getattr(base, k) != v}


def ppo_seed_note(config: RLConfig) -> str:
    """``, PPO seed N`` for titles where PPO ran on its own seed, else ""."""
    own = names.distinct_ppo_seed(config.seed, config.ppo_seed)
    return "" if own is None else f", PPO seed {own}"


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
    changes = ppo_changes(config, task)
    name = f"rl-{info.name}-{env_slug(config.env)}-" + names.rl_name(
        config.reward_source, preset, config.intrinsic, changes, beta, config.seed, config.ppo_seed)
    with runs.staged(config.out, name, command=config.command or sys.argv, layout="rl",
                     description=f"PPO on {config.env} ({task.name}) with intrinsic reward "
                                 f"{reward_label(beta, config.intrinsic)}, E = {info.name} empowerment "
                                 f"({config.reward_source}), seed {config.seed}{ppo_seed_note(config)}",
                     error_fields={"kind": "rl", "estimator": info.name, "plugin": info.plugin, "env": config.env,
                                   "seed": config.seed, "ppo_seed": config.agent_seed, "preset": preset, "beta": beta,
                                   "reward_source": config.reward_source, "intrinsic": config.intrinsic}) as staged:
        metrics = _stages(config, info, preset, scene, task, beta, changes, staged, time.perf_counter())
    recorded = None
    if config.leaderboard is not None:
        recorded = record_rl(Path(config.leaderboard), RLRecord.from_json(metrics, source=staged.dir))
    return RLResult(staged.dir, metrics, recorded)


def record_rl(board: Path, record: RLRecord) -> Recorded:
    """Record a finished RL run into ``board`` and regenerate ``downstream.md``, both under the folder's lock; a write
    fault or a conflicting row says that the run folder itself is complete."""
    from empbench.rl.leaderboard import regenerate_downstream

    complete = f"the run itself is complete in {record.source}"
    try:
        with writing("record", hint="pass --leaderboard a folder on another file system", note=complete), \
                folder_lock(board, purpose="record an RL run", what="leaderboard folder"):
            recorded = record_into(board, record)
            with writing("leaderboard", note=f"the run and its result file {recorded.path} are complete; regenerate "
                                             f"the table with `empbench leaderboard --dir {board}`"):
                regenerate_downstream(board)
    except RowConflict as exc:
        raise RowConflict(f"{exc}; {complete}") from None
    return recorded


def make_venv(scene: Any, settings: Any, seed: int):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from empbench.sim.envs import EmpowermentEnv

    def make():
        return Monitor(EmpowermentEnv(scene, obs=settings.policy_obs, reset=settings.train_reset))

    venv = DummyVecEnv([make for _ in range(settings.n_envs)])
    venv.seed(seed)
    return venv


def _stages(config: RLConfig, info: Any, preset: str, scene: Any, task: Any, beta: float, changes: dict[str, Any],
            staged: runs.StagedRun, started: float) -> dict[str, Any]:
    from stable_baselines3 import PPO

    from empbench.rl.callback import TrainingLog
    from empbench.rl.evaluate import evaluate_policy
    from empbench.rl.sources import LookupSource, landscape_max, landscape_on, make_source
    from empbench.rl.wrapper import EmpowermentReward

    staging, recording = staged.dir, staged.recording
    seed_everything(config.seed)
    # 1. the estimator (fitted as in `empbench run`) and the reward source built on it
    estimator = info.build(scene, preset=preset, seed=config.seed)
    work_dir = staging / "work"
    context = FitContext(scene=scene, seed=config.seed, work_dir=work_dir, recorder=recording,
                         progress=config.progress, threads=config.threads)
    if config.estimator_from is not None:  # the estimator resumes from that run's finished checkpoint
        shutil.copytree(fitted_run_work(config), work_dir, dirs_exist_ok=True)
    work_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    estimator.fit(context)
    fit_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    source = make_source(config.reward_source, estimator, info, scene, refine=config.lookup_refine,
                         progress=config.progress)
    # E_max over the lookup grid: free for the lookup source, one grid evaluation for the direct one (penalty only)
    e_max = (landscape_max(source, estimator, info, scene, refine=config.lookup_refine, progress=config.progress)
             if config.reward_source == "lookup" or config.intrinsic == "penalty" else None)
    offset = e_max if config.intrinsic == "penalty" and e_max is not None else 0.0
    source_seconds = time.perf_counter() - t0
    if isinstance(source, LookupSource):
        land_grid, land_values = source.grid, source.raw.ravel()
    else:
        land_grid = scene.grid()
        land_values, _ = landscape_on(estimator, info, scene, land_grid, progress=config.progress)
    shutil.rmtree(work_dir, ignore_errors=True)  # checkpoints of the estimator are not part of the result

    # 2. PPO on the wrapped vector env
    settings = dataclasses.replace(task.ppo(), **changes)
    if settings.batch_size > settings.n_steps * settings.n_envs:
        settings = dataclasses.replace(settings, batch_size=settings.n_steps * settings.n_envs)
    # the agent's own seed: the estimator (and so the landscape) depends on config.seed only
    agent_seed = config.agent_seed
    venv = EmpowermentReward(make_venv(scene, settings, agent_seed), source, beta=beta, scene=scene,
                             obs=settings.policy_obs, offset=offset)
    model = PPO("MlpPolicy", venv, seed=agent_seed, device="cpu", verbose=0, **settings.ppo_kwargs())
    every = max(1, config.steps // config.evals) if config.evals else 0
    log = TrainingLog(task, scene, source, recording, eval_every=every, eval_episodes=min(config.eval_episodes, 5),
                      seed=agent_seed, sde_sample_freq=settings.sde_sample_freq, obs=settings.policy_obs,
                      echo=config.progress)
    t0 = time.perf_counter()
    model.learn(total_timesteps=config.steps, callback=log, progress_bar=False)
    train_seconds = time.perf_counter() - t0 - log.eval_seconds
    env_steps = int(model.num_timesteps)
    venv.close()

    # 3. final evaluation from the fixed start
    t0 = time.perf_counter()
    episodes, greedy = evaluate_policy(model, scene, source, episodes=config.eval_episodes, seed=agent_seed,
                                       sde_sample_freq=settings.sde_sample_freq, obs=settings.policy_obs)
    eval_seconds = time.perf_counter() - t0
    scores = task.metrics(episodes)
    det = task.metrics([greedy])
    log.add_point(env_steps, scores)

    metrics: dict[str, Any] = {
        "run_id": staged.run_id, "kind": "rl", "task": task.name, "estimator": info.name, "plugin": info.plugin,
        "observation": info.observation, "needs_simulator": info.needs_simulator, "env": config.env,
        "env_slug": env_slug(config.env), "scene_hash": scene.content_hash, "seed": config.seed, "ppo_seed": agent_seed,
        "preset": preset, "ppo_changes": changes,
        "beta": beta, "beta_label": beta_label(beta), "reward_source": config.reward_source,
        "intrinsic": config.intrinsic, "empowerment_max": e_max, "empowerment_offset": offset,
        "units": "nats", "headline": list(task.headline),
        "metrics": scores, "deterministic": det,
        "episodes": [task.episode_summary(e) for e in episodes],
        "deterministic_episode": task.episode_summary(greedy),
        "learning_curve": log.curve,
        "source": source.describe(),
        "ppo": {"algorithm": "PPO (stable-baselines3)", "policy": "MlpPolicy", "observation": settings.policy_obs,
                "total_timesteps": env_steps, "eval_episodes": config.eval_episodes,
                "evaluation": "actions sampled from the policy, episode i seeded ppo_seed*1000+i; fixed start",
                **dataclasses.asdict(settings)},
        "cost": {"fit_seconds": fit_seconds, "source_seconds": source_seconds, "train_seconds": train_seconds,
                 "env_steps": env_steps, "env_steps_per_s": env_steps / train_seconds if train_seconds > 0 else 0.0,
                 "reward_seconds": float(source.seconds), "eval_seconds": eval_seconds + log.eval_seconds,
                 "peak_rss_mb": peak_rss_mb()},
        "channel": scene.spec.as_dict(),
        "provenance": provenance(config.command or sys.argv, torch_threads=config.threads,
                                 estimator_from=str(config.estimator_from) if config.estimator_from else None),
    }
    metrics["cost"]["wall_seconds"] = time.perf_counter() - started

    # 4. files: trajectories, figure, recording, metrics
    traj = {f"episode_{i}": e.states for i, e in enumerate(episodes)}
    atomic.write_npz(staging / "trajectories.npz", deterministic=greedy.states, **traj,
                     landscape=land_values.reshape(land_grid.shape), mask=land_grid.mask,
                     **{f"axis_{i}": a for i, a in enumerate(land_grid.axes)})
    from empbench.rl.figure import rl_figure

    figure = rl_figure(
        scene, land_grid, land_values, episodes, greedy, log.curve, task.curve_keys,
        title=f"PPO, {info.name} empowerment ({config.reward_source}), reward {reward_label(beta, config.intrinsic)} "
              f"on {config.env}, {env_steps} steps, seed {config.seed}{ppo_seed_note(config)}")
    for fmt, data in figure.items():  # rl.png, and rl.pdf beside it
        atomic.write_bytes(staging / f"rl.{fmt}", data)
    _record(recording, scene, land_grid, land_values, episodes, greedy, metrics)
    atomic.write_json(staging / "metrics.json", RLRecord.from_json(metrics).to_json())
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
