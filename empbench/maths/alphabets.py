"""Action alphabets: which k-step sequences the reference (and any estimator that reads a channel over an alphabet)
enumerates, and the refusal of what cannot be.

A scene's full alphabet is every sequence over ``levels`` evenly spaced values per actuator and step:
``levels**(k*nu)`` sequences. That grows past what enumeration (and an M x M Blahut-Arimoto) can afford long before
interesting horizons (2**20 at k = 20 with one actuator), so a scene may declare a *structured* alphabet instead:
``empbench:alphabet_hold = h`` holds each action for h steps (the last block may be shorter), giving
``levels**(ceil(k/h)*nu)`` sequences. The structured alphabet is a subset of the full one, so its capacity is a
certified lower bound on the full alphabet's; the reference reports the certified bracket of the structured
channel itself, which is the channel such a scene declares. ``empbench:alphabet_levels`` fixes the levels.

Nothing is approximated silently: an alphabet over :data:`MAX_ENUMERATED` sequences is refused with an error that
names the fields that would make it enumerable.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from empbench.base.errors import EmpbenchError
from empbench.contract.scene import Scene

MAX_SEQUENCES = 1024  # the default alphabet's cap per state (the levels are chosen to fit it)
MAX_ENUMERATED = 4096  # no alphabet larger than this is ever enumerated (an M x M mixture per state)


class AlphabetTooLarge(EmpbenchError):
    """The reference was asked to enumerate more sequences than it can bound; the message says how to fix it."""


def blocks(scene: Scene) -> int:
    """Independent action blocks per sequence: ceil(k / hold)."""
    return math.ceil(scene.horizon / scene.spec.alphabet_hold)


def sequence_count(scene: Scene, levels: int) -> int:
    """Sequences in the scene's alphabet with ``levels`` per actuator: levels**(ceil(k/hold)*nu)."""
    return int(levels) ** (blocks(scene) * scene.nu)


def default_levels(scene: Scene, cap: int = MAX_SEQUENCES) -> int:
    """The scene's declared ``alphabet_levels``; else the largest of 3, 2 levels whose alphabet fits in ``cap``."""
    if scene.spec.alphabet_levels is not None:
        return scene.spec.alphabet_levels
    for levels in (3, 2):
        if sequence_count(scene, levels) <= cap:
            return levels
    return 2


def check_enumerable(scene: Scene, levels: int) -> int:
    """The number of sequences the reference would enumerate, or :class:`AlphabetTooLarge` past the limit."""
    count = sequence_count(scene, levels)
    if count > MAX_ENUMERATED:
        k, nu, hold = scene.horizon, scene.nu, scene.spec.alphabet_hold
        need = next((h for h in range(hold, k + 1) if int(levels) ** (math.ceil(k / h) * nu) <= MAX_ENUMERATED),
                    None)
        fix = (f"declare a structured alphabet, e.g. <numeric name=\"empbench:alphabet_hold\" data=\"{need}\"/> "
               f"({int(levels) ** (math.ceil(k / need) * nu)} sequences)" if need is not None else
               f"no hold makes it small enough with {nu} actuators; lower empbench:alphabet_levels")
        raise AlphabetTooLarge(
            f"{scene.name}: the reference cannot bound this channel: {levels} levels over k={k} steps x nu={nu} "
            f"actuators (hold {hold}) give {count} action sequences per state, over the {MAX_ENUMERATED} it "
            f"enumerates; {fix}, or use fewer levels (reference preset 'coarse')")
    return count


def action_alphabet(scene: Scene, levels: int) -> np.ndarray:
    """The scene's alphabet with ``levels`` per actuator, each block's action held for ``alphabet_hold`` steps:
    (levels**(ceil(k/hold)*nu), k, nu). Refuses (AlphabetTooLarge) what cannot be enumerated."""
    if levels < 2:
        raise ValueError(f"levels must be >= 2, got {levels}")
    check_enumerable(scene, levels)
    per_dim = [np.linspace(lo, hi, levels) for lo, hi in zip(scene.spec.action_low, scene.spec.action_high)]
    steps = list(itertools.product(*per_dim))  # one control step: levels**nu choices
    n_blocks = blocks(scene)
    seqs = np.array(list(itertools.product(steps, repeat=n_blocks)), dtype=np.float64)  # (M, blocks, nu)
    seqs = seqs.reshape(-1, n_blocks, scene.nu)
    step_block = np.arange(scene.horizon) // scene.spec.alphabet_hold  # block of each step
    return seqs[:, step_block, :]
