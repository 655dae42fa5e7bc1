# ruff: noqa: E402, E501, E701, E702, F841  (a research probe kept as it ran; thread variables set before torch)
"""Probe: a ONE-STEP latent dynamics model f(z_t, a_t) -> z_{t+1}, composed over the horizon, on the frozen codes of a
fitted `learned` run, read out over the scene's action alphabet by Gaussian-mixture Blahut-Arimoto (noise variance 1).

    python onestep.py prep RUN --cache CACHE.npz [--true-codes]
    python onestep.py train CACHE.npz --hidden 512 --steps 18000 --loss all|last --out RESULT.json [--time-per-state]

`prep` reuses benchmarks/bench_alphabet_readout.py's paths: it loads the run's estimator from RUN/work/, recollects the
run's data with the run's seed (the preset's n_trajectories, steps_per_trajectory, process noise, reset box), codes
every frame with the frozen encoder (LatentEstimator._data_codes: (n, T+1, d_z)), renders and codes the scored grid,
takes the reference, and with --true-codes rolls every alphabet sequence out from every grid state in MuJoCo, renders
and codes the end frames (a perfect head). All of it goes to CACHE so variants do not recollect.

`train` fits f(z, a) = z + s * g([z / s, a]) (g an MLP hidden-hidden with SiLU, empbench.nn.mlp; a ONE step's action
scaled to [-1, 1]; s the codes' std, as the alphabet head) with Adam, cosine decay from 1e-3, batch 512 windows of k
steps drawn from the first 90% of trajectories; the loss is the squared error (in units of s) of the composed
prediction at every step of the window (`all`) or at its last step only (`last`). It then composes f over the
alphabet's prefix tree from every grid code, and bounds the capacity with gaussian_mixture_capacity(means, 1.0,
tol=1e-3, mc_samples=None), unmerged (16 states per solve, as empbench_latent.alphabet.alphabet_capacity does) and
merged (end codes snapped to a lattice of 0.05 sigma, as plugins/empbench_reference/compute.py's MERGE_FRACTION does,
distinct cells kept once, one state per solve).

Ran at commit 5ff9d6f (module paths before the layout change: empbench.channel is now empbench.maths.channel, and
so on); the `rollout` preset (plugins/empbench_latent, head="one-step") is this probe's "last" variant built into the
estimator. Results: research/2026-12-22-one-pixel-estimator.md.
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

import empbench  # noqa: F401  (chooses the GL backend before mujoco is imported)
from empbench.alphabets import action_alphabet, default_levels
from empbench.channel import gaussian_mixture_capacity
from empbench.metrics import rank_correlation
from empbench.nn import mlp

SIGMA = 1.0  # sqrt of the preset's latent noise variance 1
TOL = 1e-3
MERGE_FRACTION = 0.05


# ------------------------------------------------------------------------------------------------- prep
def prep(run: Path, cache: Path, with_true: bool) -> None:
    from empbench.collect import collect
    from empbench.envs import PixelRenderer
    from empbench.runner import reference_for
    from empbench.scenes import load_scene
    from empbench_latent.estimator import CHECKPOINT, LatentEstimator

    torch.set_num_threads(1)
    ran = json.loads((run / "metrics.json").read_text())
    scene = load_scene(ran["env"])
    seed = int(ran["seed"])
    grid = scene.grid()
    t0 = time.perf_counter()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, pts = land.value[ok], grid.points[ok]
    print(f"reference: {ok.sum()} states ({time.perf_counter() - t0:.0f} s)", flush=True)
    est = LatentEstimator(scene, preset=ran["preset"], seed=seed)
    est.load_checkpoint(run / "work" / CHECKPOINT)
    est.model.eval()
    p = est.preset
    t0 = time.perf_counter()
    data = collect(scene, p.n_trajectories, p.steps_per_trajectory, seed=seed, pixels=True, progress=False,
                   process_noise=p.process_noise, reset=est._reset_box(), render_workers=1)
    print(f"collected {data.n_trajectories} trajectories ({time.perf_counter() - t0:.0f} s)", flush=True)
    t0 = time.perf_counter()
    z = est._data_codes(data)  # (n, T+1, d_z) float32
    print(f"coded {z.shape} ({time.perf_counter() - t0:.0f} s)", flush=True)
    n_hold = max(1, int(round(p.heldout_fraction * data.n_trajectories)))
    with PixelRenderer(scene) as r:
        frames = r.render(pts)
    with torch.inference_mode():
        zg = est.model.encode(est.model.prep(torch.from_numpy(frames))).double().numpy()
    levels = p.alphabet_levels or default_levels(scene)
    alphabet = action_alphabet(scene, levels)  # (M, k, nu)
    out = dict(codes=z, actions=data.actions.astype(np.float32), n_train=np.array(data.n_trajectories - n_hold),
               grid_codes=zg, ref=ref, points=pts, alphabet=alphabet, action_low=scene.spec.action_low,
               action_high=scene.spec.action_high, env=np.array(ran["env"]), seed=np.array(seed),
               run=np.array(str(run)), levels=np.array(levels))
    del data
    if with_true:
        import sys

        sys.path.insert(0, "/work/probe/benchmarks")
        from bench_alphabet_readout import true_codes

        t0 = time.perf_counter()
        est.alphabet = alphabet.reshape(len(alphabet), -1)
        out["true_codes"] = true_codes(est, scene, pts).astype(np.float32)
        print(f"true end codes {out['true_codes'].shape} ({time.perf_counter() - t0:.0f} s)", flush=True)
    np.savez(cache, **out)
    print(f"wrote {cache}")


def prep_pca(env: str, seed: int, cache: Path, with_true: bool) -> None:
    """prep() for the FIXED PCA embedding of the ``cpu-pca`` preset (no run needed): the preset's collection
    (n_trajectories, steps, seed, process noise, reset box), the embedding fitted exactly as
    LatentEstimator.fit does (est._fit_pca on data.windows(k, slice(0, n_train)): up to 4096 evenly spaced window
    start frames), then the same cache as prep(): codes of every frame, grid codes, optional true end-frame codes."""
    from empbench.collect import collect
    from empbench.envs import PixelRenderer
    from empbench.runner import reference_for
    from empbench.scenes import load_scene
    from empbench_latent.estimator import LatentEstimator

    torch.set_num_threads(1)
    scene = load_scene(env)
    grid = scene.grid()
    t0 = time.perf_counter()
    _, land = reference_for(scene, grid)
    ok = grid.mask.ravel() & np.isfinite(land.value)
    ref, pts = land.value[ok], grid.points[ok]
    print(f"reference: {ok.sum()} states ({time.perf_counter() - t0:.0f} s)", flush=True)
    est = LatentEstimator(scene, preset="cpu-pca", seed=seed)
    p = est.preset
    assert p.encoder == "pca" and p.pool == 4 and p.blur == 1.0 and p.d_z == 64, p
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    data = collect(scene, p.n_trajectories, p.steps_per_trajectory, seed=seed, pixels=True, progress=False,
                   process_noise=p.process_noise, reset=est._reset_box(), render_workers=1)
    print(f"collected {data.n_trajectories} trajectories ({time.perf_counter() - t0:.0f} s)", flush=True)
    n_hold = max(1, int(round(p.heldout_fraction * data.n_trajectories)))
    n_train = data.n_trajectories - n_hold
    t0 = time.perf_counter()
    kept = est._fit_pca(data.windows(scene.horizon, slice(0, n_train)))
    pca_s = time.perf_counter() - t0
    print(f"PCA fitted: variance kept {kept:.4f}, scale {float(est.model.encoder.scale):.4f} ({pca_s:.1f} s)",
          flush=True)
    est.model.eval()
    t0 = time.perf_counter()
    z = est._data_codes(data)  # (n, T+1, d_z) float32
    print(f"coded {z.shape} ({time.perf_counter() - t0:.0f} s); per-dim std mean over all frames "
          f"{float(z.reshape(-1, z.shape[-1]).std(0).mean()):.4f}", flush=True)
    with PixelRenderer(scene) as r:
        frames = r.render(pts)
    with torch.inference_mode():
        zg = est.model.encode(est.model.prep(torch.from_numpy(frames))).double().numpy()
    levels = p.alphabet_levels or default_levels(scene)
    alphabet = action_alphabet(scene, levels)  # (M, k, nu)
    out = dict(codes=z, actions=data.actions.astype(np.float32), n_train=np.array(n_train),
               grid_codes=zg, ref=ref, points=pts, alphabet=alphabet, action_low=scene.spec.action_low,
               action_high=scene.spec.action_high, env=np.array(env), seed=np.array(seed),
               run=np.array("cpu-pca embedding fitted in prep_pca"), levels=np.array(levels),
               pca_kept=np.array(kept), pca_seconds=np.array(pca_s))
    del data
    if with_true:
        import sys

        sys.path.insert(0, "/work/probe/benchmarks")
        from bench_alphabet_readout import true_codes

        t0 = time.perf_counter()
        est.alphabet = alphabet.reshape(len(alphabet), -1)
        out["true_codes"] = true_codes(est, scene, pts).astype(np.float32)
        print(f"true end codes {out['true_codes'].shape} ({time.perf_counter() - t0:.0f} s)", flush=True)
    np.savez(cache, **out)
    print(f"wrote {cache}")


# ------------------------------------------------------------------------------------------------ model
class OneStep(torch.nn.Module):
    """f(z, a) = z + s * g([z / s, a]) for one control step's scaled action a (B, nu)."""

    def __init__(self, d_z: int, nu: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp([d_z + nu, *hidden, d_z], act="silu")
        self.register_buffer("scale", torch.tensor(1.0))

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return z + self.scale * self.net(torch.cat([z / self.scale, a], dim=-1))

    def unroll(self, z0: torch.Tensor, acts: torch.Tensor) -> torch.Tensor:
        """z0 (B, d), acts (B, k, nu) -> (B, k, d): z_{t+1..t+k}."""
        out, z = [], z0
        for j in range(acts.shape[1]):
            z = self(z, acts[:, j])
            out.append(z)
        return torch.stack(out, 1)


def windows(z: np.ndarray, a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """codes (n, T+1, d), actions (n, T, nu) -> (N, k+1, d) code windows and (N, k, nu) action windows."""
    n, T = a.shape[:2]
    zs = np.stack([z[:, t:t + k + 1] for t in range(T - k + 1)], 1)  # (n, W, k+1, d)
    as_ = np.stack([a[:, t:t + k] for t in range(T - k + 1)], 1)
    return zs.reshape(-1, k + 1, z.shape[-1]), as_.reshape(-1, k, a.shape[-1])


def scale_actions(a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return ((a - (lo + hi) / 2) / ((hi - lo) / 2)).astype(np.float32)


@torch.no_grad()
def heldout(f: OneStep, zw: torch.Tensor, aw: torch.Tensor) -> dict[str, float]:
    f.eval()
    preds = torch.cat([f.unroll(zw[s:s + 4096, 0], aw[s:s + 4096]) for s in range(0, len(zw), 4096)])
    out = {}
    for j in range(zw.shape[1] - 1):
        move = zw[:, j + 1] - zw[:, 0]
        err = (preds[:, j] - zw[:, j + 1]).pow(2).mean()
        out[f"rel_err_step{j + 1}"] = float(err / move.var(0).mean())
    k = zw.shape[1] - 1
    out["rel_err_k"] = out[f"rel_err_step{k}"]
    # one-step error from true codes at every step (teacher-forced), relative to the one-step change's variance
    z_in, z_out = zw[:, :-1].reshape(-1, zw.shape[-1]), zw[:, 1:].reshape(-1, zw.shape[-1])
    a_in = aw.reshape(-1, aw.shape[-1])
    one = torch.cat([f(z_in[s:s + 8192], a_in[s:s + 8192]) for s in range(0, len(z_in), 8192)])
    out["rel_err_1step_teacher"] = float((one - z_out).pow(2).mean() / (z_out - z_in).var(0).mean())
    return out


# ---------------------------------------------------------------------------------------------- readout
@torch.no_grad()
def compose(f: OneStep, z: np.ndarray, alphabet_scaled: np.ndarray) -> np.ndarray:
    """Grid codes (n, d), scaled alphabet (M, k, nu) -> (n, M, d) float64 end codes, composing f over the prefix tree
    (each distinct prefix is evaluated once)."""
    M, k, nu = alphabet_scaled.shape
    n, d = z.shape
    cur = torch.from_numpy(z).float()[:, None]  # (n, P=1, d): the codes of the current prefixes
    parent_keys = np.zeros((M, 0))
    inverse = np.zeros(M, dtype=np.int64)  # each sequence's prefix index at the current depth
    for t in range(k):
        keys = alphabet_scaled[:, :t + 1].reshape(M, -1)
        uniq, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inv = inv.ravel()
        par = inverse[first]  # the parent prefix of each new prefix
        act = torch.from_numpy(alphabet_scaled[first, t]).float()  # (P', nu)
        zin = cur[:, torch.from_numpy(par)]  # (n, P', d)
        P = len(first)
        nxt = f(zin.reshape(-1, d), act.repeat(n, 1))
        cur, inverse = nxt.reshape(n, P, d), inv
    return cur[:, torch.from_numpy(inverse)].double().numpy()


def bounds_batched(means: np.ndarray, per_solve: int = 16) -> tuple[np.ndarray, np.ndarray, float]:
    lo, up = np.empty(len(means)), np.empty(len(means))
    t0 = time.perf_counter()
    for s in range(0, len(means), per_solve):
        r = gaussian_mixture_capacity(means[s:s + per_solve], SIGMA, tol=TOL, mc_samples=None)
        lo[s:s + per_solve], up[s:s + per_solve] = r.lower, r.upper
    return lo, up, time.perf_counter() - t0


def distinct(means_i: np.ndarray, cell: float | None = None) -> np.ndarray:
    """The first mean of each occupied lattice cell (side ``cell``, default MERGE_FRACTION * sigma per coordinate)."""
    keys = np.round(means_i / (SIGMA * MERGE_FRACTION if cell is None else cell))
    idx = np.sort(np.unique(keys, axis=0, return_index=True)[1])
    return means_i[idx]


def bounds_merged(means: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    lo, up, counts, iters = np.empty(len(means)), np.empty(len(means)), np.empty(len(means), int), np.empty(len(means), int)
    t0 = time.perf_counter()
    for i in range(len(means)):
        m = distinct(means[i])
        r = gaussian_mixture_capacity(m[None], SIGMA, tol=TOL, mc_samples=None)
        lo[i], up[i], counts[i], iters[i] = r.lower[0], r.upper[0], len(m), r.iterations
    return lo, up, time.perf_counter() - t0, counts, iters


def bounds_merged_batched(means: np.ndarray, per_solve: int = 16,
                          cell: float | None = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Merged as bounds_merged, then 16 states per solve, each chunk padded to its widest state with copies of each
    state's first distinct mean (copies of an input change no bound: plugins/empbench_reference/compute.py does so)."""
    lo, up, counts = np.empty(len(means)), np.empty(len(means)), np.empty(len(means), int)
    t0 = time.perf_counter()
    for s in range(0, len(means), per_solve):
        parts = [distinct(m, cell) for m in means[s:s + per_solve]]
        counts[s:s + len(parts)] = [len(m) for m in parts]
        width = max(len(m) for m in parts)
        padded = np.stack([np.concatenate([m, np.repeat(m[:1], width - len(m), 0)]) for m in parts])
        r = gaussian_mixture_capacity(padded, SIGMA, tol=TOL, mc_samples=None)
        lo[s:s + per_solve], up[s:s + per_solve] = r.lower, r.upper
    return lo, up, time.perf_counter() - t0, counts


def bounds_per_state(means: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    lo, up, iters = np.empty(len(means)), np.empty(len(means)), np.empty(len(means), int)
    t0 = time.perf_counter()
    for i in range(len(means)):
        r = gaussian_mixture_capacity(means[i:i + 1], SIGMA, tol=TOL, mc_samples=None)
        lo[i], up[i], iters[i] = r.lower[0], r.upper[0], r.iterations
    return lo, up, time.perf_counter() - t0, iters


def readout(means: np.ndarray, ref: np.ndarray, per_state_unmerged: bool) -> dict[str, float]:
    n = len(means)
    out: dict[str, float] = {"states": n, "sequences": means.shape[1]}
    lo, up, secs = bounds_batched(means)
    out.update(spearman_lower=rank_correlation(lo, ref), spearman_upper=rank_correlation(up, ref),
               eval_seconds=secs, states_per_s=n / secs, lower_range=[float(lo.min()), float(lo.max())])
    if per_state_unmerged:
        lo1, up1, secs1, it1 = bounds_per_state(means)
        out.update(per_state_unmerged_states_per_s=n / secs1, per_state_unmerged_median_iters=float(np.median(it1)),
                   per_state_unmerged_spearman_lower=rank_correlation(lo1, ref))
    lom, upm, secm, counts, iters = bounds_merged(means)
    out.update(merged_spearman_lower=rank_correlation(lom, ref), merged_spearman_upper=rank_correlation(upm, ref),
               merged_eval_seconds=secm, merged_states_per_s=n / secm,
               merged_median_distinct=float(np.median(counts)), merged_min_distinct=int(counts.min()),
               merged_max_distinct=int(counts.max()), merged_median_iters=float(np.median(iters)),
               merged_max_abs_change_lower=float(np.abs(lom - lo).max()),
               merged_max_abs_change_upper=float(np.abs(upm - up).max()))
    lob, upb, secb, _ = bounds_merged_batched(means)
    out.update(merged16_spearman_lower=rank_correlation(lob, ref), merged16_spearman_upper=rank_correlation(upb, ref),
               merged16_eval_seconds=secb, merged16_states_per_s=n / secb)
    # a finer lattice: cell MERGE_FRACTION * sigma / sqrt(d), so no mean moves by more than MERGE_FRACTION/2 sigma in
    # Euclidean distance (the 0.05-sigma-per-coordinate cell of the reference allows up to 0.025 sqrt(d) sigma)
    cell = SIGMA * MERGE_FRACTION / math.sqrt(means.shape[-1])
    lof, upf, secf, cf = bounds_merged_batched(means, cell=cell)
    out.update(fine_spearman_lower=rank_correlation(lof, ref), fine_spearman_upper=rank_correlation(upf, ref),
               fine_eval_seconds=secf, fine_states_per_s=n / secf, fine_median_distinct=float(np.median(cf)),
               fine_max_abs_change_lower=float(np.abs(lof - lo).max()))
    return out


# ------------------------------------------------------------------------------------------------ train
def train(cache: Path, hidden: tuple[int, ...], steps: int, loss_kind: str, out: Path, per_state_unmerged: bool,
          seed: int, batch: int, lr: float, save: Path | None, threads: int = 1) -> None:
    torch.set_num_threads(threads)
    c = np.load(cache, allow_pickle=False)
    z, a = c["codes"], c["actions"]
    lo_a, hi_a = c["action_low"], c["action_high"]
    alphabet = c["alphabet"]
    k = alphabet.shape[1]
    n_train = int(c["n_train"])
    a = scale_actions(a, lo_a, hi_a)
    zw_tr, aw_tr = windows(z[:n_train], a[:n_train], k)
    zw_ho, aw_ho = windows(z[n_train:], a[n_train:], k)
    zw_tr, aw_tr = torch.from_numpy(zw_tr), torch.from_numpy(aw_tr)
    zw_ho, aw_ho = torch.from_numpy(zw_ho), torch.from_numpy(aw_ho)
    torch.manual_seed(seed)
    f = OneStep(z.shape[-1], a.shape[-1], hidden)
    f.scale.fill_(float(zw_tr[:, 0].std()))
    opt = torch.optim.Adam(f.net.parameters(), lr=lr)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
    print(f"{c['env']} seed {int(c['seed'])}: {len(zw_tr)} train / {len(zw_ho)} held-out windows, k={k}, "
          f"hidden={hidden}, steps={steps}, loss={loss_kind}, scale={float(f.scale):.3f}", flush=True)
    t0 = time.perf_counter()
    f.train()
    losses = []
    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * step / steps))
        idx = torch.from_numpy(rng.integers(0, len(zw_tr), batch))
        zb, ab = zw_tr[idx], aw_tr[idx]
        pred = f.unroll(zb[:, 0], ab)
        err = ((pred - zb[:, 1:]) / f.scale).pow(2)
        loss = err.mean() if loss_kind == "all" else err[:, -1].mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if not math.isfinite(losses[-1]):
            raise FloatingPointError(f"loss {losses[-1]} at step {step + 1}")
        if (step + 1) % 2000 == 0 or step + 1 == steps:
            print(f"  step {step + 1}: loss {np.mean(losses[-200:]):.5f} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
    train_s = time.perf_counter() - t0
    f.eval()
    res: dict = {"env": str(c["env"]), "seed": int(c["seed"]), "hidden": list(hidden), "steps": steps,
                 "loss": loss_kind, "batch": batch, "lr": lr, "init_seed": seed, "train_seconds": train_s,
                 "final_loss": float(np.mean(losses[-200:])), "cache": str(cache), "torch_threads": torch.get_num_threads()}
    res.update(heldout(f, zw_ho, aw_ho))
    print(f"  held-out: k-step rel err {res['rel_err_k']:.5f}, per step "
          f"{[round(res[f'rel_err_step{j + 1}'], 5) for j in range(k)]}, 1-step teacher-forced "
          f"{res['rel_err_1step_teacher']:.5f}; train {train_s:.0f} s", flush=True)
    if save is not None:
        torch.save(f.state_dict(), save)
    t1 = time.perf_counter()
    ascaled = scale_actions(alphabet, lo_a, hi_a)
    means = compose(f, c["grid_codes"], ascaled)
    res["compose_seconds"] = time.perf_counter() - t1
    ref = c["ref"]
    res.update(readout(means, ref, per_state_unmerged))
    print(f"  one-step composed: lower {res['spearman_lower']:+.3f} upper {res['spearman_upper']:+.3f} "
          f"({res['states_per_s']:.2f} states/s); merged: lower {res['merged_spearman_lower']:+.3f} upper "
          f"{res['merged_spearman_upper']:+.3f} ({res['merged_states_per_s']:.2f} states/s, median "
          f"{res['merged_median_distinct']:.0f} distinct of {means.shape[1]})", flush=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")


def readout_saved(cache: Path, model: Path, hidden: tuple[int, ...], out: Path, per_state_unmerged: bool) -> None:
    torch.set_num_threads(1)
    c = np.load(cache, allow_pickle=False)
    f = OneStep(c["codes"].shape[-1], c["actions"].shape[-1], hidden)
    f.load_state_dict(torch.load(model))
    f.eval()
    old = json.loads(out.read_text()) if out.exists() else {}
    t1 = time.perf_counter()
    means = compose(f, c["grid_codes"], scale_actions(c["alphabet"], c["action_low"], c["action_high"]))
    old["compose_seconds"] = time.perf_counter() - t1
    old.update(readout(means, c["ref"], per_state_unmerged))
    out.write_text(json.dumps(old, indent=1))
    print(json.dumps(old, indent=1))


def true_readout(cache: Path, out: Path, per_state_unmerged: bool) -> None:
    c = np.load(cache, allow_pickle=False)
    res = {"env": str(c["env"]), "seed": int(c["seed"]), "variant": "true end codes (perfect head)"}
    res.update(readout(c["true_codes"].astype(np.float64), c["ref"], per_state_unmerged))
    print(json.dumps(res, indent=1))
    out.write_text(json.dumps(res, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prep")
    p.add_argument("run", type=Path)
    p.add_argument("--cache", type=Path, required=True)
    p.add_argument("--true-codes", action="store_true")
    q = sub.add_parser("prep-pca")
    q.add_argument("env")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--cache", type=Path, required=True)
    q.add_argument("--true-codes", action="store_true")
    t = sub.add_parser("train")
    t.add_argument("cache", type=Path)
    t.add_argument("--hidden", default="512,512")
    t.add_argument("--steps", type=int, default=18000)
    t.add_argument("--loss", choices=("all", "last"), default="all")
    t.add_argument("--batch", type=int, default=512)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--save", type=Path)
    t.add_argument("--per-state-unmerged", action="store_true")
    t.add_argument("--threads", type=int, default=1)
    o = sub.add_parser("readout")
    o.add_argument("cache", type=Path)
    o.add_argument("--model", type=Path, required=True)
    o.add_argument("--hidden", default="512,512")
    o.add_argument("--out", type=Path, required=True)
    o.add_argument("--per-state-unmerged", action="store_true")
    r = sub.add_parser("true")
    r.add_argument("cache", type=Path)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--per-state-unmerged", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    if a.cmd == "prep":
        prep(a.run, a.cache, a.true_codes)
    elif a.cmd == "prep-pca":
        prep_pca(a.env, a.seed, a.cache, a.true_codes)
    elif a.cmd == "train":
        train(a.cache, tuple(int(h) for h in a.hidden.split(",")), a.steps, a.loss, a.out, a.per_state_unmerged,
              a.seed, a.batch, a.lr, a.save, a.threads)
    elif a.cmd == "readout":
        readout_saved(a.cache, a.model, tuple(int(h) for h in a.hidden.split(",")), a.out, a.per_state_unmerged)
    else:
        true_readout(a.cache, a.out, a.per_state_unmerged)


if __name__ == "__main__":
    main()
