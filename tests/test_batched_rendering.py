"""Grid rendering in batches (one renderer, one MjData, every frame's state computed up front) gives exactly the
frames of one-by-one rendering."""

from __future__ import annotations

import numpy as np
import pytest

from empbench.sim.envs import PixelRenderer


@pytest.mark.parametrize("name", ["pendulum", "double_tunnel"])
def test_batched_rendering_gives_the_frames_of_one_by_one_rendering(name):
    from empbench.sim.rendering import FrameRenderer
    from empbench.sim.scenes import load_scene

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


# --- the frames of MuJoCo's own renderer ----------------------------------------------------------------------
# FrameRenderer drives mjv_updateScene / mjr_render / mjr_readPixels itself; these tests hold it, the batched
# path and the env's observation to mujoco.Renderer's frames, byte for byte.

def _mujoco_frames(scene, poses, size=64):
    """Each raw pose drawn by a fresh mujoco.Renderer through Scene.write_state: (n, size, size, 3)."""
    import mujoco

    data = mujoco.MjData(scene.model)
    renderer = mujoco.Renderer(scene.model, size, size)
    try:
        frames = []
        for pose in poses:
            scene.write_state(data, pose)
            renderer.update_scene(data, camera=scene.spec.camera if scene.spec.camera is not None else -1)
            frames.append(renderer.render())
        return np.stack(frames)
    finally:
        renderer.close()


def _stacked_poses(scene, state):
    """The poses of one raw state's stacked frames, oldest first, worked out here from the spec."""
    dt, frames = scene.spec.control_dt, scene.spec.frames
    vel_of = {i: j for i, c in enumerate(scene.spec.state) for j, v in enumerate(scene.spec.state)
              if c.kind == "pos" and v.kind == "vel" and v.joint == c.joint}
    poses = []
    for f in range(frames):
        pose = np.array(state, dtype=np.float64)
        for i, j in vel_of.items():
            pose[i] = state[i] - (frames - 1 - f) * dt * state[j]
        poses.append(pose)
    return poses


def _unstack(pixels, frames):
    """(n, H, W, 3*frames) -> (n*frames, H, W, 3), frames of a state in order."""
    n, h, w, _ = pixels.shape
    return pixels.reshape(n, h, w, frames, 3).transpose(0, 3, 1, 2, 4).reshape(n * frames, h, w, 3)


@pytest.mark.parametrize("name", ["pendulum", "double_tunnel", "dmc:pendulum-swingup", "dmc:cartpole-balance"])
def test_batched_frames_are_mujoco_renderers_frames(name):
    from empbench.sim.scenes import load_scene

    scene = load_scene(name)
    if scene.state_dim == 2:
        grid = scene.grid((5, 5))
        states = grid.points[grid.mask.ravel()]
    else:  # the grid is a slice of the state (cartpole: two of its four components); reset draws are whole states
        states = scene.sample_reset(np.random.default_rng(0), 25)
    with PixelRenderer(scene) as r:
        batched = r.render(states)
    expected = _mujoco_frames(scene, [p for s in states for p in _stacked_poses(scene, s)])
    assert np.array_equal(_unstack(batched, scene.spec.frames), expected)
    assert len({f.tobytes() for f in expected}) > len(states) // 2  # the poses really look different


@pytest.mark.parametrize("name", ["pendulum", "double_tunnel"])
def test_env_pixel_observation_is_mujoco_renderers_frames(name):
    from empbench.sim.envs import EmpowermentEnv
    from empbench.sim.scenes import load_scene

    scene = load_scene(name)
    env = EmpowermentEnv(scene, obs="pixels")
    try:
        obs, info = env.reset(seed=1)
        observations, states = [obs], [info["state"]]
        env.action_space.seed(1)
        for _ in range(6):
            obs, _, term, trunc, info = env.step(env.action_space.sample())
            observations.append(obs)
            states.append(info["state"])
            assert not (term or trunc)
    finally:
        env.close()
    expected = _mujoco_frames(scene, [p for s in states for p in _stacked_poses(scene, s)])
    assert np.array_equal(_unstack(np.stack(observations), scene.spec.frames), expected)
    assert len({o.tobytes() for o in observations}) > 1


def test_live_frames_are_the_rendered_states_frames_and_leave_the_physics_alone():
    """The tunnel's env draws each observation from its own MjData (its position stages brought up to date, no
    second MjData, no mj_forward): over many steps and several episodes those frames are exactly
    PixelRenderer.render's of the same states, and the states are exactly those of an env that does not render."""
    from empbench.sim.envs import EmpowermentEnv

    pixels, plain = EmpowermentEnv("double_tunnel", obs="pixels"), EmpowermentEnv("double_tunnel", obs="state")
    rng = np.random.default_rng(0)
    frames, states = [], []
    try:
        for episode in range(4):
            obs, info = pixels.reset(seed=episode)
            plain.reset(seed=episode)
            frames.append(obs)
            states.append(info["state"])
            for _ in range(60):
                action = rng.uniform(pixels.action_space.low, pixels.action_space.high)
                obs, _, term, trunc, info = pixels.step(action)
                assert np.array_equal(info["state"], plain.step(action)[4]["state"])
                frames.append(obs)
                states.append(info["state"])
                if term or trunc:
                    break
        with PixelRenderer(pixels.scene) as r:
            assert r.renders_live
            assert np.array_equal(np.stack(frames), r.render(np.stack(states)))
    finally:
        pixels.close()
        plain.close()
    assert len({f.tobytes() for f in frames}) > len(frames) // 2  # the mass really moves


