"""Research probe, run at b7676d9 (2026-12-17) and on 2026-12-18: research/2026-12-16-gram-smoothness.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show COMMIT:benchmarks/lookup_top.py``), with
that commit's module paths.

Where a fitted estimator's RL reward peaks: its landscape on the lookup grid that `empbench rl` interpolates.

    python research/probes/lookup_top.py RUN [RUN ...] [--refine 3] [--top 5]

RUN is a finished `empbench run` folder of an estimator that checkpoints its fit (``work/*_checkpoint.safetensors``:
the latent and variational estimators). The estimator is rebuilt from the run's estimator, env, preset and seed,
loads that checkpoint and is evaluated on ``empbench.rl.sources.lookup_grid(scene, refine)`` (61 x 61 on the
pendulum at the default refine 3), exactly as a lookup reward source builds its table. Printed per run: the table's
range, its maximum and where it lies, the value and rank of the state nearest the reference's peak on the scored
grid (upright rest on the pendulum), the roughness of the table (``empbench.maths.metrics.roughness``) and its top
states. A diagnostic for the swing-up rows of research/2026-12-16-gram-smoothness.md; it times nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import empbench  # noqa: F401  (selects the GL backend before mujoco is imported)
from empbench.contract.registry import get_plugins
from empbench.maths.metrics import roughness
from empbench.rl.sources import DEFAULT_REFINE, landscape_on, lookup_grid
from empbench.sim.scenes import load_scene


def describe(run: Path, refine: int, top: int) -> str:
    metrics = json.loads((run / "metrics.json").read_text())
    checkpoints = sorted((run / "work").glob("*_checkpoint.safetensors"))
    if len(checkpoints) != 1:
        raise SystemExit(f"{run}: expected one work/*_checkpoint.safetensors, found {len(checkpoints)}; pass a "
                         "finished `empbench run` folder of an estimator that checkpoints its fit")
    info = get_plugins().estimator(metrics["estimator"])
    scene = load_scene(metrics["env"])
    estimator = info.build(scene, preset=metrics["preset"], seed=metrics["seed"])
    estimator.load_checkpoint(checkpoints[0])
    grid = lookup_grid(scene, refine)
    values, _ = landscape_on(estimator, info, scene, grid)
    scored = scene.grid()
    reference = np.load(run / "landscape.npz")["reference"].ravel()
    target = scored.points[np.nanargmax(reference)]
    nearest = int(np.argmin(np.linalg.norm(scene.normalise(grid.points) - scene.normalise(target), axis=1)))
    order = np.argsort(-np.where(np.isfinite(values), values, -np.inf))
    rank = int(np.flatnonzero(order == nearest)[0])
    best = ", ".join(f"{np.round(grid.points[i], 2).tolist()} = {values[i]:.3f}" for i in order[:top])
    return (f"{run.name}: lookup grid {'x'.join(map(str, grid.shape))}, range [{np.nanmin(values):.3f}, "
            f"{np.nanmax(values):.3f}] nats, maximum at {np.round(grid.points[order[0]], 2).tolist()}; the reference's "
            f"peak {np.round(target, 2).tolist()}: {values[nearest]:.3f} (rank {rank}); roughness "
            f"{roughness(values, grid.shape):.3f}; top {top}: {best}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--refine", type=int, default=DEFAULT_REFINE)
    parser.add_argument("--top", type=int, default=5)
    args = parser.parse_args()
    for run in args.runs:
        print(describe(run, args.refine, args.top), flush=True)


if __name__ == "__main__":
    main()
