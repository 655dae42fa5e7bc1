"""The ``empbench rl`` command (registered on the main CLI group in :mod:`empbench.cli`)."""

from __future__ import annotations

import sys
from pathlib import Path

import click


def _beta(value: str | None) -> float | None:
    """Parse ``--beta``: a number or a fraction such as ``1/800``."""
    if value is None:
        return None
    from empbench.base.errors import EmpbenchError

    try:
        if "/" in value:
            num, den = value.split("/", 1)
            return float(num) / float(den)
        return float(value)
    except (ValueError, ZeroDivisionError) as exc:
        raise EmpbenchError(f"--beta must be a number or a fraction like 1/800, got {value!r}") from exc


@click.command("rl")
@click.argument("estimator")
@click.argument("env")
@click.option("--beta", default=None, help="Weight of the intrinsic reward, e.g. 1 or 1/800 (default: the task's: "
                                           "1 for the pendulum, 1/800 for the tunnel).")
@click.option("--steps", type=int, default=200_000, show_default=True, help="PPO env steps.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed for the estimator, and for PPO and evaluation unless --ppo-seed is given.")
@click.option("--ppo-seed", type=int, default=None,
              help="Seed for PPO, its training envs and the evaluation episodes (default: --seed). With "
                   "--estimator-from, trains again on the same landscape: how much of a result is PPO's own luck.")
@click.option("--preset", default=None, help="Estimator preset (default: the estimator's own default).")
@click.option("--reward-source", type=click.Choice(["lookup", "direct"]), default="lookup", show_default=True,
              help="lookup: evaluate the estimator once on a fine grid and interpolate; direct: call it every step.")
@click.option("--intrinsic", type=click.Choice(["raw", "penalty"]), default="raw", show_default=True,
              help="Form of the intrinsic reward: raw = beta * E(s') (the paper's bonus); penalty = beta * (E(s') - "
                   "E_max), E_max = the landscape's maximum over the lookup grid (a cost <= 0: no reward for "
                   "lingering before a terminating goal).")
@click.option("--lookup-refine", type=int, default=3, show_default=True,
              help="Lookup grid = the env's landscape grid with this many times its resolution.")
@click.option("--eval-episodes", type=int, default=10, show_default=True, help="Final evaluation episodes.")
@click.option("--evals", type=int, default=10, show_default=True,
              help="Evaluations during training (the learning curve; 0 for none).")
@click.option("--train-reset", type=click.Choice(["start", "random"]), default=None,
              help="Where training episodes start (default: the task's: start for the pendulum, random for the "
                   "tunnel).")
@click.option("--policy-obs", type=click.Choice(["state", "circular"]), default=None,
              help="What the policy observes: state = the normalised state, angles wrapped (theta/pi jumps from 1 "
                   "to -1 at the pendulum's hanging start); circular = each angle as (cos, sin). Default: the "
                   "task's.")
@click.option("--gamma", type=float, default=None, help="PPO discount (default: the task's).")
@click.option("--lr-schedule", type=click.Choice(["constant", "linear"]), default=None,
              help="PPO's learning rate: constant, or linear = falling to 0 over the run (default: the task's).")
@click.option("--n-envs", type=int, default=None, help="Parallel envs (default: the task's).")
@click.option("--threads", type=int, default=1, show_default=True,
              help="CPU threads: torch's for PPO, and the estimator's fit (as `empbench run --threads`).")
@click.option("--estimator-from", type=click.Path(path_type=Path), default=None,
              help="Reuse the estimator fitted by this finished `empbench run` folder (same estimator, env, preset "
                   "and seed): it resumes from that run's checkpoint instead of training again.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("empbench-runs"), show_default=True,
              help="Folder that receives the run folder <run-id>/.")
@click.option("--leaderboard", type=click.Path(path_type=Path), default=None,
              help="Also write the result into LEADERBOARD/results/rl/<env>/<estimator>/...json.")
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
def rl(estimator: str, env: str, beta: str | None, steps: int, seed: int, ppo_seed: int | None, preset: str | None,
       reward_source: str, intrinsic: str, lookup_refine: int, eval_episodes: int, evals: int,
       train_reset: str | None, policy_obs: str | None, gamma: float | None, lr_schedule: str | None,
       n_envs: int | None, threads: int, estimator_from: Path | None,
       out: Path, leaderboard: Path | None, no_progress: bool) -> None:
    """Train PPO on ENV with reward r_ext + BETA * E(s) (or BETA * (E(s) - E_max), --intrinsic penalty) from
    ESTIMATOR, and evaluate it on the env's task.

    \b
    Tasks: pendulum = swing-up from hanging at rest (reward: empowerment only);
           double_tunnel = reach the goal, R = 1[goal] + beta * E(s) (seed Fig. 5).
    Writes OUT/<run-id>/ with metrics.json, rl.png (and rl.pdf), trajectories.npz and run.rrd.
    """
    from empbench.rl.train import RLConfig, train

    result = train(RLConfig(
        estimator=estimator, env=env, beta=_beta(beta), steps=steps, seed=seed, ppo_seed=ppo_seed, preset=preset,
        reward_source=reward_source, intrinsic=intrinsic, lookup_refine=lookup_refine,
        eval_episodes=eval_episodes, evals=evals,
        train_reset=train_reset, policy_obs=policy_obs, gamma=gamma, lr_schedule=lr_schedule,
        n_envs=n_envs, threads=threads, estimator_from=estimator_from,
        out=out, leaderboard=leaderboard,
        progress=not no_progress, command=["empbench", *sys.argv[1:]]))
    m = result.metrics
    click.echo(f"run folder: {result.run_dir}")
    click.echo(f"  task {m['task']}, beta {m['beta_label']} ({m['intrinsic']}), {m['estimator']} "
               f"({m['reward_source']}), {m['ppo']['total_timesteps']} PPO steps in "
               f"{m['cost']['train_seconds']:.0f} s")
    if m["empowerment_max"] is not None:
        click.echo(f"  E_max                {m['empowerment_max']:.4g} nats (offset "
                   f"{m['empowerment_offset']:.4g})")
    for key in m["headline"]:
        click.echo(f"  {key:<20} {m['metrics'].get(key, float('nan')):.4g}  "
                   f"(deterministic: {m['deterministic'].get(key, float('nan')):.4g})")
    click.echo(f"  mean_empowerment     {m['metrics']['mean_empowerment']:.4g} nats")

