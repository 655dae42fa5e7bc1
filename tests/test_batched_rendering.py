"""Grid rendering in batches (one renderer, one MjData, every frame's state computed up front) gives exactly the
frames of one-by-one rendering."""

from __future__ import annotations

import numpy as np
import pytest

from empbench.envs import PixelRenderer


@pytest.mark.parametrize("name", ["pendulum", "double_tunnel"])
def test_batched_rendering_gives_the_frames_of_one_by_one_rendering(name):
    from empbench.rendering import FrameRenderer
    from empbench.scenes import load_scene

    scene = load_scene(name)
    grid = scene.grid((5, 5))
    states = grid.points[grid.mask.ravel()]
    r = PixelRenderer(scene)
    try:
        batched = r.render(states)
        again = np.concatenate([r.render(s[None]) for s in states[::-1]])[::-1]  # reversed: no state leaks over
    finally:
        r.close()
    assert np.array_equal(batched, again)
    # an independent one-by-one rendering: Scene.write_state and a fresh renderer per scene, frame by frame
    import mujoco

    data = mujoco.MjData(scene.model)
    dt, frames = scene.spec.control_dt, scene.spec.frames
    vel_of = {i: j for i, c in enumerate(scene.spec.state) for j, v in enumerate(scene.spec.state)
              if c.kind == "pos" and v.kind == "vel" and v.joint == c.joint}
    with FrameRenderer(scene.model, size=batched.shape[1], camera=scene.spec.camera) as fr:
        for s, got in zip(states, batched):
            for f in range(frames):
                pose = s.copy()
                for i, j in vel_of.items():
                    pose[i] = s[i] - (frames - 1 - f) * dt * s[j]
                scene.write_state(data, pose)
                assert np.array_equal(got[:, :, 3 * f:3 * f + 3], fr.render(data))
    assert len({batched[i].tobytes() for i in range(len(batched))}) > 1  # the states really look different
