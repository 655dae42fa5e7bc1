"""The names of run folders and result files, in one place: env slugs, sweep cells and the name of an RL
experiment (its preset, reward form, PPO changes, beta and seeds)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def env_slug(env: str) -> str:
    """A file-system-safe name for an env (``dmc:pendulum-swingup`` -> ``dmc-pendulum-swingup``)."""
    from empbench.sim.scenes import is_path

    if is_path(env):
        return Path(env).stem
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in env)


def beta_label(beta: float) -> str:
    """``0``, ``1/800`` (when 1/beta is a whole number) or the number itself."""
    if beta == 0:
        return "0"
    inv = 1.0 / beta
    if abs(inv - round(inv)) < 1e-6 * inv and round(inv) > 1:
        return f"1/{int(round(inv))}"
    return f"{beta:g}"


def intrinsic_slug(form: str) -> str:
    """The file-name part of an intrinsic-reward form: empty for ``raw`` (older names stay valid), else ``-form``."""
    return "" if form == "raw" else f"-{form}"


def distinct_ppo_seed(seed: int, ppo_seed: int | None) -> int | None:
    """An RL run's PPO seed where it differs from its estimator's seed, else None (one seed for both, the default)."""
    return None if ppo_seed is None or ppo_seed == seed else ppo_seed


def ppo_seed_slug(seed: int, ppo_seed: int | None) -> str:
    """The file-name part of an RL run's own PPO seed: empty when it is the estimator's seed (older names stay
    valid), else ``-ppo<N>``."""
    own = distinct_ppo_seed(seed, ppo_seed)
    return "" if own is None else f"-ppo{own}"


def ppo_changes_slug(changes: dict[str, Any] | None) -> str:
    """The file-name part of an RL run's changes to its task's PPO settings: empty for none (older names stay
    valid), else ``-<field>-<value>`` for each, e.g. ``-train-reset-random``."""
    return "".join(f"-{key.replace('_', '-')}-{value}" for key, value in sorted((changes or {}).items()))


def rl_name(reward_source: str, preset: str, intrinsic: str, changes: dict[str, Any] | None, beta: float, seed: int,
            ppo_seed: int | None) -> str:
    """What names one RL experiment, in its run folder (after ``rl-<estimator>-<env>-``) and its result file:
    ``lookup-<preset>[-<form>][-<changes>]-beta<B>-seed<S>[-ppo<N>]``."""
    return (f"{reward_source}-{preset}{intrinsic_slug(intrinsic)}{ppo_changes_slug(changes)}"
            f"-beta{beta_label(beta).replace('/', 'over')}-seed{seed}{ppo_seed_slug(seed, ppo_seed)}")


def cell_key(env: str, estimator: str, preset: str, seed: int) -> str:
    """``<env-slug>/<estimator>/<preset>-seed<N>``: a sweep cell and the accuracy result file it writes."""
    return f"{env_slug(env)}/{estimator}/{preset}-seed{seed}"
