"""Research probe, run at c687d88 to ca73a0b (2026-12-16/18): research/2026-12-16-learned-encoder.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_latent_ablation.py``), with that commit's module paths; several of its ``--set`` fields
(``a_heads``, ``a_activation``, ``posterior_std``, ``a_weight_decay``, ``reset_low``) and presets
(``learned-smooth``) exist only before the rebuild, up to 5ff9d6f.

One development run of the latent estimator with preset overrides, scored against the reference (the ablation
rows of research/2026-12-16-learned-encoder.md).

    python research/probes/bench_latent_ablation.py [--env pendulum] [--preset learned] [--seed 0] \
        [--set iso_weight=0 joint_steps=5000 ...]

Fits ``LatentEstimator(scene, preset=PRESET, seed=SEED, **overrides)`` exactly as ``empbench run`` would (same data,
same steps; no run folder), evaluates it on the env's grid from rendered frames and prints one JSON line: Spearman,
Pearson, argmax error and top-10% IoU against the Blahut-Arimoto reference, where the landscape peaks, its roughness
beside the reference's (mean |second difference| along each grid axis over the landscape's range: grid-scale wiggles
that make a reward jagged and an argmax fragile), the fit seconds and the estimator's report. ``--set`` values are
Python literals (``pool=2``, ``encoder='cnn'``). ``--save FILE.npz`` also writes the landscape.
"""

from __future__ import annotations

import argparse
import ast
import json
import time
from pathlib import Path

import numpy as np

import empbench  # noqa: F401  (chooses the GL backend before mujoco is imported)
from empbench.contract.estimator import FitContext
from empbench.maths.metrics import roughness, score
from empbench.running.runner import reference_for
from empbench.sim.scenes import load_scene
from empbench_latent.estimator import LatentEstimator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="pendulum")
    ap.add_argument("--preset", default="learned")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--observation", default="pixels", choices=("pixels", "state"))
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="preset overrides")
    ap.add_argument("--save", type=Path, default=None, metavar="FILE.npz",
                    help="also write the landscape there (key 'estimate', flat over the grid, as a run folder's "
                         "landscape.npz), e.g. for benchmarks/bench_reference_resolution.py --landscape")
    a = ap.parse_args()
    overrides = {}
    for item in a.set:
        field, _, value = item.partition("=")
        overrides[field] = ast.literal_eval(value)
    scene = load_scene(a.env)
    grid = scene.grid()
    _, land = reference_for(scene, grid)
    est = LatentEstimator(scene, preset=a.preset, seed=a.seed, observation=a.observation, **overrides)
    t0 = time.perf_counter()
    est.fit(FitContext(scene=scene, seed=a.seed, progress=False))
    fit_seconds = time.perf_counter() - t0
    values = est.evaluate_states(grid.points)
    ref = land.value.ravel()
    m = score(values, ref, grid, scene)
    if a.save is not None:
        np.savez(a.save, estimate=values, axes=np.array([[ax[0], ax[-1], len(ax)] for ax in grid.axes]))
    ok = np.isfinite(ref)
    print(json.dumps({
        "env": a.env, "preset": a.preset, "seed": a.seed, "overrides": a.set, "fit_seconds": round(fit_seconds, 1),
        **{k: round(float(m[k]), 4) for k in ("spearman", "pearson", "argmax_error", "top10_iou")},
        "peak": np.round(grid.points[np.argmax(np.where(ok, values, -np.inf))], 2).tolist(),
        "reference_peak": np.round(grid.points[np.argmax(np.where(ok, ref, -np.inf))], 2).tolist(),
        "roughness": round(roughness(values, grid.shape), 4),
        "reference_roughness": round(roughness(ref, grid.shape), 4),
        "report": {k: round(v, 5) for k, v in est.report.items() if isinstance(v, float)},
    }))


if __name__ == "__main__":
    main()
