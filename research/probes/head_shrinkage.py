# ruff: noqa: E402  (thread variables are set before numpy and torch are imported)
"""Probe: does a fitted alphabet head lose to its codes by the shape of its predicted outcomes, or by their scale?

    python research/probes/head_shrinkage.py RUN [RUN ...] [--out RESULT.json]

Each RUN is a finished `empbench run latent ENV --preset rollout*` folder (its work/ holds the fitted checkpoint,
encoder included). For every grid state of its scene the probe takes the head's predicted end codes of the held
alphabet (``model``) and the true ones (every sequence rolled out in MuJoCo, the end states rendered and coded by the
same encoder: ``perfect``), both centred on their mean over the alphabet. The state's *scale* is the least-squares
factor s with model ≈ s · perfect: below 1 the head shrinks the spread of the outcomes, which lowers the capacity
the readout reports there. Scored against the reference (Spearman of the certified lower bound, unit noise):

- ``model`` and ``perfect``: the head's readout and the perfect head's;
- ``model / s``: the head's outcomes with each state's scale divided out (its shape, the perfect head's scale);
- ``perfect · s``: the perfect outcomes shrunk by the head's scale (its scale, the perfect head's shape).

If ``model / s`` reaches ``perfect`` and ``perfect · s`` falls to ``model``, the head's per-state scale is what costs
the ranking. Only public names of empbench and the latent plugin, and the sibling probe's ``true_end_codes``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from perfect_head import true_end_codes  # the sibling probe's MuJoCo roll-out of the alphabet
from readout_variants import end_codes, load_run, readouts  # the sibling probe's run loading, predictions, readout

from empbench.maths.metrics import rank_correlation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = []
    for run in args.runs:
        meta, scene, ref, states, est, frames = load_run(run)
        model = end_codes(est, frames).double().numpy()
        perfect = true_end_codes(est, scene, states, est.alphabet).double().numpy()
        centre_m, centre_p = model.mean(1, keepdims=True), perfect.mean(1, keepdims=True)
        dm, dp = model - centre_m, perfect - centre_p
        scale = (dm * dp).sum((1, 2)) / (dp * dp).sum((1, 2))
        tol = est.preset.alphabet_tol
        scores = {name: round(rank_correlation(readouts(means, 1.0, None, tol)["lower"], ref), 4) for name, means in (
            ("model", model), ("perfect", perfect), ("model / s", centre_m + dm / scale[:, None, None]),
            ("perfect · s", centre_p + dp * scale[:, None, None]))}
        shape_error = np.sqrt(((dm / scale[:, None, None] - dp) ** 2).sum(-1).mean(-1) / (dp ** 2).sum(-1).mean(-1))
        row = {"run": run.name, "env": meta["env"], "preset": meta["preset"], "seed": meta["seed"], **scores,
               "scale percentiles 0/10/50/90/100": [round(float(v), 3) for v in np.percentile(scale, [0, 10, 50, 90,
                                                                                                       100])],
               "shape error (relative rms, median)": round(float(np.median(shape_error)), 3)}
        print(json.dumps(row, ensure_ascii=False), flush=True)
        results.append(row)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1, ensure_ascii=False))


if __name__ == "__main__":
    main()
