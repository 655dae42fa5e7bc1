"""empbench.sim.collect: seeded random-policy collection, compact storage, windows as views."""

from __future__ import annotations

import numpy as np
import pytest

import empbench  # noqa: F401  (picks the GL backend before mujoco is imported)
from empbench.sim.collect import collect


@pytest.fixture(scope="module")
def data(pendulum):
    return collect(pendulum, 6, 10, seed=3, progress=False)


def test_shapes_and_transition_count(pendulum, data):
    assert data.states.shape == (6, 11, 2)
    assert data.actions.shape == (6, 10, 1)
    assert data.frames.shape == (6, 11, 64, 64, 6) and data.frames.dtype == np.uint8
    assert data.transitions == 60
    lo, hi = pendulum.spec.action_low, pendulum.spec.action_high
    assert np.all(data.actions >= lo) and np.all(data.actions <= hi)
    assert data.frames.std() > 2  # not blank


def test_seeded_collection_is_reproducible(pendulum, data):
    again = collect(pendulum, 6, 10, seed=3, progress=False)
    assert np.array_equal(again.states, data.states)
    assert np.array_equal(again.actions, data.actions)
    assert np.array_equal(again.frames, data.frames)
    other = collect(pendulum, 6, 10, seed=4, pixels=False, progress=False)
    assert not np.array_equal(other.states, data.states)
    assert other.frames is None


def test_frames_are_the_same_on_several_render_workers(pendulum, data):
    for workers in (2, 4, 9):  # 9 workers for 6 trajectories: one each, no empty share
        again = collect(pendulum, 6, 10, seed=3, progress=False, render_workers=workers)
        assert np.array_equal(again.frames, data.frames), workers
        assert np.array_equal(again.states, data.states)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_render_workers_must_be_a_whole_positive_number(pendulum, workers):
    with pytest.raises(ValueError, match="render_workers"):
        collect(pendulum, 2, 2, seed=0, progress=False, render_workers=workers)


def test_windows_are_views_not_copies(data):
    w = data.windows(5)
    assert w.shape == (6, 6) and len(w) == 36
    for arr, base in ((w.frames_t, data.frames), (w.frames_tk, data.frames), (w.actions, data.actions),
                      (w.states_t, data.states), (w.states_tk, data.states)):
        assert np.shares_memory(arr, base)
        assert not arr.flags.owndata
    # the frame views step through the one trajectory buffer: same strides, no new frame memory
    assert w.frames_t.strides == data.frames.strides
    assert w.actions.shape == (6, 6, 5, 1)
    held = data.windows(5, slice(4, None))
    assert held.shape == (2, 6) and np.shares_memory(held.frames_t, data.frames)
    with pytest.raises(TypeError):
        data.windows(5, np.array([0, 1]))


def test_window_contents_match_trajectories(pendulum, data):
    k = 5
    w = data.windows(k)
    i, t = 2, 3
    assert np.array_equal(w.frames_t[i, t], data.frames[i, t])
    assert np.array_equal(w.frames_tk[i, t], data.frames[i, t + k])
    assert np.array_equal(w.actions[i, t], data.actions[i, t:t + k])
    # without process noise, S_{t+k} is the exact k-step rollout of S_t under the window's actions
    final = pendulum.rollout(w.states_t[i, t][None], w.actions[i, t][None])
    assert np.allclose(final[0], w.states_tk[i, t], atol=1e-9)


def test_sample_returns_torch_batches(data):
    import torch

    w = data.windows(5)
    b = w.sample(np.random.default_rng(0), 7)
    assert b["frames_t"].shape == (7, 64, 64, 6) and b["frames_t"].dtype == torch.uint8
    assert b["actions"].shape == (7, 5) and b["actions"].dtype == torch.float32
    b2 = w.sample(np.random.default_rng(0), 7)
    assert torch.equal(b["frames_tk"], b2["frames_tk"])


def test_process_noise_perturbs_states(pendulum):
    clean = collect(pendulum, 3, 4, seed=1, pixels=False, progress=False)
    noisy = collect(pendulum, 3, 4, seed=1, pixels=False, progress=False, process_noise=0.05)
    assert np.array_equal(clean.states[:, 0], noisy.states[:, 0])
    assert not np.allclose(clean.states[:, 1:], noisy.states[:, 1:])
    with pytest.raises(ValueError):
        collect(pendulum, 3, 4, seed=1, pixels=False, progress=False, process_noise=-1)
    with pytest.raises(ValueError):
        clean.windows(5)  # longer than the trajectories
