# ruff: noqa: E402  (thread variables are set before numpy and torch are imported)
"""Probe: on any pixel scene, does the `rollout` preset lose to its codes or to its one-step model?

    python research/probes/perfect_head.py ENV [--seed 0] [--full] [--noises 1,0.25,4] [--set FIELD=VALUE ...]
        [--out RESULT.json]

Fits `latent --preset rollout` on ENV (1 thread), then scores against the reference on the scene's grid, in the
estimator's own units (its codes, its noise variance, its certified lower bound):

- ``model``: the preset's readout, its one-step model composed over the held alphabet (what `empbench run` scores);
- ``perfect``: the same readout over the *true* end codes: every held-alphabet sequence rolled out from every grid
  state in MuJoCo, the end states rendered and coded by the fitted encoder (a head with no error);
- with ``--full``, both over the scene's whole alphabet (no hold) too, where it is small enough;
- with ``--noises``, both at other readout noise variances (the head does not depend on it: one fit serves all);
- with ``--set``, rollout with preset fields overridden (``--set n_trajectories=6400``; values are Python literals).

If ``perfect`` is far above ``model``, the model is what fails; if ``perfect`` is low too, the codes (or the held
alphabet) are. Only public names of empbench and of the latent plugin's estimator are used.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import ast
import dataclasses
import json
import time

import numpy as np
import torch

from empbench.contract.estimator import FitContext
from empbench.contract.registry import get_plugins
from empbench.maths import alphabets
from empbench.maths.metrics import rank_correlation
from empbench.running.runner import reference_for
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene


class TrueEnds:
    """A 'head' whose predictions are the true end codes (n, M, d_z), for empbench_latent's alphabet readout."""

    def __init__(self, codes: torch.Tensor) -> None:
        self.codes = codes

    def __call__(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError("only predict_alphabet is used")

    def predict_alphabet(self, z: torch.Tensor, alphabet: torch.Tensor) -> torch.Tensor:
        return self.codes


def true_end_codes(est, scene, states: np.ndarray, alphabet: np.ndarray, chunk: int = 32) -> torch.Tensor:
    """(n, M, d_z) codes of the rendered end states of every sequence of ``alphabet`` (M, k*nu) from every state."""
    m = len(alphabet)
    seqs = alphabet.reshape(m, scene.horizon, scene.nu)
    out = []
    with PixelRenderer(scene) as renderer, torch.inference_mode():
        for s in range(0, len(states), chunk):
            part = states[s:s + chunk]
            finals = scene.rollout(np.repeat(part, m, 0), np.tile(seqs, (len(part), 1, 1)))
            z = est.model.encode(est.inputs(renderer.render(finals))).float()
            out.append(z.reshape(len(part), m, -1))
    return torch.cat(out)


def perfect_head(est, grid_codes: torch.Tensor, ends: torch.Tensor, alphabet: np.ndarray,
                 noise: float) -> tuple[np.ndarray, np.ndarray]:
    """The readout's certified (lower, upper) bounds over the true end codes ``ends`` (n, M, d_z) of ``alphabet``."""
    from empbench_latent.alphabet import alphabet_capacity

    scaled = est.model.scale_actions(torch.from_numpy(alphabet.astype(np.float32)))
    return alphabet_capacity(TrueEnds(ends), grid_codes, scaled, noise, tol=est.preset.alphabet_tol)


def bounds_scored(lower: np.ndarray, upper: np.ndarray, ref: np.ndarray, **extra: object) -> dict[str, object]:
    """The lower bound's score (what the estimator reports), and the Spearman of the upper bound and the midpoint."""
    return {**scored(lower, ref, **extra), "upper_spearman": round(rank_correlation(upper, ref), 4),
            "mid_spearman": round(rank_correlation(0.5 * (lower + upper), ref), 4)}


def scored(values: np.ndarray, ref: np.ndarray, **extra: object) -> dict[str, object]:
    return {"spearman": round(rank_correlation(values, ref), 4),
            "range": [round(float(values.min()), 4), round(float(values.max()), 4)], **extra}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("env")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--full", action="store_true", help="also read both out over the scene's whole alphabet")
    ap.add_argument("--noises", default="1", type=lambda t: [float(v) for v in t.split(",")],
                    help="readout noise variances to score, comma-separated (the preset's is 1)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override one of rollout's preset fields (repeatable)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    scene = load_scene(args.env)
    grid = scene.grid()
    t0 = time.perf_counter()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, states = land.value[ok], grid.points[ok]
    result: dict[str, object] = {"env": args.env, "seed": args.seed, "states": int(ok.sum()),
                                 "reference_seconds": round(time.perf_counter() - t0, 1),
                                 "reference_range": [float(ref.min()), float(ref.max())],
                                 "reference_mean_gap": float(np.mean(land.upper[ok] - land.lower[ok]))}
    overrides = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in args.set)}
    result["overrides"] = overrides
    info = get_plugins().estimator("latent")
    est = info.factory(info.scene_for(scene), preset="rollout", seed=args.seed, **overrides)
    t0 = time.perf_counter()
    est.fit(FitContext(scene=scene, seed=args.seed, progress=False, threads=1))
    result["fit_seconds"] = round(time.perf_counter() - t0, 1)
    est.model.eval()
    with PixelRenderer(scene) as renderer:
        frames = renderer.render(states)
    with torch.inference_mode():
        grid_codes = est.model.encode(est.inputs(frames)).float()
    ends: dict[str, torch.Tensor] = {}
    held = est.alphabet
    alphabets_ = {"held": held}
    if args.full:
        levels = est.preset.alphabet_levels or alphabets.default_levels(scene)
        alphabets_["full"] = alphabets.action_alphabet(scene, levels).reshape(-1, scene.action_dim)
    for noise in args.noises:
        for which, alphabet in alphabets_.items():
            key = f"noise {noise:g}, {which} alphabet ({len(alphabet)} sequences)"
            est.preset, est.alphabet = dataclasses.replace(est.preset, noise=noise), alphabet
            t0 = time.perf_counter()
            model = est.evaluate_states(states)
            per_s = round(len(states) / (time.perf_counter() - t0))
            lower, upper = est.alphabet_bounds(frames)
            result[f"model, {key}"] = bounds_scored(lower, upper, ref, states_per_s=per_s,
                                                    same_as_evaluate=bool(np.array_equal(lower, model)))
            if which not in ends:
                t0 = time.perf_counter()
                ends[which] = true_end_codes(est, scene, states, alphabet)
                result[f"true end codes, {which} alphabet, seconds"] = round(time.perf_counter() - t0, 1)
            result[f"perfect head, {key}"] = bounds_scored(*perfect_head(est, grid_codes, ends[which], alphabet,
                                                                         noise), ref)
            print(json.dumps(result), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
