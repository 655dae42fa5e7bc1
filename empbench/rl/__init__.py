"""Empowerment as an intrinsic reward (the paper's section 5): a stable-baselines3 reward wrapper, PPO training
with the run-folder layout of ``empbench run``, the pendulum swing-up and double-tunnel safety tasks, and the
downstream leaderboard.

* :mod:`empbench.rl.sources`: where E(s) comes from (the estimator per step, or a cached landscape lookup);
* :mod:`empbench.rl.wrapper`: :class:`EmpowermentReward`, the ``VecEnvWrapper`` adding beta * E(s) (or, with an
  offset, the penalty form beta * (E(s) - E_max));
* :mod:`empbench.rl.tasks`: PPO settings and metrics per task;
* :mod:`empbench.rl.train`: :func:`train` (``empbench rl``);
* :mod:`empbench.rl.leaderboard`: ``leaderboards/results/rl/...`` and ``leaderboards/downstream.md``.
"""

from __future__ import annotations

from empbench.contract.registry import lazy_exports

__all__ = ["DirectSource", "EmpowermentReward", "LookupSource", "make_source"]
# lazy: `empbench --help` must not import stable-baselines3 and torch
__getattr__ = lazy_exports({"EmpowermentReward": "empbench.rl.wrapper:EmpowermentReward",
                            **{name: f"empbench.rl.sources:{name}" for name in ("DirectSource", "LookupSource",
                                                                                 "make_source")}})
