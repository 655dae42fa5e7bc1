# ruff: noqa: E402  (thread variables are set before numpy and torch are imported)
"""Probe: the alphabet readout's variants on fits that already ran, without fitting again.

    python research/probes/readout_variants.py RUN [RUN ...] [--noises 0.5,1] [--mc 64] [--out RESULT.json]

Each RUN is a finished `empbench run latent ENV --preset rollout*` folder (its work/ holds the fitted checkpoint,
encoder included). For each, at each readout noise variance, the same head's predicted end codes over the held
alphabet are read out three ways and scored against the reference on the scene's grid (Spearman):

- ``lower``: the certified lower bound (what the estimator reports);
- ``upper``: the certified upper bound;
- ``mc``: a Monte Carlo estimate of I(q) at the Blahut-Arimoto input distribution (``--mc`` samples per input,
  common random numbers, clipped into the bracket), i.e. closer to the model channel's own capacity.

Only public names of empbench and of the latent plugin are used.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from empbench.contract.registry import get_plugins
from empbench.maths.channel import gaussian_mixture_capacity
from empbench.maths.metrics import rank_correlation
from empbench.running.runner import reference_for
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene


def end_codes(est, frames: np.ndarray) -> torch.Tensor:
    """(n, M, d_z) the head's predicted end codes of every held-alphabet sequence from every frame."""
    model = est.model
    alphabet = model.scale_actions(torch.from_numpy(est.alphabet.astype(np.float32)))
    with torch.inference_mode():
        z = model.encode(est.inputs(frames)).float()
        return model.alphabet_head.predict_alphabet(z, alphabet)


def load_run(run: Path) -> tuple[dict, object, np.ndarray, np.ndarray, object, np.ndarray]:
    """A finished run folder's (metrics, scene, reference values and states on the scene's grid, the estimator with
    its fitted checkpoint loaded, the states' rendered frames)."""
    meta = json.loads((run / "metrics.json").read_text())
    scene = load_scene(meta["env"])
    grid = scene.grid()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, states = land.value[ok], grid.points[ok]
    info = get_plugins().estimator("latent")
    est = info.factory(info.scene_for(scene), preset=meta["preset"], seed=meta["seed"])
    est.load_checkpoint(run / "work" / "latent_checkpoint.safetensors")
    with PixelRenderer(scene) as renderer:
        frames = renderer.render(states)
    return meta, scene, ref, states, est, frames


def readouts(means: np.ndarray, noise: float, mc: int, tol: float, chunk: int = 16) -> dict[str, np.ndarray]:
    lower, upper, value = (np.zeros(len(means)) for _ in range(3))
    for s in range(0, len(means), chunk):
        res = gaussian_mixture_capacity(means[s:s + chunk], math.sqrt(noise), tol=tol, mc_samples=mc)
        lower[s:s + chunk], upper[s:s + chunk], value[s:s + chunk] = res.lower, res.upper, res.value
    return {"lower": lower, "upper": upper, **({"mc": value} if mc else {})}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--noises", default="0.5,1", type=lambda t: [float(v) for v in t.split(",")])
    ap.add_argument("--mc", type=int, default=64, help="Monte Carlo samples per input (0: no estimate)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = []
    for run in args.runs:
        meta, _, ref, _, est, frames = load_run(run)
        means = end_codes(est, frames).double().numpy()
        row: dict[str, object] = {"run": run.name, "env": meta["env"], "seed": meta["seed"],
                                  "committed_spearman": meta["metrics"].get("spearman")}
        for noise in args.noises:
            t0 = time.perf_counter()
            out = readouts(means, noise, args.mc or None, est.preset.alphabet_tol)
            row[f"noise {noise:g}"] = {k: round(rank_correlation(v, ref), 4) for k, v in out.items()}
            row[f"noise {noise:g}"]["seconds"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(row), flush=True)
        results.append(row)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
