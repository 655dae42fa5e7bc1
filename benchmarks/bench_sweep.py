"""Sweep wall time with 1 worker against 2 workers on the same grid (the scaling ratio), one run.

    .venv/bin/python benchmarks/bench_sweep.py [--engine local|ray] [--cells N] [--workers 1,2]

The grid is ``analytic`` and ``latent-state --preset tiny`` on tests/data/pendulum_9x9.xml, seeds 0..N/2-1,
each cell in a fresh process (as every sweep runs). The reference landscape is computed once first into a
private cache, so every timed cell reads it warm. Ideal scaling is 2.0x; per-cell process start-up (imports of
torch, mujoco, rerun, matplotlib) is part of every cell and scales too, the driver's own start does not. On a
machine shared with other work the ratio drops by however much CPU the others take.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import empbench  # noqa: F401  (GL backend before mujoco)

SCENE = Path(__file__).resolve().parents[1] / "tests" / "data" / "pendulum_9x9.xml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", default="local", choices=("local", "ray"))
    parser.add_argument("--cells", type=int, default=8, help="Cells in the grid (even; default 8).")
    parser.add_argument("--workers", default="1,2", help="Worker counts to compare (default 1,2).")
    args = parser.parse_args()

    from empbench.running.runner import reference_for
    from empbench.sim.scenes import load_scene
    from empbench.sweep.driver import SweepConfig, run_sweep
    from empbench.sweep.grid import build_grid

    seeds = f"0-{max(1, args.cells // 2) - 1}"
    grid = build_grid(estimators="analytic,latent-state:tiny", envs=str(SCENE), seeds=seeds)
    n = len(grid.cells())
    with tempfile.TemporaryDirectory(prefix="ebsw-") as tmp:
        os.environ["EMPBENCH_CACHE"] = str(Path(tmp) / "cache")
        scene = load_scene(SCENE)
        reference_for(scene, scene.grid())  # warm: every timed cell reads the cached reference
        walls = {}
        for workers in (int(w) for w in args.workers.split(",")):
            out = Path(tmp) / f"w{workers}"
            start = time.perf_counter()
            summary = run_sweep(SweepConfig(grid=grid, out=out, engine=args.engine, workers=workers,
                                            leaderboard=out / "board", progress=False))
            walls[workers] = time.perf_counter() - start
            cell_mean = sum(r.wall_seconds or 0 for r in summary.rows) / n
            print(f"{args.engine} engine, {workers} worker(s): {n} cells in {walls[workers]:6.1f} s "
                  f"({summary.count('done')} done, {summary.count('failed')} failed; mean cell {cell_mean:.1f} s)")
        base = min(walls)
        for workers, wall in sorted(walls.items()):
            if workers != base:
                print(f"scaling {base} -> {workers} workers: {walls[base] / wall:.2f}x faster "
                      f"(ideal {workers / base:.1f}x) on {os.cpu_count()} CPUs, load average "
                      f"{os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
