"""Env pixel path vs raw mujoco.Renderer on the same scene, in one run (a ratio; no absolute claims).

    .venv/bin/python benchmarks/bench_render.py [--frames 2000]

Raw: one mujoco.Renderer, mj_forward + update_scene + render per frame (the floor for any pixel pipeline).
Env: EmpowermentEnv(obs="pixels").step(), i.e. physics substeps + the observation's frames. The pendulum's
observation stacks two frames, so its env path renders twice per step: the script reports frames/s for both
paths and the ratio per rendered frame.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import empbench  # noqa: I001 - must come before mujoco: it selects the GL backend mujoco reads at import
from empbench.envs import EmpowermentEnv
from empbench.scenes import load_scene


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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=2000)
    args = parser.parse_args()
    print(f"MUJOCO_GL={empbench.GL_BACKEND}")
    for name in ("pendulum", "double_tunnel"):
        scene = load_scene(name)
        raw_fps(scene, 50), env_fps(scene, 50)  # warm-up
        raw = raw_fps(scene, args.frames)
        env = env_fps(scene, args.frames)
        print(f"{name:<14} raw renderer {raw:8.0f} frames/s | env pixel path {env:8.0f} frames/s "
              f"| ratio {env / raw:.2f}x")


if __name__ == "__main__":
    main()
