"""Evaluation speed of the latent estimator: grid states/s, rendering excluded (evaluate() gets pixels).

    python benchmarks/bench_latent_eval.py [--preset P] [--scene pendulum] [--n 10000] [--observation pixels]

By default an estimator fitted for one step on a few trajectories is timed: the network's cost does not depend on
its weights. The capacity kernel's does: where every eigen-channel is active it takes a closed form (a Cholesky
factor), else Jacobi rotations, and a one-step network's weak channels leave most inactive. ``--trained`` fits the
preset's whole budget first (``--seed``), so the channels are those a user evaluates. Printed beside the
figure, in the same run: the limit, a bare torch forward of the same network (input to A's raw output, no
water-filling) and, for a PCA encoder, the same network with the embedding folded into one matrix as evaluate()
runs it. Target (issue 17): >= 40,000 states/s on one thread (``--threads 1``) and >= 0.7x the bare forward.
evaluate() is timed twice in every trial: with the compiled kernels of ``empbench_latent.kernels`` (pooled sums, Gram
eigenvalues and water-filling; where ``empbench_latent.native`` is built) and with their numpy fallback.
``--preset`` defaults to the observation's default (``cpu-pca`` from pixels, ``cpu``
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
import contextlib
import time

import numpy as np
import torch

import empbench  # noqa: F401
from empbench.contract.estimator import FitContext, StateBatch
from empbench.maths import channel
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene
from empbench_latent import kernels
from empbench_latent.estimator import LatentEstimator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default=None, help="default: the observation's default preset")
    ap.add_argument("--scene", default="pendulum")
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--observation", default="pixels", choices=["pixels", "state"])
    ap.add_argument("--repeats", type=int, default=3, help="timings per figure (the best is kept)")
    ap.add_argument("--trials", type=int, default=2, help="independent measurements of every figure")
    ap.add_argument("--fit", action="store_true", help="fit, then score against the reference")
    ap.add_argument("--steps", type=int, default=None, help="override the preset's step budget (with --fit)")
    ap.add_argument("--fit-seconds", type=float, default=None, help="optional wall-clock cap (implies --fit)")
    ap.add_argument("--against", default="reference", choices=["reference", "standin"])
    ap.add_argument("--trained", action="store_true",
                    help="time a network fitted on the preset's whole budget (default: one step; see above)")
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
    if args.trained:
        est = LatentEstimator(scene, preset=args.preset, seed=args.seed, observation=args.observation)
    else:
        # one training step on a few trajectories: the network's cost does not depend on the weights, but a PCA
        # encoder must be fitted before the evaluation path can fold it into one matrix
        est = LatentEstimator(scene, preset=args.preset, seed=0, observation=args.observation, steps=1,
                              n_trajectories=min(40, LatentEstimator(scene, preset=args.preset,
                                                                     observation=args.observation).preset.n_trajectories))
    t = time.perf_counter()
    est.fit(FitContext(scene=scene, seed=args.seed if args.trained else 0, progress=False))
    if args.trained:
        print(f"fitted {est.preset.name} (seed {args.seed}, {est.preset.steps} steps) in "
              f"{time.perf_counter() - t:.0f} s")
    if args.observation == "pixels":
        with PixelRenderer(scene) as r:
            t = time.perf_counter()
            obs = r.render(states)
            render_s = time.perf_counter() - t
        batch = StateBatch.from_pixels(scene, obs)
        print(f"rendering (excluded): {len(obs) / render_s:.0f} states/s")
    else:
        obs = states
        batch = StateBatch.from_states(scene, states)
    model, chunk = est.model, est.preset.eval_chunk
    fused = est.fused_pca_map() if args.observation == "pixels" else None

    def bare_forward() -> None:
        """The network the model defines, input to A's raw output, nothing else (no water-filling)."""
        with torch.inference_mode():
            for s in range(0, len(obs), chunk):
                model.a_net(model.encode(model.prep(torch.from_numpy(np.ascontiguousarray(obs[s:s + chunk])))))

    def fused_forward() -> None:
        """The same network with the PCA embedding folded into one matrix, as evaluate() runs it."""
        with torch.inference_mode():
            for s in range(0, len(obs), chunk):
                model.a_net(fused(obs[s:s + chunk]))

    def best_rate(fn) -> float:
        fn()  # warm-up
        best = np.inf
        for _ in range(args.repeats):
            t = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t)
        return len(obs) / best

    def numpy_evaluate() -> None:
        with kernels.numpy_fallback():
            est.evaluate(batch)

    with kernels.numpy_fallback():
        fallback_values = est.evaluate(batch)
    gap = float(np.max(np.abs(est.evaluate(batch) - fallback_values)))
    print(f"latent[{est.preset.name}] {args.observation} on {scene.name}, {len(obs)} states, "
          f"{torch.get_num_threads()} torch thread(s), best of {args.repeats}, states/s; compiled kernels "
          f"{'on' if kernels.NATIVE else 'OFF (not built or EMPBENCH_NATIVE=0)'}, largest difference from the numpy "
          f"fallback {gap:.1e} nats:")
    for trial in range(args.trials):
        ev = best_rate(lambda: est.evaluate(batch))
        ev_np = best_rate(numpy_evaluate)
        bare = best_rate(bare_forward)
        line = (f"  [{trial + 1}] evaluate {ev:9.0f} (numpy fallback {ev_np:9.0f}, {ev / ev_np:.2f}x) | limit: bare "
                f"forward {bare:9.0f} (ratio {ev / bare:.2f}x; fallback {ev_np / bare:.2f}x)")
        if fused is not None:
            fz = best_rate(fused_forward)
            line += f" | fused forward {fz:9.0f} (ratio {ev / fz:.2f}x)"
        print(line + f" | target 40000: {ev / 40_000:.2f}x (fallback {ev_np / 40_000:.2f}x)")
    kernel_times(est, obs, fused, chunk, best_rate)


