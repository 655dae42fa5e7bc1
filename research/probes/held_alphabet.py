# ruff: noqa: E402, E501, E701, E702, F841  (a research probe kept as it ran; thread variables set before torch)
"""Readout alphabet size vs Spearman and speed: held sub-alphabets of the full alphabet, on the saved PCA one-step
models (probe2) and the perfect head (true end codes).

Ran at commit 5ff9d6f beside onestep_readout.py (it imports it as `onestep`, from the folder it ran in); results in
research/2026-12-22-one-pixel-estimator.md.
"""
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
import json
import sys
import time

import numpy as np
import torch

sys.path.insert(0, "/work/scratch/probe2")
import onestep as o

from empbench.channel import gaussian_mixture_capacity
from empbench.metrics import rank_correlation

torch.set_num_threads(1)

def held_subset(alph, hold):
    M, k, nu = alph.shape
    keep = []
    for i in range(M):
        ok = all(np.array_equal(alph[i, t], alph[i, (t // hold) * hold]) for t in range(k))
        if ok: keep.append(i)
    return np.array(keep)

def lower(means, per=16):
    lo = np.empty(len(means)); t0 = time.perf_counter()
    for s in range(0, len(means), per):
        r = gaussian_mixture_capacity(means[s:s+per], 1.0, tol=1e-3, mc_samples=None)
        lo[s:s+per] = r.lower
    return lo, time.perf_counter() - t0

for env in sys.argv[1:]:
    c = np.load(f"/work/scratch/probe2/caches/{env}_pca_s0.npz", allow_pickle=False)
    alph = c["alphabet"]; ref = c["ref"]
    lo_, hi_ = c["action_low"], c["action_high"]
    scaled = o.scale_actions(alph, lo_, hi_)
    zg = c["grid_codes"]
    d = zg.shape[1]; nu = alph.shape[2]
    f = o.OneStep(d, nu, (512, 512))
    f.load_state_dict(torch.load(f"/work/scratch/probe2/models/{env}_pca_s0_512_6k_last.pt"))
    f.eval()
    means = o.compose(f, zg, scaled)
    true = c["true_codes"] if "true_codes" in c.files else None
    for hold in (1, 2, 3, 5):
        idx = held_subset(alph, hold)
        lo, secs = lower(means[:, idx])
        row = dict(env=env, hold=hold, sequences=len(idx), model_spearman=rank_correlation(lo, ref), states_per_s=len(lo)/secs)
        if true is not None:
            lt, st = lower(true[:, idx].astype(np.float64))
            row.update(true_spearman=rank_correlation(lt, ref), true_states_per_s=len(lt)/st)
        print(json.dumps(row), flush=True)
