"""Env pixel path and grid rendering vs raw mujoco.Renderer on the same scene, in one run (ratios): this tree and,
in the same run, an older commit's code.

    .venv/bin/python benchmarks/bench_render.py [--frames 2000] [--repeats 2] [--baseline 5da043d]

Raw: one mujoco.Renderer, mj_setState + mj_forward + update_scene + render per frame (one frame per render call:
the floor for any pixel pipeline). Env: EmpowermentEnv(obs="pixels").step(), i.e. physics substeps + the
observation's frames. The pendulum's observation stacks two frames, so its env path renders twice per step: the
script reports frames/s for both paths and the ratio per rendered frame. Physics: the env step's mj_step alone,
which with the raw rate bounds an env path that poses each frame as the raw renderer does (``physics_bound``: a
step's physics and frames run one after the other), printed beside the env ratio. A one-frame scene whose frame
is the live pose (the tunnel; ``PixelRenderer.renders_live``) draws straight from the env's own MjData, without the
raw renderer's ``mj_setState`` + ``mj_forward``, so its env path can pass that bound. Grid: PixelRenderer.render
over grid states in one batch (what evaluation renders), frames/s counting every stacked frame. Targets (issue
17): env >= 0.9x raw, grid >= 0.8x raw.

Each tree runs with the ``LP_NUM_THREADS`` its user would have: the caller's, or, where the caller set none,
whatever that tree's ``import empbench`` chooses (this tree: 0, Mesa's rasteriser drawing in the calling thread;
a commit before that: Mesa's default worker threads). The label says which. Each tree is measured in a fresh
process of its own (this tree as installed; the baseline exported with
``git archive`` and put first on PYTHONPATH, as bench_main_job.py does), alternating, repeat by repeat. Within a
process the three paths run in short alternating bursts (the shared machine's load comes and goes) and each
figure is the median over the bursts; every path renders one frame before it is timed (the first draw in a GL
context compiles its shaders). ``--baseline ""`` measures this tree only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# the caller's own choice, read before importing empbench sets its default (each tree runs as its user would run it)
USER_RASTERISER_THREADS = os.environ.get("LP_NUM_THREADS")

import empbench  # noqa: E402,F401  (selects the GL backend: mujoco must be imported after it)
from empbench.sim.envs import EmpowermentEnv, PixelRenderer  # noqa: E402
from empbench.sim.scenes import load_scene  # noqa: E402

# isort: split
import mujoco  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("pendulum", "double_tunnel")


class Raw:
    """The limit: one mujoco.Renderer, one frame per render call."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.data = mujoco.MjData(scene.model)
        self.renderer = mujoco.Renderer(scene.model, 64, 64)
        self.states = scene.sample_reset(np.random.default_rng(0), 4096)
        self.camera = scene.spec.camera or -1
        self.fps(1)

    def fps(self, n: int) -> float:
        states = self.states[:n]
        start = time.perf_counter()
        for s in states:
            self.scene.write_state(self.data, s)
            self.renderer.update_scene(self.data, camera=self.camera)
            self.renderer.render()
        return n / (time.perf_counter() - start)

    def close(self) -> None:
        self.renderer.close()


class Env:
    """EmpowermentEnv(obs="pixels").step(): physics substeps and the observation's stacked frames."""

    def __init__(self, scene) -> None:
        self.frames = scene.spec.frames
        self.env = EmpowermentEnv(scene, obs="pixels")
        self.env.reset(seed=0)  # renders the first observation
        self.env.action_space.seed(0)
        self.actions = [self.env.action_space.sample() for _ in range(4096)]

    def fps(self, n: int) -> float:
        actions = self.actions[:n]
        start = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = self.env.step(a)
            if term or trunc:
                self.env.reset()
        return n * self.frames / (time.perf_counter() - start)

    def close(self) -> None:
        self.env.close()


