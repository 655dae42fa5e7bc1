"""Grid states/s for the simulator-based estimators (analytic, reference) on the built-in scenes, one run.

    .venv/bin/python benchmarks/bench_landscapes.py

The reference is computed without the cache (cold), over the masked grid.
"""

from __future__ import annotations

import time

import numpy as np

import empbench  # noqa: F401
from empbench.estimator import StateBatch
from empbench.plugins import get_plugins
from empbench.scenes import load_scene
from empbench_reference.compute import reference_landscape


def main() -> None:
    analytic = get_plugins().estimator("analytic")
    for name in ("pendulum", "double_tunnel"):
        scene = load_scene(name)
        grid = scene.grid()
        states = grid.points[grid.mask.ravel()]
        est = analytic.build(scene)
        start = time.perf_counter()
        est.evaluate(StateBatch.from_states(scene, states))
        a = len(states) / (time.perf_counter() - start)
        start = time.perf_counter()
        land = reference_landscape(scene, states, progress=False)
        r = len(states) / (time.perf_counter() - start)
        print(f"{name:<14} {len(states):4d} states | analytic {a:8.1f} states/s | reference {r:6.1f} states/s "
              f"({land.sequences} sequences/state) | ratio {a / r:.0f}x | ref mean gap "
              f"{np.mean(land.upper - land.lower):.3f} nats")


if __name__ == "__main__":
    main()
