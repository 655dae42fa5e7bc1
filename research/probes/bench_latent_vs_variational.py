"""Research probe, written at da79c44 (2026-12-14), no recorded row: research/2026-12-14-variational-bound.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_latent_vs_variational.py``), with that commit's module paths.

Latent water-filling against the variational bound: accuracy reached, env transitions and training seconds.

    python research/probes/bench_latent_vs_variational.py [--preset cpu] [--env pendulum] [--seed 0] [--state]
                                                    [--out DIR]

Runs ``latent`` and ``variational`` (or, with ``--state``, ``latent-state`` and ``variational-state``) one after
the other through :func:`empbench.running.runner.run` with the same preset, env and seed, and prints, side by side, the
Spearman correlation with the Blahut-Arimoto reference over the env's grid, the env transitions each used
(metrics.json ``cost.env_transitions``), the training seconds (the estimator's own ``train_seconds``) and the
whole fit's seconds. Both run in this process one at a time, so the seconds are comparable within one run of this
script (a ratio is printed); the run folders (metrics.json, landscapes, recordings) go to ``--out`` (default: a
temporary folder, removed afterwards). The seed's thesis (Zhao, Tiomkin & Abbeel 2019) is that the latent method
needs no sampling of mutual information; the transitions column is where that shows.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import empbench  # noqa: F401
from empbench.running.runner import RunConfig, run


def compare(preset: str, env: str, seed: int, out: Path, *, state: bool = False,
            progress: bool = True) -> list[dict[str, float | str]]:
    """Run both estimators; one row of figures per estimator."""
    names = ("latent-state", "variational-state") if state else ("latent", "variational")
    rows: list[dict[str, float | str]] = []
    for name in names:
        result = run(RunConfig(name, env, seed=seed, preset=preset, out=out, progress=progress,
                               command=["bench_latent_vs_variational.py", name, env, preset, str(seed)]))
        m = result.metrics
        rows.append({"estimator": name, "spearman": float(m["metrics"]["spearman"]),
                     "transitions": float(m["cost"]["env_transitions"]),
                     "train_seconds": float(m["estimator_report"].get("train_seconds", float("nan"))),
                     "fit_seconds": float(m["cost"]["fit_seconds"]), "run_dir": str(result.run_dir)})
    return rows


def format_table(rows: list[dict[str, float | str]], *, preset: str, env: str, seed: int) -> str:
    """The side-by-side table (and the variational / latent ratios of cost)."""
    lines = [f"env {env}, preset {preset}, seed {seed} (Spearman against the Blahut-Arimoto reference)",
             f"{'estimator':<20}{'spearman':>10}{'env transitions':>18}{'train s':>10}{'fit s':>10}"]
    for r in rows:
        lines.append(f"{r['estimator']:<20}{r['spearman']:>10.3f}{r['transitions']:>18,.0f}"
                     f"{r['train_seconds']:>10.1f}{r['fit_seconds']:>10.1f}")
    a, b = rows
    if a["transitions"] and a["fit_seconds"]:
        lines.append(f"{b['estimator']} / {a['estimator']}: {b['transitions'] / a['transitions']:.1f}x the env "
                     f"transitions, {b['fit_seconds'] / a['fit_seconds']:.2f}x the fit seconds")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--env", default="pendulum")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--state", action="store_true", help="compare the state variants instead of pixels")
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here (default: a temp folder)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-latent-vs-variational-"))
    try:
        rows = compare(args.preset, args.env, args.seed, out, state=args.state, progress=not args.no_progress)
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    print(format_table(rows, preset=args.preset, env=args.env, seed=args.seed))


if __name__ == "__main__":
    main()
