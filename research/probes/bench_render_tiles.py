"""Research probe, run at 09efba3 (2026-12-16; not merged): research/2026-12-16-rendering.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_render_tiles.py``), with that commit's module paths.

Many frames per GL read: frames drawn into tiles of one larger offscreen buffer and read with one
mjr_readPixels, against one frame per read, in one run (ratios; the experiment of issue 17, not merged).

    .venv/bin/python research/probes/bench_render_tiles.py [--frames 1024] [--bursts 20] [--tiles 1 2 4 16]

Raw: one mujoco.Renderer, one frame per render call (the limit bench_render.py measures against). Tiles k: the
same MuJoCo calls as FrameRenderer (mj_setState + mj_forward + mjv_updateScene + mjr_render per frame), each
frame into its own 64 x 64 viewport of a buffer of k tiles (up to 8 across, then rows), and one
mjr_readPixels per k frames; k = 1 is FrameRenderer's own path. Each path renders in short alternating bursts,
figures are medians. The script also reports whether the tiled frames are byte-identical to one-by-one frames
(FrameRenderer.render_states, itself byte-identical to mujoco.Renderer: tests/test_batched_rendering.py), and
whether drawing a tile leaves the others untouched.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import empbench  # noqa: F401  (selects the GL backend: mujoco must be imported after it)
from empbench.sim.rendering import FrameRenderer
from empbench.sim.scenes import load_scene

# isort: split
import mujoco

SIZE = 64


class Tiles:
    """k frames per read: one GL context whose offscreen buffer holds k tiles of SIZE x SIZE."""

    def __init__(self, scene, k: int) -> None:
        self.model, self.k = scene.model, k
        self.cols = min(k, 8)
        self.rows = -(-k // self.cols)
        width, height = SIZE * self.cols, SIZE * self.rows
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        self.context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_resizeOffscreen(max(width, self.context.offWidth), max(height, self.context.offHeight),
                                   self.context)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.context)
        self.scene = mujoco.MjvScene(self.model, maxgeom=10000)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, scene.spec.camera or "")
        if camera_id < 0:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(self.model, self.camera)
        else:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = camera_id
        self.viewports = [mujoco.MjrRect(SIZE * (i % self.cols), SIZE * (i // self.cols), SIZE, SIZE)
                          for i in range(k)]
        self.whole = mujoco.MjrRect(0, 0, width, height)
        self.pixels = np.empty((height, width, 3), dtype=np.uint8)
        self.data = mujoco.MjData(self.model)

    def draw(self, physics: np.ndarray, tile: int) -> None:
        mujoco.mj_setState(self.model, self.data, physics, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, self.data)
        mujoco.mjv_updateScene(self.model, self.data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        mujoco.mjr_render(self.viewports[tile], self.scene, self.context)

    def read(self) -> np.ndarray:
        """The k tiles as (k, SIZE, SIZE, 3), top row first."""
        mujoco.mjr_readPixels(self.pixels, None, self.whole, self.context)
        tiles = self.pixels.reshape(self.rows, SIZE, self.cols, SIZE, 3).transpose(0, 2, 1, 3, 4)
        return tiles.reshape(-1, SIZE, SIZE, 3)[:self.k, ::-1]

    def render(self, physics: np.ndarray, out: np.ndarray) -> None:
        self.gl.make_current()
        for start in range(0, len(physics), self.k):
            chunk = physics[start:start + self.k]
            for tile, p in enumerate(chunk):
                self.draw(p, tile)
            out[start:start + len(chunk)] = self.read()[:len(chunk)]

    def close(self) -> None:
        self.gl.make_current()
        self.context.free()
        self.gl.free()


def raw_rate(renderer, scene, data, physics) -> float:
    camera = scene.spec.camera or -1
    start = time.perf_counter()
    for p in physics:
        mujoco.mj_setState(scene.model, data, p, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(scene.model, data)
        renderer.update_scene(data, camera=camera)
        renderer.render()
    return len(physics) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1024, help="frames per path and scene")
    parser.add_argument("--bursts", type=int, default=20)
    parser.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 4, 16])
    args = parser.parse_args()
    print(f"MUJOCO_GL={empbench.GL_BACKEND}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; "
          f"{args.frames} frames per path and scene, medians of {args.bursts} bursts")
    for name in ("pendulum", "double_tunnel"):
        scene = load_scene(name)
        physics = scene.physics_states(scene.sample_reset(np.random.default_rng(0), args.frames))
        with FrameRenderer(scene.model, size=SIZE, camera=scene.spec.camera) as one:
            expected = one.render_states(mujoco.MjData(scene.model), physics,
                                         np.empty((len(physics), SIZE, SIZE, 3), np.uint8))
        tiled = {k: Tiles(scene, k) for k in args.tiles}
        raw = mujoco.Renderer(scene.model, SIZE, SIZE)
        data = mujoco.MjData(scene.model)
        try:
            # correctness first: every tile against one-by-one rendering, and a tile drawn alone
            identical, worst = {}, {}
            for k, t in tiled.items():
                got = np.empty_like(expected)
                t.render(physics, got)
                identical[k] = int(sum(np.array_equal(g, e) for g, e in zip(got, expected)))
                worst[k] = int(np.abs(got.astype(np.int16) - expected).max())
            untouched = None
            if max(args.tiles) > 1:
                t = tiled[max(args.tiles)]
                t.render(physics[:t.k], np.empty((t.k,) + expected.shape[1:], np.uint8))
                before = t.read().copy()
                t.gl.make_current()
                t.draw(physics[-1], 1)  # redraw tile 1 only
                after = t.read()
                untouched = bool(np.array_equal(np.delete(before, 1, axis=0), np.delete(after, 1, axis=0)))
            burst = max(16, args.frames // args.bursts)
            rates: dict[str, list[float]] = {"raw": [], **{f"tiles {k}": [] for k in tiled}}
            out = np.empty_like(expected)
            raw_rate(raw, scene, data, physics[:1])
            for b in range(args.bursts):
                chunk = physics[(b * burst) % len(physics):][:burst]
                rates["raw"].append(raw_rate(raw, scene, data, chunk))
                for k, t in tiled.items():
                    start = time.perf_counter()
                    t.render(chunk, out[:len(chunk)])
                    rates[f"tiles {k}"].append(len(chunk) / (time.perf_counter() - start))
        finally:
            raw.close()
            for t in tiled.values():
                t.close()
        medians = {key: float(np.median(v)) for key, v in rates.items()}
        one_per_read = medians.get("tiles 1")
        print(f"{name}: raw renderer {medians['raw']:.0f} frames/s (load {os.getloadavg()[0]:.1f})"
              + ("" if untouched is None else f"; drawing one tile leaves the others as they were: {untouched}"))
        for k in tiled:
            rate = medians[f"tiles {k}"]
            vs_one = f", {rate / one_per_read:.2f}x one frame per read" if one_per_read else ""
            print(f"  {k:>2} frame(s) per read: {rate:6.0f} frames/s = {rate / medians['raw']:.2f}x raw{vs_one}; "
                  f"byte-identical to one-by-one: {identical[k]}/{len(expected)} frames (largest difference "
                  f"{worst[k]} grey levels)")


if __name__ == "__main__":
    main()
