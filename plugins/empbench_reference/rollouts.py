"""End points of every k-step action sequence over a discrete alphabet: by prefix tree, or by enumeration.

Both return the raw final states (n, L**(k*nu), d) in the same order: sequence index = sum_t c_t * C**(k-1-t),
where c_t indexes the step choice at step t among C = L**nu choices (the first step varies slowest, as in
``itertools.product``). NaN rows mark sequences MuJoCo could not carry out (see :meth:`Scene.rollout`).

* :func:`tree_finals` rolls the sequence tree out level by level: the C children of every node at level t start
  from that node's full MuJoCo state vector, so a state needs C + C^2 + ... + C^k agent steps instead of
  k * C^k (363 instead of 1,215 on the pendulum, 1,364 instead of 5,120 on the tunnel). All nodes of one level,
  for many start states, go to one threaded ``mujoco.rollout`` call.
* :func:`enumerated_finals` rolls every sequence out from the start, one full k-step rollout each: the original
  method, kept as the baseline the tree is tested and benchmarked against.

The two agree bit for bit where the dynamics has no constraint solver (the pendulum): the full-physics state
vector holds everything a step reads. With contacts (the tunnel) each tree level starts the solver without a
warm-start where enumeration carries it over; the solver converges to the same contact forces either way, to
round-off (tests/test_reference.py bounds the landscape difference).
"""

from __future__ import annotations

import itertools

import numpy as np

from empbench.contract.scene import Scene
from empbench.maths import alphabets

#: Leaf rollouts per ``mujoco.rollout`` call (bounds the (rollouts, substeps, nstate) output array).
LEAVES_PER_CALL = 2**16


def step_choices(scene: Scene, levels: int) -> np.ndarray:
    """The C = levels**nu actions of one control step, (C, nu), in ``itertools.product`` order."""
    if levels < 2:
        raise ValueError(f"levels must be >= 2, got {levels}")
    per_dim = [np.linspace(lo, hi, levels) for lo, hi in zip(scene.spec.action_low, scene.spec.action_high)]
    return np.array(list(itertools.product(*per_dim)), dtype=np.float64).reshape(-1, scene.nu)


def action_alphabet(scene: Scene, levels: int) -> np.ndarray:
    """The scene's alphabet (:func:`empbench.maths.alphabets.action_alphabet`: every k-step sequence over
    ``levels`` values per actuator, blocks held for ``alphabet_hold`` steps), in the tree's order when hold is 1."""
    return alphabets.action_alphabet(scene, levels)


def enumerated_finals(scene: Scene, states: np.ndarray, levels: int) -> np.ndarray:
    """Baseline: one full k-step rollout per sequence and start state. (n, M, d) raw final states."""
    alphabet = action_alphabet(scene, levels)
    states = np.atleast_2d(states)
    m = len(alphabet)
    init = np.repeat(states, m, axis=0)
    actions = np.tile(alphabet, (len(states), 1, 1))
    return scene.rollout(init, actions).reshape(len(states), m, -1)


def tree_finals(scene: Scene, states: np.ndarray, levels: int) -> np.ndarray:
    """Prefix tree: level by level, forking every node's MuJoCo state. (n, M, d) raw final states.

    Counts each of the n * M sequences as one rollout in ``scene.faults`` (as :func:`enumerated_finals` does),
    and a sequence as unstable when any step of its prefix was.
    """
    steps = step_choices(scene, levels)
    states = np.atleast_2d(np.asarray(states, dtype=np.float64))
    n, c, k = len(states), len(steps), scene.horizon
    m = c**k
    per_call = max(1, LEAVES_PER_CALL // m)
    out = np.empty((n, m, scene.state_dim))
    for lo in range(0, n, per_call):
        block = states[lo: lo + per_call]
        root = scene.physics_states(block)  # (b, nstate)
        phys, ok, owner = root, np.ones(len(block), dtype=bool), np.arange(len(block))
        for _ in range(k):
            # node-major, choice-minor: child index = parent index * C + choice
            parents = np.repeat(phys, c, axis=0)
            ok, owner = np.repeat(ok, c), np.repeat(owner, c)
            parents[~ok] = root[owner[~ok]]  # a failed prefix forks from its start (quietly), stays failed
            phys, good = scene.advance_physics(parents, np.tile(steps, (len(phys), 1))[:, None, :])
            ok &= good
        finals = scene.states_from_physics(phys)
        finals[~ok] = np.nan
        out[lo: lo + len(block)] = finals.reshape(len(block), m, -1)
        scene.faults.rollouts += len(ok)
        scene.faults.unstable += int(np.count_nonzero(~ok))
    return out
