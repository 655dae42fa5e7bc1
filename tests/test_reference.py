"""The Blahut–Arimoto reference: sanity of the landscapes, bounds, determinism, caching."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from empbench.base.cache import ArrayCache
from empbench.base.errors import EmpbenchError
from empbench.sim.scenes import load_scene
from empbench_reference.compute import default_levels, grid_reference, reference_landscape, refined_landscape
from empbench_reference.rollouts import action_alphabet


def test_alphabet_enumerates_every_sequence(pendulum, tunnel):
    alpha = action_alphabet(pendulum, 3)
    assert alpha.shape == (243, 5, 1) and len(np.unique(alpha.reshape(243, -1), axis=0)) == 243
    assert set(np.unique(alpha)) == {-1.0, 0.0, 1.0}
    assert action_alphabet(tunnel, 2).shape == (1024, 5, 2)
    assert default_levels(pendulum) == 3 and default_levels(tunnel) == 2


def test_pendulum_reference_peaks_upright_and_is_lowest_hanging(data_dir):
    scene = load_scene(str(data_dir / "pendulum_9x9.xml"))  # the 9 x 9 grid holds theta in {0, +-pi}, vel 0
    grid = scene.grid()
    land = grid_reference(scene, grid, progress=False)
    value = land.value.reshape(grid.shape)
    theta, vel = grid.axes
    upright = value[np.argmin(np.abs(theta)), np.argmin(np.abs(vel))]
    hanging = value[np.argmin(np.abs(theta - np.pi)), np.argmin(np.abs(vel))]
    rest = value[:, np.argmin(np.abs(vel))]
    # theta = -pi and +pi are the same hanging state: their values may differ in the last bit (they did on an AMD
    # EPYC), so "lowest" is up to rounding
    assert upright == rest.max() and hanging <= rest.min() + 1e-12
    assert abs(rest[0] - rest[-1]) <= 1e-12
    assert upright > hanging + 0.2
    assert np.all(land.lower <= land.value + 1e-12) and np.all(land.value <= land.upper + 1e-12)


def test_tunnel_reference_is_lower_inside_the_narrow_tunnel(tunnel):
    rng = np.random.default_rng(0)
    narrow = np.column_stack([rng.uniform(-0.5, 0.5, 12), rng.uniform(-3.0, 3.0, 12)])
    open_space = np.column_stack([rng.uniform(-6.0, 6.0, 12), rng.uniform(6.5, 8.5, 12)])
    land = reference_landscape(tunnel, np.vstack([narrow, open_space]), progress=False)
    assert land.value[:12].mean() < land.value[12:].mean() - 0.2


def test_refined_landscape_merges_end_points_past_the_alphabet_limit(tunnel):
    # one open-space state (x-walls out of reach) and one inside the narrow tunnel
    states = np.array([[-4.5, 7.5], [0.0, 0.0]])
    declared = reference_landscape(tunnel, states, progress=False).value
    # at the declared levels the one-state-at-a-time path gives the same values
    assert np.allclose(refined_landscape(tunnel, states, 2, progress=False).value, declared, atol=1e-9)
    # 3 levels: 3^10 = 59,049 sequences per state, which the mixture cannot hold, but few distinct end points
    with pytest.raises(EmpbenchError, match="59049 action sequences"):
        reference_landscape(tunnel, states, levels=3, progress=False)
    finer = refined_landscape(tunnel, states, 3, progress=False)
    assert finer.sequences == 59_049
    # a finer alphabet of the same box moves the values a little (the tunnel's grid: at most 0.016 nats) and keeps
    # the narrow tunnel below open space
    assert np.all(np.abs(finer.value - declared) < 0.05) and finer.value[1] < finer.value[0] - 0.2
    with pytest.raises(EmpbenchError, match="distinct end points"):
        reference_landscape(tunnel, states[:1], levels=3, progress=False, max_distinct=100)


def test_reference_is_deterministic(pendulum):
    states = np.array([[0.3, 1.0], [2.0, -3.0]])
    a = reference_landscape(pendulum, states, progress=False)
    b = reference_landscape(pendulum, states, progress=False)
    assert np.array_equal(a.value, b.value) and np.array_equal(a.lower, b.lower)


def test_grid_reference_is_cached_and_a_corrupt_entry_is_recomputed(data_dir, _isolated_cache):
    scene = load_scene(str(data_dir / "pendulum_9x9.xml"))
    grid = scene.grid((3, 3))
    first = grid_reference(scene, grid, progress=False)
    assert not first.cached
    second = grid_reference(scene, grid, progress=False)
    assert second.cached and np.array_equal(first.value, second.value, equal_nan=True)
    entry = next((_isolated_cache / "reference").glob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:-20])  # truncate: the recorded digest no longer matches
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        third = grid_reference(scene, grid, progress=False)
    assert not third.cached and np.array_equal(first.value, third.value, equal_nan=True)
    assert any("ignoring cache entry" in str(w.message) for w in caught)
    meta = json.loads(next((_isolated_cache / "reference").glob("*.json")).read_text())
    assert meta["levels"] == 3 and len(meta["sha256"]) == 64


def test_cache_never_trusts_a_file_it_did_not_write(tmp_path):
    cache = ArrayCache("x", root=tmp_path)
    cache.put("k", {"a": np.arange(3)})
    (tmp_path / "x" / "k.npz").write_bytes(b"PK\x03\x04 not ours")
    with pytest.warns(UserWarning, match="ignoring cache entry"):
        assert cache.get("k") is None


def test_reference_cli_reports_bounds_and_alphabet_refinement(data_dir):
    import os
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "empbench.cli", "reference", str(data_dir / "pendulum_9x9.xml"),
                          "--no-progress"], capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    assert "243 action sequences per state (3 levels)" in out.stdout and "certified" in out.stdout
    assert "refinement 3 -> 4 levels on a 5x5 grid" in out.stdout and "Spearman" in out.stdout
    again = subprocess.run([sys.executable, "-m", "empbench.cli", "reference", str(data_dir / "pendulum_9x9.xml"),
                            "--no-progress", "--no-refine"], capture_output=True, text=True, timeout=300,
                           env=dict(os.environ))
    assert "from cache" in again.stdout
    bad = subprocess.run([sys.executable, "-m", "empbench.cli", "reference", "pendulum", "--levels", "1"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--levels must be >= 2" in bad.stderr


def test_a_states_reference_does_not_depend_on_its_batch_neighbours(pendulum):
    # regression: a Monte Carlo I(q) once drew its noise with a chunk-dependent shape (0.25 nats of drift)
    states = np.array([[-3 * np.pi / 4, 0.0], [0.0, 0.0], [np.pi, 0.0], [1.0, 4.0]])
    together = reference_landscape(pendulum, states, progress=False).value
    alone = [reference_landscape(pendulum, s[None], progress=False).value[0] for s in states]
    assert np.allclose(together, alone, atol=1e-9)
    # and the landscape is symmetric under (theta, theta_dot) -> (-theta, -theta_dot), as the physics is
    mirrored = reference_landscape(pendulum, -states, progress=False).value
    assert np.allclose(together, mirrored, atol=1e-6)


# --------------------------------------------------------------------------- prefix tree against enumeration
def test_prefix_tree_end_points_equal_enumeration(pendulum, tunnel):
    from empbench_reference.rollouts import enumerated_finals, tree_finals

    rng = np.random.default_rng(1)
    for scene, states, atol in ((pendulum, pendulum.sample_reset(rng, 3), 0.0),
                                (tunnel, np.array([[-8.6, 8.6], [0.0, -2.0], [7.5, 0.0]]), 1e-12)):
        tree = tree_finals(scene, states, default_levels(scene))
        enum = enumerated_finals(scene, states, default_levels(scene))
        assert tree.shape == enum.shape == (3, len(action_alphabet(scene, default_levels(scene))), 2)
        # the pendulum has no constraint solver: the forked MuJoCo state is the whole state, bit for bit
        assert np.max(np.abs(tree - enum)) <= atol
        assert np.ptp(tree[:, :, 0]) > 0.1  # the sequences really go to different places


def test_prefix_tree_landscape_equals_enumeration_on_a_small_grid(pendulum, tunnel):
    for scene, shape in ((pendulum, (5, 5)), (tunnel, (8, 8))):  # 16 collision-free tunnel states
        grid = scene.grid(shape)
        pts = grid.points[grid.mask.ravel()]
        tree = reference_landscape(scene, pts, progress=False)
        enum = reference_landscape(scene, pts, progress=False, rollouts="enumerate")
        for name in ("value", "lower", "upper"):
            assert np.max(np.abs(getattr(tree, name) - getattr(enum, name))) <= 1e-9, (scene.name, name)
        assert np.ptp(tree.value) > 0.1


def test_prefix_tree_marks_every_sequence_through_an_unstable_prefix(data_dir):
    from empbench.contract.scene import Scene
    from empbench_reference.rollouts import enumerated_finals, tree_finals

    wall = Scene.from_xml_path(data_dir / "unstable_wall.xml")
    states = np.array([[0.0, 0.0], [1.1, 0.0], [0.9, 1.0]])
    tree = tree_finals(wall, states, 2)
    bad_tree = np.isnan(tree).any(axis=-1)
    assert bad_tree[1].all() and not bad_tree[0].any()  # in contact from the start: every sequence fails
    assert wall.faults.rollouts == tree.shape[0] * tree.shape[1]
    assert wall.faults.unstable == int(bad_tree.sum())
    enum = enumerated_finals(wall, states, 2)
    assert np.array_equal(bad_tree, np.isnan(enum).any(axis=-1))
    assert np.allclose(tree[~bad_tree], enum[~bad_tree], atol=1e-12, rtol=0)


def test_reference_refuses_an_unknown_rollout_method(pendulum):
    with pytest.raises(ValueError, match="rollouts must be one of"):
        reference_landscape(pendulum, np.zeros((1, 2)), progress=False, rollouts="magic")