class Physics:
    """The env step's physics alone: mj_step over the scene's substeps from random reset states (steps/s). With
    the raw renderer's rate it bounds the env pixel path: a step costs at least its physics plus its frames."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.data = mujoco.MjData(scene.model)
        rng = np.random.default_rng(0)
        self.states = scene.sample_reset(rng, 4096)
        self.ctrl = rng.uniform(scene.spec.action_low, scene.spec.action_high, size=(4096, scene.nu))

    def fps(self, n: int) -> float:
        start = time.perf_counter()
        for i in range(n):
            if i % 64 == 0:  # a fresh start now and then, as episodes reset
                self.scene.write_state(self.data, self.states[i % len(self.states)])
            self.data.ctrl[:] = self.ctrl[i % len(self.ctrl)]
            mujoco.mj_step(self.scene.model, self.data, nstep=self.scene.n_substeps)
        return n / (time.perf_counter() - start)

    def close(self) -> None:
        pass


class Grid:
    """PixelRenderer.render over grid states in one batch (evaluation's rendering)."""

    def __init__(self, scene) -> None:
        self.frames = scene.spec.frames
        grid = scene.grid((64, 64))
        self.states = grid.points[grid.mask.ravel()]
        self.renderer = PixelRenderer(scene)
        self.renderer.render(self.states[:1])

    def fps(self, n: int) -> float:
        states = self.states[:n]
        start = time.perf_counter()
        self.renderer.render(states)
        return len(states) * self.frames / (time.perf_counter() - start)

    def close(self) -> None:
        self.renderer.close()


def measure(frames: int, bursts: int) -> dict[str, dict[str, float]]:
    """Median frames/s of the raw renderer, the env pixel path and grid rendering, per scene."""
    out = {}
    for name in SCENES:
        scene = load_scene(name)
        paths = {"raw": Raw(scene), "env": Env(scene), "grid": Grid(scene), "physics": Physics(scene)}
        burst = max(20, frames // bursts)
        rates: dict[str, list[float]] = {key: [] for key in paths}
        try:
            for _ in range(bursts):
                rates["raw"].append(paths["raw"].fps(burst))
                rates["env"].append(paths["env"].fps(burst // scene.spec.frames))
                rates["grid"].append(paths["grid"].fps(burst // scene.spec.frames))
                rates["physics"].append(paths["physics"].fps(burst // scene.spec.frames))
        finally:
            for path in paths.values():
                path.close()
        out[name] = {key: float(np.median(v)) for key, v in rates.items()}
        out[name]["frames_per_step"] = float(scene.spec.frames)
    return out


def physics_bound(raw: float, physics: float, frames_per_step: float) -> float:
    """The most an env pixel path that poses its frames as the raw renderer does can reach, as a fraction of the raw
    renderer's frames/s: a step renders ``frames_per_step`` frames at the raw rate and runs its physics at
    ``physics`` steps/s, one after the other (the next step's physics needs the policy's next action, so the two
    cannot overlap). A frame drawn live from the env's MjData skips the raw path's state copy and mj_forward."""
    return (frames_per_step / (frames_per_step / raw + 1.0 / physics)) / raw


def run_measurement(args: argparse.Namespace, env: dict[str, str]) -> dict:
    cmd = [sys.executable, __file__, "--measure", "--frames", str(args.frames), "--bursts", str(args.bursts)]
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="frames per path, scene and repeat")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--bursts", type=int, default=10, help="alternating bursts per repeat (medians)")
    parser.add_argument("--baseline", default="5da043d",
                        help="the commit to compare against (default: the last one whose FrameRenderer wrapped "
                             "mujoco.Renderer); '' for this tree only")
    parser.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)  # one process's figures, JSON
    args = parser.parse_args()
    if args.measure:
        print(json.dumps({"code": str(Path(sys.modules[EmpowermentEnv.__module__].__file__ or "").parents[1]),
                          "rasteriser_threads": os.environ.get("LP_NUM_THREADS"),
                          "figures": measure(args.frames, args.bursts)}))
        return
    from bench_main_job import export  # the same export of an old commit as the main-job benchmark

    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "empbench", "benchmarks"],
                           capture_output=True, text=True).stdout.strip()
    print(f"MUJOCO_GL={empbench.GL_BACKEND}, {os.cpu_count()} cores, {args.frames} frames per path, scene and "
          f"repeat, medians of {args.bursts} bursts")
    with tempfile.TemporaryDirectory(prefix="empbench-bench-render-") as tmp:
        base = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
        base.pop("PYTHONPATH", None)
        if USER_RASTERISER_THREADS is None:  # this tree sets LP_NUM_THREADS on import; an older one may not
            base.pop("LP_NUM_THREADS", None)
        trees = {f"this tree {head}{' (+uncommitted)' if dirty else ''}": dict(base)}
        if args.baseline:
            (Path(tmp) / "old").mkdir()
            trees[f"baseline {args.baseline}"] = {**base, **export(args.baseline, Path(tmp) / "old")}
        for r in range(args.repeats):
            for label, env in trees.items():
                load = os.getloadavg()[0]
                result = run_measurement(args, env)
                print(f"[{r + 1}] {label} (code in {result['code']}; LP_NUM_THREADS="
                      f"{result.get('rasteriser_threads')}; load {load:.1f} -> {os.getloadavg()[0]:.1f})")
                for name, f in result["figures"].items():
                    raw, env_rate, grid = f["raw"], f["env"], f["grid"]
                    bound = physics_bound(raw, f["physics"], f["frames_per_step"])
                    print(f"    {name:<14} raw renderer {raw:6.0f} frames/s | env pixel path {env_rate:6.0f} "
                          f"({env_rate / raw:.2f}x; physics alone {f['physics']:6.0f} steps/s bounds it at "
                          f"{bound:.2f}x) | grid rendering {grid:6.0f} ({grid / raw:.2f}x)")


if __name__ == "__main__":
    main()
