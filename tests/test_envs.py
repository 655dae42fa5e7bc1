"""Gymnasium envs: registration, check_env in both observation modes, determinism, exact state, real pixels."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import empbench
from empbench.sim.envs import ENV_IDS, EmpowermentEnv, PixelRenderer
from empbench.sim.rendering import is_blank


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
@pytest.mark.parametrize("obs", ["state", "circular", "pixels"])
def test_check_env_passes(env_id, obs):
    env = gymnasium.make(env_id, obs=obs)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_same_seed_same_rollout(env_id):
    def rollout(seed):
        env = gymnasium.make(env_id, obs="state")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(20):
            obs, *_ = env.step(env.action_space.sample())
            out.append(obs)
        env.close()
        return np.array(out)

    assert np.array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_circular_observation_is_continuous_where_the_wrapped_angle_jumps(pendulum):
    """At the hanging start (theta = pi) the wrapped state jumps from +1 to -1; (cos, sin, theta_dot/8) does not,
    and it still names the state: theta and theta_dot come back from it."""
    near = np.array([[np.pi - 1e-3, 0.5], [np.pi + 1e-3, 0.5]])
    wrapped, circ = pendulum.normalise(near), pendulum.circular(near)
    assert abs(wrapped[0, 0] - wrapped[1, 0]) > 1.9
    assert circ.shape == (2, pendulum.circular_dim) == (2, 3)
    assert np.abs(circ[0] - circ[1]).max() < 3e-3
    theta = np.arctan2(circ[:, 1], circ[:, 0])
    np.testing.assert_allclose(pendulum.wrap(near)[:, 0], theta, atol=1e-12)
    np.testing.assert_allclose(circ[:, 2] * pendulum.spec.state_scale[1], near[:, 1])
    env = EmpowermentEnv(pendulum, obs="circular", reset="start")
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs, pendulum.circular(info["state"]).astype(np.float32))
    np.testing.assert_allclose(obs, [-1.0, 0.0, 0.0], atol=1e-7)
    env.close()


def test_pixel_observation_shapes():
    env = gymnasium.make("empbench/Pendulum-v0", obs="pixels")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, 64, 6) and obs.dtype == np.uint8
    env.close()
    env = gymnasium.make("empbench/DoubleTunnel-v0", obs="pixels")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, 64, 3)
    env.close()


def test_frames_are_not_blank_and_depend_on_the_state(pendulum, tunnel):
    for scene, a, b in ((pendulum, [0.0, 0.0], [2.0, 0.0]), (tunnel, [-5.0, 8.0], [5.0, -8.0])):
        with PixelRenderer(scene) as view:
            frames = view.render(np.array([a, b]))
        for f in frames:
            assert not is_blank(f)
        assert np.abs(frames[0].astype(int) - frames[1].astype(int)).sum() > 1000


def test_pendulum_stacked_frames_encode_velocity(pendulum):
    with PixelRenderer(pendulum) as view:
        still, moving = view.render(np.array([[1.0, 0.0], [1.0, 5.0]]))
    assert np.array_equal(still[..., :3], still[..., 3:])  # at rest both frames agree
    assert not np.array_equal(moving[..., :3], moving[..., 3:])
    assert np.array_equal(still[..., 3:], moving[..., 3:])  # the current frame shows the same pose


def test_pendulum_rendering_lights_enough_pixels(pendulum):
    with PixelRenderer(pendulum) as view:
        frame = view.render(np.array([[0.5, 0.0]]))[0, ..., :3].astype(int)
    background = frame[0, 0]
    lit = np.abs(frame - background).sum(-1) > 60
    assert lit.mean() > 0.04  # a thick pole and bob, not a 1-px rod


def test_set_state_is_exact_and_reset_modes():
    env = EmpowermentEnv("pendulum", obs="state", reset="start")
    obs, info = env.reset(seed=0)
    assert np.allclose(info["state"], [np.pi, 0.0])
    env.set_state(np.array([0.25, -1.5]))
    assert np.array_equal(env.get_state(), [0.25, -1.5])
    env.close()


def test_tunnel_goal_gives_reward_and_ends_episode():
    env = EmpowermentEnv("double_tunnel", obs="state")
    env.reset(seed=0, options={"state": [0.0, -6.5]})
    _, reward, terminated, truncated, _ = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert reward == 1.0 and terminated and not truncated
    env.close()


def test_one_state_goal_check_agrees_with_the_batched_one(tunnel):
    """Box.holds (the env step's plain-Python check of one state) says what Box.contains says, bounds and NaN
    included."""
    goal = tunnel.spec.goal
    rng = np.random.default_rng(0)
    span = goal.high - goal.low
    states = goal.low + span * rng.uniform(-0.5, 1.5, (2000, len(span)))
    states[:50] = goal.low  # on the bounds
    states[50:100] = goal.high
    states[100:110, 0] = np.nan
    states[110:120] = np.nextafter(goal.high, np.inf)  # just past them
    expected = goal.contains(states)
    assert 0 < expected.sum() < len(states) - 100  # both answers occur
    assert [goal.holds(s.tolist()) for s in states] == expected.tolist()


def test_gl_backend_selected():
    assert empbench.GL_BACKEND in ("egl", "osmesa", "glfw", "glx") or empbench.GL_BACKEND is not None


def test_importing_mujoco_first_gives_a_clear_rendering_error():
    import os
    import subprocess
    import sys

    code = ("import mujoco, empbench\n"
            "from empbench.sim.rendering import FrameRenderer, RenderingUnavailable\n"
            "from empbench.sim.scenes import load_scene\n"
            "try:\n    FrameRenderer(load_scene('pendulum').model)\nexcept RenderingUnavailable as e:\n"
            "    print('CLEAR', e)\nelse:\n    print('RENDERED')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert "CLEAR" in out.stdout and "Import empbench before mujoco" in out.stdout, out.stdout + out.stderr


def test_missing_gl_libraries_are_named_with_their_debian_packages():
    from empbench.sim.rendering import INSTALL_HINT, missing_packages_message

    text = missing_packages_message()
    assert "egl:" in text and "osmesa:" in text
    assert "libegl1 libgl1-mesa-dri libopengl0" in INSTALL_HINT and "libosmesa6" in INSTALL_HINT


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_both_headless_backends_render_real_frames(backend):
    import os
    import subprocess
    import sys

    code = ("import empbench, numpy as np\nfrom empbench.sim.envs import PixelRenderer\n"
            "from empbench.sim.scenes import load_scene\nfrom empbench.sim.rendering import is_blank\n"
            "v = PixelRenderer(load_scene('pendulum'))\nf = v.render(np.array([[0.5, 0.0]]))[0]\nv.close()\n"
            "print('GL', empbench.GL_BACKEND, 'BLANK' if is_blank(f) else 'OK')\n")
    env = {**os.environ, "MUJOCO_GL": backend}
    if backend == "osmesa":
        env["PYOPENGL_PLATFORM"] = "osmesa"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert f"GL {backend} OK" in out.stdout, out.stdout + out.stderr


_FRAMES_CODE = ("import os, sys, hashlib, numpy as np, empbench\nfrom empbench.sim.envs import PixelRenderer\n"
                "from empbench.sim.scenes import load_scene\nh = hashlib.sha256()\n"
                "for name in ('pendulum', 'double_tunnel'):\n"
                "    scene = load_scene(name)\n"
                "    states = np.concatenate([scene.grid().points[::7],\n"
                "                             scene.sample_reset(np.random.default_rng(3), 40)])\n"
                "    with PixelRenderer(scene) as r:\n        h.update(r.render(states).tobytes())\n"
                "print('THREADS', os.environ.get('LP_NUM_THREADS'), 'FRAMES', h.hexdigest())\n")


def _frames_digest(threads: str | None) -> tuple[str, str]:
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
    if threads is not None:
        env["LP_NUM_THREADS"] = threads
    out = subprocess.run([sys.executable, "-c", _FRAMES_CODE], capture_output=True, text=True, env=env, timeout=300)
    words = out.stdout.split()
    assert "FRAMES" in words, out.stdout + out.stderr
    return words[words.index("THREADS") + 1], words[words.index("FRAMES") + 1]


def test_the_rasteriser_draws_in_the_calling_thread_with_the_same_frames():
    """Importing empbench sets LP_NUM_THREADS=0 (llvmpipe without worker threads, ~3x faster at 64 x 64) unless the
    user set it, and the frames are those of the threaded rasteriser to the bit, on both scenes."""
    default_threads, default_frames = _frames_digest(None)
    threaded, threaded_frames = _frames_digest("2")
    assert default_threads == "0"
    assert threaded == "2"  # an explicit value wins
    assert default_frames == threaded_frames
