"""Research probe, run at 0061371, ef003f2 and 7f5a424: research/2026-12-14-pixel-latent-fixed-embedding.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_pixel_ceiling.py``), with that commit's module paths.

The best linear channel of the rendered frames themselves, scored against the reference (no learning).

    python research/probes/bench_pixel_ceiling.py [--env pendulum] [--sequences 48] [--seed 0]

For every grid state: roll out ``--sequences`` random action sequences (uniform in the action box) in MuJoCo,
render the final frames, and fit them by least squares as linear in the actions (per state). That fitted
pixel-space channel, water-filled with unit (or 0.01) pixel noise, is what a perfect latent model read out in
pixel space could reach; the same fit on the normalised final *states* is the analytic channel (a check). Prints
Spearman against the Blahut-Arimoto reference for each pooling (``--pools``, default 2 and 4) and Gaussian blur
(``--blurs``, default 0, 1, 2 px), the state at which each landscape (noise 1) peaks beside the reference's peak,
and its roughness (``empbench.maths.metrics.roughness``) beside the reference's.

``--alphabet`` measures instead what a channel *nonlinear* in the actions allows, on the reference's own action
alphabet: for every grid state it renders the end frames of every alphabet sequence (the tunnel: 1,024), pools and
blurs them as ``--pools``/``--blurs`` say, and bounds the capacity of frames + N(0, sigma^2 I) pixel noise over that
alphabet (Gaussian-mixture Blahut-Arimoto, :func:`empbench.maths.channel.gaussian_mixture_capacity`: its certified lower
and upper bounds), for each ``--sigmas``. It does the same for the per-state *linear* least-squares fit of those
frames on the actions, so the two rows separate the readout (water-filling or Blahut-Arimoto) from the linearity.
About a minute per pooling, blur and sigma on the tunnel.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.stats import spearmanr

import empbench  # noqa: F401
from empbench.maths.channel import gaussian_capacity, gaussian_mixture_capacity
from empbench.maths.metrics import roughness
from empbench.running.runner import reference_for
from empbench.sim.envs import PixelRenderer
from empbench.sim.scenes import load_scene


def fitted_channels(actions: np.ndarray, outcomes: np.ndarray) -> np.ndarray:
    """actions (M, m), outcomes (n, M, D) -> per-state least-squares channels (n, D, m)."""
    centred = actions - actions.mean(0)
    pinv = np.linalg.pinv(centred).astype(outcomes.dtype)          # (m, M): the same fit for every state
    return np.einsum("kM,nMd->ndk", pinv, outcomes - outcomes.mean(1, keepdims=True))


def capacity(J: np.ndarray, power: float, noise: float) -> np.ndarray:
    """Water-filling on the singular values of tall J, through the small Gram matrix."""
    s = np.sqrt(np.clip(np.linalg.eigvalsh(np.einsum("ndk,ndl->nkl", J, J)), 0, None))
    return gaussian_capacity(np.stack([np.diag(x) for x in s]), power, noise)


def alphabet_ceiling(a: argparse.Namespace, scene, pts: np.ndarray, ref: np.ndarray) -> None:
    """The --alphabet mode: Blahut-Arimoto on the rendered alphabet end frames, and on their linear fit."""
    from empbench.maths.alphabets import action_alphabet, default_levels

    alphabet = action_alphabet(scene, default_levels(scene))
    n, M = len(pts), len(alphabet)
    finals = scene.rollout(np.repeat(pts, M, 0), np.tile(alphabet, (n, 1, 1)))
    with PixelRenderer(scene) as r:
        px = r.render(finals)
    px = px.reshape(n, M, *px.shape[1:])
    H = px.shape[2]
    design = np.c_[alphabet.reshape(M, -1), np.ones(M)]
    print(f"{a.env}: {n} grid states x the reference's {M} alphabet sequences; Spearman of the capacity bounds of "
          "end frames + pixel noise sigma against the reference")
    for pool in (int(p) for p in a.pools.split(",")):
        f = px.reshape(n, M, H // pool, pool, H // pool, pool, -1).mean((3, 5), dtype=np.float32) / 255.0
        for blur in (float(b) for b in a.blurs.split(",")):
            g = (gaussian_filter(f, sigma=(0, 0, blur, blur, 0)) if blur else f).reshape(n, M, -1).astype(np.float64)
            coef = np.linalg.lstsq(design, g.transpose(1, 0, 2).reshape(M, -1), rcond=None)[0]
            linear = (design @ coef).reshape(M, n, -1).transpose(1, 0, 2)
            r2 = 1.0 - float(((g - linear) ** 2).sum() / ((g - g.mean(1, keepdims=True)) ** 2).sum())
            for sigma in (float(x) for x in a.sigmas.split(",")):
                row = []
                for label, frames in (("frames", g), ("linear fit", linear)):
                    res = gaussian_mixture_capacity(frames, sigma, tol=1e-4, mc_samples=None)  # chunks itself
                    row.append(f"{label}: lower {spearmanr(res.lower, ref)[0]:+.3f}, "
                               f"upper {spearmanr(res.upper, ref)[0]:+.3f}")
                print(f"  pool {pool}, blur {blur:g} px, sigma {sigma:g} (linear fit R^2 {r2:.3f}): " + "; ".join(row),
                      flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="pendulum")
    ap.add_argument("--sequences", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pools", default="2,4", help="comma-separated pooling factors (1 = full 64x64: ~3 GB, slow)")
    ap.add_argument("--blurs", default="0,1,2", help="comma-separated Gaussian blur std, in pooled pixels")
    ap.add_argument("--alphabet", action="store_true",
                    help="Blahut-Arimoto on the rendered end frames of the reference's alphabet (see above)")
    ap.add_argument("--sigmas", default="0.03,0.1,0.3", help="--alphabet: comma-separated pixel noise std")
    a = ap.parse_args()
    scene = load_scene(a.env)
    grid = scene.grid()
    _, land = reference_for(scene, grid)
    ref = land.value.ravel()
    ok = np.isfinite(ref)
    pts = grid.points[ok]
    if a.alphabet:
        alphabet_ceiling(a, scene, pts, ref[ok])
        return
    n, M, k, nu = len(pts), a.sequences, scene.horizon, scene.nu
    acts = np.random.default_rng(a.seed).uniform(scene.spec.action_low, scene.spec.action_high, size=(M, k, nu))
    finals = scene.rollout(np.repeat(pts, M, 0), np.tile(acts, (n, 1, 1)))
    with PixelRenderer(scene) as r:
        px = r.render(finals)  # uint8; converted per pooling below (a float copy at 64x64 is ~3 GB)
    px = px.reshape(n, M, *px.shape[1:])
    flat_acts = acts.reshape(M, -1)
    P = scene.spec.power
    full = ok.all()  # roughness needs the whole grid
    print(f"{a.env}: {n} grid states x {M} random sequences; Spearman against the reference "
          f"(reference peak at {np.round(pts[np.argmax(ref[ok])], 2).tolist()}"
          + (f", reference roughness {roughness(ref, grid.shape):.3f})" if full else ")"))
    J = fitted_channels(flat_acts, scene.scaled(finals).reshape(n, M, -1))
    rho = spearmanr(capacity(J, P, scene.spec.noise_variance), ref[ok])[0]
    print(f"  normalised state, fitted (check)      {rho:+.3f}")
    H = px.shape[2]
    for pool in (int(p) for p in a.pools.split(",")):
        f = px.reshape(n, M, H // pool, pool, H // pool, pool, -1).mean((3, 5), dtype=np.float32) / 255.0
        for blur in (float(b) for b in a.blurs.split(",")):
            g = gaussian_filter(f, sigma=(0, 0, blur, blur, 0)) if blur else f
            J = fitted_channels(flat_acts, g.reshape(n, M, -1))
            lands = [capacity(J, P, N) for N in (1e-2, 1.0)]
            s = [spearmanr(v, ref[ok])[0] for v in lands]
            peak = np.round(pts[np.argmax(lands[1])], 2).tolist()
            rough = f", roughness {roughness(lands[1], grid.shape):.3f}" if full else ""
            print(f"  pixels, pool {pool}, blur {blur:g} px: noise 0.01 {s[0]:+.3f}, noise 1 {s[1]:+.3f} "
                  f"(peak at {peak}{rough})")


if __name__ == "__main__":
    main()
