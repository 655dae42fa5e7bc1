"""PPO env steps/s with the empowerment reward wrapper against without it, in one run (the overhead ratio).

    .venv/bin/python benchmarks/bench_reward_wrapper.py [--steps 16384]

Same PPO settings, envs and seed in every configuration (the pendulum swing-up task's settings, one torch thread):
no wrapper, the wrapper over the analytic estimator's cached landscape (``lookup``), and the wrapper calling the
analytic estimator at every step (``direct``). The lookup grid is built before timing starts.
"""

from __future__ import annotations

import argparse
import time

import torch

import empbench  # noqa: F401  (selects the GL backend before mujoco is imported)
from empbench.contract.registry import get_plugins
from empbench.rl.sources import DirectSource, LookupSource
from empbench.rl.tasks import task_for
from empbench.rl.train import make_venv
from empbench.rl.wrapper import EmpowermentReward
from empbench.sim.scenes import load_scene


def steps_per_second(venv, settings, steps: int) -> float:
    """PPO env steps/s over ``steps`` steps (rollouts and updates) on ``venv``."""
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", venv, seed=0, device="cpu", verbose=0, **settings.ppo_kwargs())
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return model.num_timesteps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=16384)
    args = parser.parse_args()
    torch.set_num_threads(1)
    scene = load_scene("pendulum")
    settings = task_for(scene).ppo()
    info = get_plugins().estimator("analytic")
    est = info.build(scene)
    lookup = LookupSource.build(est, info, scene)
    rows = {"no wrapper": steps_per_second(make_venv(scene, settings, 0), settings, args.steps)}
    for name, source in (("wrapper, lookup", lookup), ("wrapper, direct", DirectSource(est, info, scene))):
        venv = EmpowermentReward(make_venv(scene, settings, 0), source, beta=1.0, scene=scene)
        rows[name] = steps_per_second(venv, settings, args.steps)
    base = rows["no wrapper"]
    print(f"PPO on pendulum, {settings.n_envs} envs, {args.steps} steps, analytic empowerment "
          f"(lookup grid {'x'.join(map(str, lookup.grid.shape))})")
    for name, sps in rows.items():
        print(f"  {name:<16} {sps:8.0f} env steps/s   overhead x{base / sps:5.2f}")


if __name__ == "__main__":
    main()
