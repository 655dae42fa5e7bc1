"""Env pixel path and grid rendering vs raw mujoco.Renderer on the same scene, in one run (ratios).

    .venv/bin/python benchmarks/bench_render.py [--frames 2000] [--repeats 2]

Raw: one mujoco.Renderer, mj_forward + update_scene + render per frame (the floor for any pixel pipeline).
Env: EmpowermentEnv(obs="pixels").step(), i.e. physics substeps + the observation's frames. The pendulum's
observation stacks two frames, so its env path renders twice per step: the script reports frames/s for both
paths and the ratio per rendered frame. Grid: PixelRenderer.render over grid states in one batch (what evaluation
renders), frames/s counting every stacked frame. Targets (issue 17): env >= 0.9x raw, grid >= 0.8x raw.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import empbench  # noqa: F401  (selects the GL backend: mujoco must be imported after it)
from empbench.envs import EmpowermentEnv, PixelRenderer
from empbench.scenes import load_scene

# isort: split
import mujoco


def raw_fps(scene, n: int) -> float:
    data = mujoco.MjData(scene.model)
    renderer = mujoco.Renderer(scene.model, 64, 64)
    rng = np.random.default_rng(0)
    states = scene.sample_reset(rng, n)
    try:
        start = time.perf_counter()
        for s in states:
            scene.write_state(data, s)
            renderer.update_scene(data, camera=scene.spec.camera or -1)
            renderer.render()
        return n / (time.perf_counter() - start)
    finally:
        renderer.close()


def env_fps(scene, n: int) -> float:
    env = EmpowermentEnv(scene, obs="pixels")
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(n)]
    try:
        start = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return n * scene.spec.frames / (time.perf_counter() - start)
    finally:
        env.close()


def grid_fps(scene, n: int) -> float:
    side = int(np.ceil(np.sqrt(n)))
    grid = scene.grid((side, side))
    states = grid.points[grid.mask.ravel()][:n]
    r = PixelRenderer(scene)
    try:
        start = time.perf_counter()
        r.render(states)
        return len(states) * scene.spec.frames / (time.perf_counter() - start)
    finally:
        r.close()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--bursts", type=int, default=10, help="alternating bursts per repeat (medians)")
    args = parser.parse_args()
    print(f"MUJOCO_GL={empbench.GL_BACKEND}")
    for name in ("pendulum", "double_tunnel"):
        scene = load_scene(name)
        raw_fps(scene, 50), env_fps(scene, 50), grid_fps(scene, 50)  # warm-up
        for r in range(args.repeats):
            # short alternating bursts, medians: the shared machine's load comes and goes in bursts
            raws, envs, grids = [], [], []
            burst = max(20, args.frames // args.bursts)
            for _ in range(args.bursts):
                raws.append(raw_fps(scene, burst))
                envs.append(env_fps(scene, burst // scene.spec.frames))
                grids.append(grid_fps(scene, burst // scene.spec.frames))
            raw, env, grid = (float(np.median(x)) for x in (raws, envs, grids))
            print(f"{name:<14} [{r + 1}] raw renderer {raw:7.0f} frames/s | env pixel path {env:7.0f} "
                  f"({env / raw:.2f}x) | grid rendering {grid:7.0f} ({grid / raw:.2f}x)  (medians of {args.bursts})")


if __name__ == "__main__":
    main()
