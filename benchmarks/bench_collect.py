"""Collection throughput against raw mujoco.Renderer on the same scene, same run.

    python benchmarks/bench_collect.py [--scene pendulum] [--trajectories 100] [--steps 20] [--workers 1,2]

Prints rendered frames/s of empbench.sim.collect.collect (physics + random policy + PixelRenderer, every stacked frame
counted) for each number of render workers (``render_workers``: threads with a renderer each; the fits' ``--threads``)
and of a bare loop (set qpos, mj_forward, update_scene, render) over the same number of frames in one thread, and
their ratio (collection / raw; 1.0 means collection on one worker adds no overhead over rendering itself, and N
workers can reach up to N). Every worker count must give the same frames; the benchmark checks that too.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import empbench  # noqa: F401  (selects the GL backend: mujoco must be imported after it)
from empbench.sim.collect import collect
from empbench.sim.scenes import load_scene

# isort: split
import mujoco


def raw_renderer_fps(scene, n_frames: int, seed: int = 0) -> float:
    model = scene.model
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=64, width=64)
    camera = scene.spec.camera if scene.spec.camera is not None else -1
    rng = np.random.default_rng(seed)
    states = scene.sample_reset(rng, n_frames)
    try:
        t = time.perf_counter()
        for s in states:
            scene.write_state(data, s)  # set qpos/qvel and mj_forward
            renderer.update_scene(data, camera=camera)
            renderer.render()
        return n_frames / (time.perf_counter() - t)
    finally:
        renderer.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="pendulum")
    ap.add_argument("--trajectories", type=int, default=100)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--workers", default="1,2", help="comma-separated render_workers values to time")
    args = ap.parse_args()
    scene = load_scene(args.scene)
    print(f"scene={scene.name} trajectories={args.trajectories} steps={args.steps} frames/obs={scene.spec.frames}")
    rates, first = {}, None
    for workers in (int(w) for w in args.workers.split(",")):
        t = time.perf_counter()
        data = collect(scene, args.trajectories, args.steps, seed=0, progress=False, render_workers=workers)
        seconds = time.perf_counter() - t
        if first is None:
            first = data.frames
        elif not np.array_equal(first, data.frames):
            raise SystemExit(f"render_workers={workers} gave other frames than {args.workers.split(',')[0]}")
        n_frames = data.frames.shape[0] * data.frames.shape[1] * scene.spec.frames
        rates[workers] = n_frames / seconds
        print(f"collect, {workers} render worker(s): {rates[workers]:9.1f} frames/s ({data.transitions} transitions, "
              f"{seconds:.2f} s, {data.nbytes / 1e6:.1f} MB)")
    raw = raw_renderer_fps(scene, n_frames)
    print(f"raw mujoco.Renderer, one thread: {raw:9.1f} frames/s")
    for workers, rate in rates.items():
        print(f"ratio collect/raw, {workers} worker(s): {rate / raw:.3f}")


if __name__ == "__main__":
    main()