def kernel_times(est, obs, fused, chunk, best_rate) -> None:
    """The two kernels alone on this run's own data, compiled and numpy, in microseconds per state."""
    model, lines = est.model, []
    with torch.inference_mode():
        if fused is not None:
            pool = model.encoder.pool
            for name, ctx in (("compiled", contextlib.nullcontext), ("numpy", kernels.numpy_fallback)):
                with ctx():
                    rate = best_rate(lambda: [kernels.pooled_sums(obs[s:s + chunk], pool)
                                              for s in range(0, len(obs), chunk)])
                lines.append(f"pooled sums ({name}) {1e6 / rate:.2f}")
            A = model.transition(fused(obs[:chunk]))[0].numpy()
        else:
            A = model.channel(model.prep(torch.from_numpy(np.ascontiguousarray(obs[:chunk]))),
                              space=est.channel_space()).numpy()
    P, N = est.power(), est.preset.noise
    k = min(A.shape[1:])
    full = kernels.gaussian_capacity(A, P, N)
    sv2 = np.linalg.svd(A.astype(np.float64), compute_uv=False) ** 2  # sigma^2: the gains are sigma^2 / N
    alloc, _ = channel.waterfill(sv2 / N, P)
    all_active = float(np.mean((alloc > 0).sum(axis=-1) == k))
    for name, ctx, kw in (("compiled", contextlib.nullcontext, {}), ("compiled, Jacobi only", contextlib.nullcontext,
                                                                      {"shortcut": False}),
                          ("numpy", kernels.numpy_fallback, {})):
        with ctx():
            rate = best_rate(lambda: kernels.gaussian_capacity(A, P, N, **kw)) * len(A) / len(obs)
        lines.append(f"capacity ({name}) {1e6 / rate:.2f}")
    print(f"  kernels alone, us per state ({len(A)} channels A {A.shape[1]} x {A.shape[2]}, {k} x {k} Gram; "
          f"mean capacity {full.mean():.3f} nats; every eigen-channel active, the closed form, in {all_active:.0%} of "
          f"them): " + "; ".join(lines))


def score(scene, args) -> None:
    from scipy.stats import spearmanr

    from empbench.contract.estimator import FitContext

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
