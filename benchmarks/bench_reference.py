"""Reference and analytic estimators against the raw ``mujoco.rollout`` limit for the same work, in one run.

    .venv/bin/python benchmarks/bench_reference.py [--states 150] [--repeats 2] [--scenes pendulum,double_tunnel]
                                                   [--grid65]

For each scene (pendulum, double tunnel), on the same start states:

* limit: brute force, nothing but ``mujoco.rollout`` (prebuilt inputs, the scene's threads) rolling every one of
  the M = L**(k*nu) sequences out from every state -- what enumeration could at best reach;
* tree rollouts: the prefix tree's rollouts alone (``tree_finals``), for the record;
* reference: the whole reference (``reference_landscape``: tree rollouts, merging, Blahut-Arimoto bounds,
  quadrature of I(q)), and the same with ``rollouts="enumerate"`` (the original rollouts, for comparison);
* analytic: ``AnalyticEstimator.evaluate`` against raw ``mujoco.rollout`` of its 2*k*nu finite-difference
  sequences per state.

Every figure is states/s and every ratio is against the limit measured in the same run; each is measured
``--repeats`` times and all are printed (the machine's cores are shared). ``--grid65`` also times the full
reference on a 65 x 65 pendulum grid (the follow-up paper's heatmap).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import empbench  # noqa: F401  (selects the GL backend: mujoco must be imported after it)
from empbench.contract.estimator import StateBatch
from empbench.sim.scenes import load_scene
from empbench_analytic import AnalyticEstimator
from empbench_reference.compute import default_levels, reference_landscape
from empbench_reference.rollouts import action_alphabet, tree_finals

# isort: split
import mujoco
import mujoco.rollout


def raw_rollout_rate(scene, states: np.ndarray, sequences: np.ndarray, per_call: int) -> float:
    """States/s of bare mujoco.rollout over every (state, sequence) pair, inputs built before the clock starts."""
    datas = [mujoco.MjData(scene.model) for _ in range(max(1, os.cpu_count() or 1))]
    m = len(sequences)
    control = np.repeat(scene.clip_actions(sequences), scene.n_substeps, axis=1)
    calls = []
    for lo in range(0, len(states), per_call):
        block = states[lo: lo + per_call]
        calls.append((np.repeat(scene.physics_states(block), m, axis=0), np.tile(control, (len(block), 1, 1))))
    with mujoco.rollout.Rollout(nthread=len(datas) if len(datas) > 1 else 0) as pool:
        start = time.perf_counter()
        for init, ctrl in calls:
            pool.rollout(scene.model, datas, init, ctrl)
        return len(states) / (time.perf_counter() - start)


def timed_rate(fn, n: int) -> float:
    start = time.perf_counter()
    fn()
    return n / (time.perf_counter() - start)


def fmt(rates: list[float]) -> str:
    return " / ".join(f"{r:8.1f}" for r in rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=150, help="start states per scene (spread over its grid)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scenes", default="pendulum,double_tunnel", help="comma-separated scene names")
    ap.add_argument("--grid65", action="store_true", help="also time the reference on a 65x65 pendulum grid")
    args = ap.parse_args()
    print(f"mujoco {mujoco.__version__}, {os.cpu_count()} cores (shared), states/s, {args.repeats} repeats each")
    for name in [n for n in args.scenes.split(",") if n]:
        scene = load_scene(name)
        grid = scene.grid((40, 40))
        pts = grid.points[grid.mask.ravel()]
        states = pts[np.linspace(0, len(pts) - 1, args.states).astype(int)]
        levels = default_levels(scene)
        alphabet = action_alphabet(scene, levels)
        m, k = len(alphabet), scene.horizon
        c = levels**scene.nu
        tree_steps = sum(c**j for j in range(1, k + 1))
        print(f"\n{name}: {len(states)} states, M = {m} sequences, agent steps/state: enumeration {k * m}, "
              f"tree {tree_steps}")
        reference_landscape(scene, states[:4], progress=False)  # warm-up (thread pool, imports)
        limit, tree, ref, enum = [], [], [], []
        for _ in range(args.repeats):
            limit.append(raw_rollout_rate(scene, states, alphabet, max(1, 16 * 243 // m)))
            tree.append(timed_rate(lambda: tree_finals(scene, states, levels), len(states)))
            t = time.perf_counter()
            land = reference_landscape(scene, states, progress=False)
            ref.append(len(states) / (time.perf_counter() - t))
            enum.append(timed_rate(lambda: reference_landscape(scene, states, progress=False,
                                                               rollouts="enumerate"), len(states)))
        print(f"  limit: brute-force mujoco.rollout   {fmt(limit)}")
        print(f"  tree rollouts alone                 {fmt(tree)}")
        print(f"  reference (tree, whole)             {fmt(ref)}   ratio to limit "
              + " / ".join(f"{r / lim:.2f}x" for r, lim in zip(ref, limit))
              + f"   (mean certified gap {np.nanmean(land.upper - land.lower):.3f} nats)")
        print(f"  reference (enumerated rollouts)     {fmt(enum)}   ratio to limit "
              + " / ".join(f"{r / lim:.2f}x" for r, lim in zip(enum, limit)))

        # analytic: central finite differences, 2 * k * nu sequences per state
        est = AnalyticEstimator(scene)
        n_in = k * scene.nu
        eye = np.eye(n_in).reshape(n_in, k, scene.nu) * 1e-3
        fd = np.concatenate([eye, -eye])
        big = pts[np.linspace(0, len(pts) - 1, min(len(pts), 1600)).astype(int)]
        est.evaluate(StateBatch.from_states(scene, big[:8]))
        a_lim, a_rate = [], []
        for _ in range(args.repeats):
            a_lim.append(raw_rollout_rate(scene, big, fd, 256))
            a_rate.append(timed_rate(lambda: est.evaluate(StateBatch.from_states(scene, big)), len(big)))
        print(f"  analytic: limit mujoco.rollout      {fmt(a_lim)}   ({len(big)} states, {2 * n_in} rollouts each)")
        print(f"  analytic: evaluate                  {fmt(a_rate)}   ratio to limit "
              + " / ".join(f"{r / lim:.2f}x" for r, lim in zip(a_rate, a_lim)))

    if args.grid65:
        scene = load_scene("pendulum")
        grid = scene.grid((65, 65))
        for _ in range(args.repeats):
            start = time.perf_counter()
            reference_landscape(scene, grid.points, progress=False)
            print(f"\npendulum 65x65 reference ({len(grid.points)} states): {time.perf_counter() - start:.1f} s "
                  f"(target <= 120 s on 2 cores)")


if __name__ == "__main__":
    main()