def test_stacked_frames_are_not_drawn_live(pendulum):
    import mujoco

    with PixelRenderer(pendulum) as r:
        assert not r.renders_live  # two frames: the older one is a pose moved back, not the live one
        with pytest.raises(ValueError, match="not the live pose"):
            r.render_live(mujoco.MjData(pendulum.model))


def test_interleaved_renderers_each_draw_their_own_scene(pendulum):
    """Each renderer makes its own GL context current: renderers of two scenes at two sizes (and a
    mujoco.Renderer between them, which makes its own context current) used in turn each give their own frames."""
    import mujoco

    from empbench.sim.rendering import FrameRenderer
    from empbench.sim.scenes import load_scene

    tunnel = load_scene("double_tunnel")
    tunnel.model.vis.global_.offwidth = tunnel.model.vis.global_.offheight = 96  # for mujoco.Renderer at 96
    sizes = {pendulum: 64, tunnel: 96}
    states = {pendulum: np.array([[0.4, 0.0], [2.5, 0.0]]), tunnel: np.array([[-5.0, 8.0], [5.0, -8.0]])}
    expected = {scene: _mujoco_frames(scene, s, size=sizes[scene]) for scene, s in states.items()}
    datas = {scene: mujoco.MjData(scene.model) for scene in states}
    renderers = {scene: FrameRenderer(scene.model, size=sizes[scene], camera=scene.spec.camera) for scene in states}
    other = mujoco.Renderer(pendulum.model, 64, 64)
    try:
        for i in range(2):
            for scene, r in renderers.items():
                scene.write_state(datas[scene], states[scene][i])
                other.update_scene(datas[pendulum], camera=-1)
                other.render()  # another context current in between
                assert np.array_equal(r.render(datas[scene]), expected[scene][i])
        other.close()  # no context current now
        for scene, r in renderers.items():
            assert np.array_equal(r.render(datas[scene]), expected[scene][1])
    finally:
        other.close()
        for r in renderers.values():
            r.close()


def test_frames_larger_than_the_models_offscreen_buffer(pendulum):
    """A size over the model's offscreen buffer (64 x 64 in the scene's XML) grows the renderer's own buffer,
    leaving the model as it was, and draws what mujoco.Renderer draws with a model whose buffer is that big."""
    import mujoco

    from empbench.sim.rendering import FrameRenderer
    from empbench.sim.scenes import load_scene

    data = mujoco.MjData(pendulum.model)
    pendulum.write_state(data, np.array([0.7, 0.0]))
    with FrameRenderer(pendulum.model, size=96, camera=pendulum.spec.camera) as r:
        frame = r.render(data)
    assert (pendulum.model.vis.global_.offwidth, pendulum.model.vis.global_.offheight) == (64, 64)
    big = load_scene("pendulum")
    big.model.vis.global_.offwidth = big.model.vis.global_.offheight = 96
    assert np.array_equal(frame, _mujoco_frames(big, [np.array([0.7, 0.0])], size=96)[0])


def test_frame_renderer_refuses_a_missing_camera_and_use_after_close(pendulum):
    import mujoco

    from empbench.sim.rendering import FrameRenderer

    with pytest.raises(ValueError, match="'nowhere' does not exist"):
        FrameRenderer(pendulum.model, camera="nowhere")
    data = mujoco.MjData(pendulum.model)
    pendulum.write_state(data, np.array([0.3, 0.0]))
    with FrameRenderer(pendulum.model, camera=pendulum.spec.camera) as r:
        out = np.zeros((64, 64, 3), dtype=np.uint8)
        assert r.render(data, out=out) is out and out.any()
    with pytest.raises(RuntimeError, match="closed"):  # the context manager closed it
        r.render(data)
    r.close()  # closing twice is harmless
    with pytest.raises(ValueError, match="out has shape"):
        with FrameRenderer(pendulum.model) as r2:
            r2.render_states(data, pendulum.physics_states(np.zeros((2, 2))), np.empty((3, 64, 64, 3), np.uint8))


def test_stacked_poses_move_every_position_back_along_its_own_velocity():
    """dm_control's cartpole stacks two frames of two positions (slider, hinge) with their two velocities."""
    from empbench.sim.scenes import load_scene

    scene = load_scene("dmc:cartpole-balance")
    states = scene.sample_reset(np.random.default_rng(0), 16)
    with PixelRenderer(scene) as r:
        poses = r.poses(states)
        assert np.array_equal(r.poses(states[3]), poses[3:4])  # one state, as the env passes it
    assert np.array_equal(poses, np.array([_stacked_poses(scene, s) for s in states]))
    assert not np.array_equal(poses[:, 0], poses[:, 1])
