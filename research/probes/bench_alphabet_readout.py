"""Research probe, run at 70d07ee (2026-12-20, unchanged to 5ff9d6f): research/2026-12-20-alphabet-readout.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_alphabet_readout.py``), with that commit's module paths; its ``--set head_base=...`` rows
need that commit's preset fields.

Diagnostics of a finished ``readout="alphabet"`` run: other noise levels, a perfect head, a head refitted otherwise.

    python research/probes/bench_alphabet_readout.py RUN [RUN ...] [--noises 0.01,0.1,1,10] [--true-codes]
                                                [--set head_base='linear' ...]

RUN is a finished ``empbench run latent ENV --preset learned-alphabet --seed S --out DIR`` folder. For each run it
loads the fitted estimator from ``RUN/work/``, renders the scored grid, and prints the Spearman rank correlation
with the reference of

* the same model's water-filling on A(z) with its unit noise (what ``learned`` would report for this model);
* the alphabet readout's lower bound (what the run reports at noise 1) and upper bound, for each latent noise
  VARIANCE in ``--noises``;
* with ``--true-codes``, the same readout of the codes of the *true* end frames (every alphabet sequence rolled out
  in MuJoCo from every grid state, rendered and encoded): what the readout would give with a perfect head on this
  encoder, and so whether a shortfall is the head's or the codes';
* with ``--set FIELD=VALUE`` (preset fields of the head: ``head_base``, ``head_hidden``, ``head_steps``, ...), the
  readout of a head refitted with those settings on the run's own frozen model (the data recollected with the run's
  seed; the seed's networks are copied from the run and not trained again).

It changes no estimator and writes nothing. Choosing the noise by this table would be fitting to the reference;
it is here to say why the readout ranks as it does, not to pick a setting.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import empbench  # noqa: F401  (chooses the GL backend before mujoco is imported)
from empbench.contract.estimator import FitContext
from empbench.maths.channel import gaussian_mixture_capacity
from empbench.maths.metrics import rank_correlation
from empbench.running.runner import reference_for
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene
from empbench_latent.estimator import CHECKPOINT, LatentEstimator
from empbench_latent.evaluation import channel_capacity


def true_codes(est: LatentEstimator, scene: Any, pts: np.ndarray, chunk: int = 64) -> np.ndarray:
    """(n, M, d_z) codes of the rendered true end states of every alphabet sequence from every state."""
    assert est.alphabet is not None
    m = len(est.alphabet)
    seqs = est.alphabet.reshape(m, scene.horizon, scene.nu)
    out = []
    with PixelRenderer(scene) as r, torch.inference_mode():
        for s in range(0, len(pts), chunk):
            part = pts[s:s + chunk]
            finals = scene.rollout(np.repeat(part, m, 0), np.tile(seqs, (len(part), 1, 1)))
            z = est.model.encode(est.model.prep(torch.from_numpy(r.render(finals))))
            out.append(z.double().numpy().reshape(len(part), m, -1))
    return np.concatenate(out)


def refitted(est: LatentEstimator, scene: Any, seed: int, overrides: dict[str, Any]) -> LatentEstimator:
    """A new estimator with the head settings ``overrides``, the run's seed networks copied in, its head fitted."""
    new = LatentEstimator(scene, preset=est.preset.name, seed=seed, **overrides)
    own = {k: v for k, v in est.model.state_dict().items() if not k.startswith("alphabet_head.")}
    missing, unexpected = new.model.load_state_dict(own, strict=False)
    if unexpected or any(not k.startswith("alphabet_head.") for k in missing):
        raise SystemExit(f"the overrides {overrides} change more than the head: {unexpected or missing}")
    new.fit(FitContext(scene=scene, seed=seed, progress=False))  # the seed's steps are done: only the head trains
    return new


def diagnose(run: Path, noises: list[float], with_true: bool, overrides: dict[str, Any]) -> None:
    ran = json.loads((run / "metrics.json").read_text())
    scene = load_scene(ran["env"])
    grid = scene.grid()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, pts = land.value[ok], grid.points[ok]
    with PixelRenderer(scene) as r:
        frames = r.render(pts)
    start = time.perf_counter()
    est = LatentEstimator(scene, preset=ran["preset"], seed=int(ran["seed"]))
    if est.preset.readout != "alphabet":
        raise SystemExit(f"{run}: preset {est.preset.name!r} has no alphabet readout")
    est.load_checkpoint(run / "work" / CHECKPOINT)
    est.model.eval()
    if overrides:
        est = refitted(est, scene, int(ran["seed"]), overrides)
        rep = est.report
        print(f"{run.name}: head refitted with {overrides}: held-out relative error "
              f"{rep['alphabet_head_heldout_rel_mse']:.4f}, {rep['alphabet_head_seconds']:.0f} s")
    with torch.inference_mode():
        A = est.model.transition(est.model.encode(est.model.prep(torch.from_numpy(frames))))[0]
    water = channel_capacity(A, est.power(), 1.0)
    print(f"{run.name}: {ran['env']}, seed {ran['seed']}, {len(pts)} states; water-filling of the same model "
          f"{rank_correlation(water, ref):+.3f}")
    true_means = true_codes(est, scene, pts) if with_true else None
    for noise in noises:
        est.preset = dataclasses.replace(est.preset, noise=noise)
        lower, upper = est.alphabet_bounds(frames)
        line = (f"  noise variance {noise:g}: head lower {rank_correlation(lower, ref):+.3f} "
                f"(range {lower.min():.3f}-{lower.max():.3f} nats), upper {rank_correlation(upper, ref):+.3f}")
        if true_means is not None:
            res = gaussian_mixture_capacity(true_means, float(np.sqrt(noise)), tol=est.preset.alphabet_tol,
                                            mc_samples=None)
            line += (f"; true end frames' codes lower {rank_correlation(res.lower, ref):+.3f}, "
                     f"upper {rank_correlation(res.upper, ref):+.3f}")
        print(line, flush=True)
    print(f"  ({time.perf_counter() - start:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--noises", default="0.01,0.1,1,10", help="comma-separated latent noise variances")
    ap.add_argument("--true-codes", action="store_true", help="also read out the codes of the true end frames")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="refit the head with these preset fields (Python literals)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    overrides = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in a.set)}
    for run in a.runs:
        diagnose(run, [float(s) for s in a.noises.split(",")], a.true_codes, overrides)


if __name__ == "__main__":
    main()
