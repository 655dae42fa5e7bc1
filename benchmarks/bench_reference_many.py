"""The reference on many sequences per state: this code against the code before it (git revision BASELINE), in one run.

    .venv/bin/python benchmarks/bench_reference_many.py [--states 20] [--repeats 2] [--baseline REV] [--seed 0]

The scene is Gymnasium's Reacher-v5 drafted by `empbench scene draft` (2 actuators), with the alphabet of
issue 35: horizon 5, 2 levels per actuator and step, no hold, so 2^10 = 1,024 action sequences per state. The
states are ``--states`` draws from the drafted reset distribution (``--seed``), velocities included.

Both sides run the same ``reference_landscape`` (the same rollouts and merging). The baseline side swaps in the
Blahut-Arimoto bounds (``gaussian_mixture_capacity`` from ``empbench/maths/channel.py``) and the quadrature of I(q)
(``mixture_information`` from ``plugins/empbench_reference/compute.py``) as they were at ``--baseline``, read with
``git show``. It prints seconds per state for each side, every repeat (the machine's cores are shared), their
ratio, and checks that every state's baseline value lies inside this code's certified bracket.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

import empbench  # noqa: F401  (selects the GL backend)
from empbench.sim.draft import drafted_scene
from empbench_reference import compute

BASELINE = "71dadf6"  # main before the pivoting and the factored quadrature (2026-12-22)
ROOT = Path(__file__).resolve().parents[1]


def baseline_functions(rev: str):
    """(gaussian_mixture_capacity, mixture_information) as they were at ``rev``."""
    def show(path: str) -> str:
        return subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True,
                              text=True).stdout

    folder = Path(tempfile.mkdtemp(prefix="empbench-baseline-"))
    (folder / "channel_then.py").write_text(show("empbench/maths/channel.py"))
    spec = importlib.util.spec_from_file_location("channel_then", folder / "channel_then.py")
    channel_then = importlib.util.module_from_spec(spec)
    sys.modules["channel_then"] = channel_then  # its dataclasses look their module up
    spec.loader.exec_module(channel_then)
    # the old quadrature is one self-contained function of compute.py: take it alone, with the constants it reads
    source = show("plugins/empbench_reference/compute.py")
    tree = ast.parse(source)
    func = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "mixture_information")
    namespace = {"np": np, "QUADRATURE_NODES": compute.QUADRATURE_NODES, "SUPPORT_MASS": compute.SUPPORT_MASS}
    exec(compile(ast.Module([func], []), f"{rev}:compute.py", "exec"), namespace)
    return channel_then.gaussian_mixture_capacity, namespace["mixture_information"]


def timed(scene, states, levels):
    start = time.perf_counter()
    land = compute.reference_landscape(scene, states, levels=levels, progress=False)
    return land, (time.perf_counter() - start) / len(states)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scene = drafted_scene("gymnasium:Reacher-v5").with_channel(horizon=5, alphabet_levels=2, alphabet_hold=1)
    levels = 2
    m = 2 ** (scene.horizon * scene.nu)
    states = scene.sample_reset(np.random.default_rng(args.seed), args.states)
    old_capacity, old_information = baseline_functions(args.baseline)
    print(f"Reacher-v5 (drafted), k = {scene.horizon}, {levels} levels, {m} sequences per state, "
          f"{args.states} reset states (seed {args.seed}); baseline {args.baseline}")

    old_t, new_t = [], []
    for rep in range(args.repeats):
        with mock.patch.object(compute, "gaussian_mixture_capacity", old_capacity), \
                mock.patch.object(compute, "mixture_information", old_information):
            old, t_old = timed(scene, states, levels)
        new, t_new = timed(scene, states, levels)
        old_t.append(t_old)
        new_t.append(t_new)
        print(f"  repeat {rep}: baseline {t_old:.3f} s/state, this code {t_new:.3f} s/state, "
              f"ratio {t_old / t_new:.1f}x")

    inside = (old.value >= new.lower) & (old.value <= new.upper)
    print(f"ratio (median over repeats): {np.median(np.array(old_t) / np.array(new_t)):.1f}x; "
          f"this code's slowest repeat: {max(new_t):.3f} s/state")
    print(f"baseline value inside this code's certified bracket: {int(inside.sum())} of {len(states)} states")
    print(f"|value - baseline value|: max {np.max(np.abs(new.value - old.value)):.2e} nats; bracket width "
          f"mean {np.mean(new.upper - new.lower):.4f} nats (baseline {np.mean(old.upper - old.lower):.4f}); "
          f"upper lower than the baseline's by {np.min(old.upper - new.upper):.2e} to "
          f"{np.max(old.upper - new.upper):.2e}, lower by {np.min(old.lower - new.lower):.2e} to "
          f"{np.max(old.lower - new.lower):.2e}")
    return 0 if inside.all() else 1


if __name__ == "__main__":
    sys.exit(main())
