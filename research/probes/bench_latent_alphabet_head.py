"""Research probe, run at 5a6c83d (2026-12-20): research/2026-12-20-tunnel-resolution.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_latent_alphabet_head.py``), with that commit's module paths.

A development probe: a transition head nonlinear in the actions, on a fitted latent run's frozen codes, read
out by Blahut-Arimoto over the reference's action alphabet in latent space.

    python research/probes/bench_latent_alphabet_head.py RUN [RUN ...] [--steps 6000] [--sigmas 1,2]

RUN is a finished ``empbench run latent ENV --preset P --seed S --out DIR`` folder of a pixel preset with a frozen
encoder (``cpu-pca``, ``learned*``). For each run the probe

1. loads the fitted estimator from ``RUN/work/`` and recollects its training data (same preset, same seed);
2. trains a head z_{t+k} = z_t + g(z_t, a) on the frozen codes (an MLP, 512-512 SiLU, batch 512, Adam with a cosine
   decay from 1e-3, on the first 90% of trajectories; the held-out error is printed), which can clip where the
   model's z' = A(z) b + c(z), linear in the actions, cannot;
3. predicts the code of every alphabet sequence from every grid state (the tunnel: 1,024 per state) and bounds the
   capacity of those codes + N(0, sigma^2 I) latent noise by Gaussian-mixture Blahut-Arimoto
   (:func:`empbench.maths.channel.gaussian_mixture_capacity`, its certified lower and upper bounds), for each
   ``--sigmas``; sigma = 1 is the preset's own unit latent noise;
4. prints Spearman and Somers' D on the pairs the reference resolves
(:func:`empbench.maths.metrics.resolved_concordance`,
   resolution ``--resolution``: the tunnel's largest 2 -> 3-level change, from bench_reference_resolution.py) for the
   run's own water-filling landscape, the head's bounds, and the same readout of the model's linear prediction.

It changes no estimator and writes nothing. It was the measurement behind the ``learned-alphabet`` preset, which
now builds this readout into the estimator (:mod:`empbench_latent.alphabet`: the head takes the actions scaled to
[-1, 1] rather than raw, and E(s) is the lower bound). The probe stays for what the preset does not print: other
noise levels and the model's own linear prediction under the same readout. About 6 minutes per tunnel run on one
core.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

import empbench  # noqa: F401  (chooses the GL backend before mujoco is imported)
from empbench.maths.alphabets import action_alphabet, default_levels
from empbench.maths.channel import gaussian_mixture_capacity
from empbench.maths.metrics import rank_correlation as spearman
from empbench.maths.metrics import resolved_concordance
from empbench.running.runner import reference_for
from empbench.sim.collect import collect
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene
from empbench_latent.estimator import CHECKPOINT, LatentEstimator


def probe(run: Path, steps: int, sigmas: list[float], resolution: float) -> None:
    ran = json.loads((run / "metrics.json").read_text())
    if ran.get("estimator") != "latent":
        raise SystemExit(f"{run}: a run of {ran.get('estimator')!r}, not of the pixel estimator 'latent'")
    scene = load_scene(ran["env"])
    grid = scene.grid()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, pts = land.value[ok], grid.points[ok]
    est = LatentEstimator(scene, preset=ran["preset"], seed=int(ran["seed"]))
    p = est.preset
    if p.reset_low is not None or p.reset_high is not None:
        raise SystemExit(f"{run}: preset {p.name!r} collects from its own reset box, which this probe does not redo")
    est.load_checkpoint(run / "work" / CHECKPOINT)
    est.model.eval()
    torch.manual_seed(int(ran["seed"]))
    start = time.perf_counter()
    water = est.evaluate_states(pts)
    data = collect(scene, p.n_trajectories, p.steps_per_trajectory, seed=int(ran["seed"]), pixels=True,
                   progress=False, process_noise=p.process_noise)
    with PixelRenderer(scene) as r:
        grid_frames = r.render(pts)
    with torch.no_grad():
        flat = data.frames.reshape(-1, *data.frames.shape[2:])
        codes = np.concatenate([est.model.codes(torch.from_numpy(flat[s: s + 2048]))[:, :p.d_z].numpy()
                                for s in range(0, len(flat), 2048)]).reshape(*data.frames.shape[:2], p.d_z)
        z_grid = est.model.codes(torch.from_numpy(grid_frames))[:, :p.d_z].numpy()
    k = scene.horizon
    starts = codes.shape[1] - k
    z_t, z_tk = codes[:, :starts].reshape(-1, p.d_z), codes[:, k:].reshape(-1, p.d_z)
    actions = np.stack([data.actions[:, s: s + k] for s in range(starts)], 1).reshape(len(z_t), -1)
    n_train = int(0.9 * data.n_trajectories) * starts
    scale = float(z_t.std())
    step_length = float(np.linalg.norm(z_tk - z_t, axis=1).mean())
    x = torch.from_numpy(np.c_[z_t / scale, actions]).float()
    y = torch.from_numpy((z_tk - z_t) / scale).float()
    head = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 512), torch.nn.SiLU(), torch.nn.Linear(512, 512),
                               torch.nn.SiLU(), torch.nn.Linear(512, p.d_z))
    opt = torch.optim.Adam(head.parameters(), lr=1e-3)
    rng = np.random.default_rng(int(ran["seed"]))
    for step in range(steps):
        for group in opt.param_groups:
            group["lr"] = 1e-3 * 0.5 * (1.0 + math.cos(math.pi * step / steps))
        idx = torch.from_numpy(rng.integers(0, n_train, 512))
        loss = (head(x[idx]) - y[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    alphabet = action_alphabet(scene, default_levels(scene)).reshape(-1, k * scene.nu).astype(np.float32)
    m = len(alphabet)
    with torch.no_grad():
        held = float((head(x[n_train:]) - y[n_train:]).pow(2).mean() / y[n_train:].var(0).mean())
        inputs = torch.from_numpy(np.c_[np.repeat(z_grid / scale, m, 0), np.tile(alphabet, (len(pts), 1))]).float()
        nonlinear = (np.repeat(z_grid, m, 0) + scale * head(inputs).numpy()).reshape(len(pts), m, p.d_z)
        A, c, _ = est.model.transition(torch.from_numpy(z_grid))
        b = est.model.encode_actions(torch.from_numpy(alphabet))
        linear = torch.einsum("nij,mj->nmi", A, b).numpy() + (c.numpy()[:, None, :] if c is not None else 0.0)
    print(f"{run.name}: {ran['env']}, preset {p.name}, seed {ran['seed']}; {len(pts)} states x {m} sequences; "
          f"latent std {scale:.3f}, mean {k}-step move {step_length:.3f}; head held-out error / variance {held:.4f}")

    def row(label: str, values: np.ndarray) -> str:
        return (f"{label} {spearman(values, ref):+.3f} (D {resolved_concordance(values, ref, resolution)[0]:+.3f})")

    print(f"  water-filling, the run's own channel: {row('Spearman', water)}")
    for sigma in sigmas:
        parts = []
        for label, means in (("head", nonlinear), ("linear A(z)b+c", linear)):
            res = gaussian_mixture_capacity(means.astype(np.float64), sigma, tol=1e-3, mc_samples=None)
            lo, hi = res.lower, res.upper
            parts.append(f"{label}: {row('lower', lo)}, {row('upper', hi)}")
        print(f"  Blahut-Arimoto, sigma {sigma:g}: " + "; ".join(parts), flush=True)
    print(f"  ({time.perf_counter() - start:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--sigmas", default="1,2", help="comma-separated latent noise std (1: the preset's own)")
    ap.add_argument("--resolution", type=float, default=0.0162,
                    help="reference differences below this are not pairs the reference resolves (nats)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    for run in a.runs:
        probe(run, a.steps, [float(s) for s in a.sigmas.split(",")], a.resolution)


if __name__ == "__main__":
    main()
