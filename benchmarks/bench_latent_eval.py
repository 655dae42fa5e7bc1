"""Evaluation speed of the latent estimator: grid states/s, rendering excluded (evaluate() gets pixels).

    python benchmarks/bench_latent_eval.py [--preset P] [--scene pendulum] [--n 10000] [--observation pixels]

The network weights do not change the cost, so an unfitted estimator is timed. Target: >= 10,000 states/s for the
default preset on 2 cores. ``--preset`` defaults to the observation's default (``cpu-pca`` from pixels, ``cpu``
from the state).

With ``--fit`` it instead fits the preset (its fixed step budget, or ``--steps N``; ``--fit-seconds S`` adds an
optional wall-clock cap) and scores the landscape on the scene's grid against the Blahut-Arimoto reference
(``--against reference``, the default; cached on disk after the first call) or the ``analytic`` estimator
(exact linearised water-filling in normalised state coordinates, ``--against standin``): Spearman for both
channel spaces, and for the tunnel the mean estimate inside the narrow tunnel against open space.
``--threads N`` sets torch's thread count first (use 1 when another process shares the cores: oversubscribed
CPUs slowed a training step ~30x).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import empbench  # noqa: F401
from empbench.envs import PixelRenderer
from empbench.estimator import StateBatch
from empbench.scenes import load_scene
from empbench_latent.estimator import LatentEstimator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default=None, help="default: the observation's default preset")
    ap.add_argument("--scene", default="pendulum")
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--observation", default="pixels", choices=["pixels", "state"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fit", action="store_true", help="fit, then score against the reference")
    ap.add_argument("--steps", type=int, default=None, help="override the preset's step budget (with --fit)")
    ap.add_argument("--fit-seconds", type=float, default=None, help="optional wall-clock cap (implies --fit)")
    ap.add_argument("--against", default="reference", choices=["reference", "standin"])
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads first")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    scene = load_scene(args.scene)
    if args.fit or args.fit_seconds is not None:
        score(scene, args)
        return
    side = int(np.ceil(np.sqrt(args.n)))
    states = scene.grid((side, side)).points[:args.n] if scene.state_dim == 2 else scene.sample_reset(
        np.random.default_rng(0), args.n)
    est = LatentEstimator(scene, preset=args.preset, seed=0, observation=args.observation)
    if args.observation == "pixels":
        with PixelRenderer(scene) as r:
            t = time.perf_counter()
            px = r.render(states)
            render_s = time.perf_counter() - t
        batch = StateBatch.from_pixels(scene, px)
        print(f"rendering (excluded): {len(px) / render_s:.0f} states/s")
    else:
        batch = StateBatch.from_states(scene, states)
    est.evaluate(StateBatch.from_pixels(scene, px[:64]) if args.observation == "pixels"
                 else StateBatch.from_states(scene, states[:64]))  # warm-up
    best = np.inf
    for _ in range(args.repeats):
        t = time.perf_counter()
        v = est.evaluate(batch)
        best = min(best, time.perf_counter() - t)
    assert np.isfinite(v).all()
    rate = len(v) / best
    print(f"latent[{est.preset.name}] {args.observation} on {scene.name}: {len(v)} states in {best:.3f} s = "
          f"{rate:.0f} states/s on {torch.get_num_threads()} threads (target 10000: ratio {rate / 10_000:.2f})")


def score(scene, args) -> None:
    from scipy.stats import spearmanr

    from empbench.estimator import FitContext

    grid = scene.grid()
    pts = grid.points
    if args.against == "reference":
        from empbench_reference.compute import grid_reference

        ref = np.asarray(grid_reference(scene, grid, progress=False).value).ravel()
    else:
        from empbench_analytic import AnalyticEstimator

        ref = AnalyticEstimator(scene).evaluate(StateBatch.from_states(scene, pts))
    mask = grid.mask.ravel() & np.isfinite(ref)
    overrides = {"seconds": args.fit_seconds} if args.fit_seconds is not None else {}
    if args.steps is not None:
        overrides["steps"] = args.steps
    est = LatentEstimator(scene, preset=args.preset, seed=args.seed, observation=args.observation, **overrides)
    est.fit(FitContext(scene=scene, seed=args.seed, progress=True))
    print({k: round(v, 4) for k, v in est.report.items()})
    for space in ("latent", "output"):
        v = est.evaluate_states(pts, space=space)
        rho = spearmanr(v[mask], ref[mask])[0]
        line = f"space={space}: spearman vs {args.against} {rho:+.3f}, mean {v[mask].mean():.3f} nats"
        regions = scene.spec.regions
        if "narrow_tunnel" in regions:
            tunnel = regions["narrow_tunnel"].contains(pts) & mask
            open_ = (regions["open_top"].contains(pts) | regions["open_bottom"].contains(pts)) & mask
            line += f"; narrow tunnel {v[tunnel].mean():.3f} vs open {v[open_].mean():.3f} nats"
        print(line)


if __name__ == "__main__":
    main()
