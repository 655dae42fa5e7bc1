"""Research probe, run at 30030c8 and 93b858f (2026-12-20): research/2026-12-20-tunnel-resolution.md.

Its imports were renamed to the package layout of c701896 (``empbench.metrics`` became ``empbench.maths.metrics``); to
repeat a recorded row, run the copy at the commit the row names (``git show
COMMIT:benchmarks/bench_reference_resolution.py``), with that commit's module paths.

How finely the reference resolves a scene's states, and what that does to every committed row's score.

    python research/probes/bench_reference_resolution.py [--env double_tunnel] [--results leaderboards/results]

The reference is exact for its declared alphabet (``levels`` values per actuator and step). Refining the alphabet by
one level moves every state's value a little; differences between states smaller than that move are not a property
of the scene's empowerment but of the alphabet. This benchmark computes the landscape with ``levels + 1``
(:func:`empbench_reference.compute.refined_landscape`: the prefix tree and merged end points, so the tunnel's
59,049 three-level sequences per state are feasible; about 5 minutes on 2 cores) and prints:

* how far the refined landscape is from the declared one (median, 90th percentile and largest |change|, and their
  Spearman), and how many states lie within that largest change of the most common value (a plateau);
* for every committed result of the scene (``--results``: the JSON files behind the leaderboards, which hold each
  run's estimated landscape), mean +- std over seeds of the Spearman correlation against: the declared reference
  computed on this CPU (what ``empbench run`` scores here); the committed ``reference`` row's own landscape (the
  same reference computed on the CPU that row ran on; the two differ by a few 1e-6 nats); this CPU's with values
  closer than the Blahut-Arimoto stopping tolerance (``TOL``) tied; and the refined landscape;
* beside them, the *resolved-pair concordance* (:func:`empbench.maths.metrics.resolved_concordance`, Somers' D over the
  pairs of states whose declared values differ by more than the largest change; a flat estimate scores 0), and the
  *peak regret*: the declared reference's maximum minus its value at the estimate's maximum (nats; 0 where the
  estimate peaks where the reference does, and a regret below the largest change is inside the reference's
  resolution).

Nothing is trained and no committed row changes; this measures the scoreboard itself.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

import empbench  # noqa: F401
from empbench.base.cache import ArrayCache, make_key
from empbench.maths.metrics import rank_correlation as spearman
from empbench.maths.metrics import resolved_concordance, tie_within
from empbench.running.runner import reference_for
from empbench.sim.scenes import load_scene
from empbench_reference.compute import ALGORITHM, TOL, default_levels, refined_landscape


def committed_rows(results: Path, env: str, axes: list[list[float]]) -> dict[str, list[tuple[int, np.ndarray]]]:
    """(estimator preset) -> [(seed, estimate over the grid)] for every committed result of ``env`` on this grid."""
    rows: dict[str, list[tuple[int, np.ndarray]]] = defaultdict(list)
    for path in sorted((results / env).glob("*/*.json")):
        data = json.loads(path.read_text())
        land = data.get("landscape") or {}
        if "estimate" not in land or land.get("axes") != axes:
            continue
        est = np.array([np.nan if v is None else v for v in land["estimate"]], dtype=np.float64)
        rows[f"{data['estimator']} {data['preset']}"].append((int(data["seed"]), est))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="double_tunnel")
    ap.add_argument("--results", default="leaderboards/results", type=Path)
    ap.add_argument("--landscape", nargs="*", default=[], type=Path, metavar="FILE.npz",
                    help="also score these landscapes (key 'estimate', flat over the grid: a run folder's "
                         "landscape.npz, or bench_latent_ablation.py --save)")
    a = ap.parse_args()
    scene = load_scene(a.env)
    grid = scene.grid()
    levels = default_levels(scene)  # the declared alphabet, as reference_for computes it
    _, land = reference_for(scene, grid)
    mask = grid.mask.ravel() & np.isfinite(land.value)
    declared = land.value[mask]
    # cached on disk like the reference itself (the tunnel's takes minutes)
    key = make_key("refined", ALGORITHM, empbench.__version__, scene.content_hash,
                   [ax.tolist() for ax in grid.axes], levels + 1)
    cache = ArrayCache("reference-refined")
    hit = cache.get(key)
    if hit is not None:
        refined, seconds = hit["value"], float(hit["seconds"])
    else:
        start = time.perf_counter()
        refined = refined_landscape(scene, grid.points[mask], levels + 1, progress=False).value
        seconds = time.perf_counter() - start
        cache.put(key, {"value": refined, "seconds": np.array(seconds)}, {"scene": scene.name, "levels": levels + 1})
    change = np.abs(refined - declared)
    resolution = float(change.max())
    values, counts = np.unique(np.round(declared, 3), return_counts=True)
    mode = values[np.argmax(counts)]
    plateau = int(np.sum(np.abs(declared - mode) <= resolution))
    print(f"{a.env}: {mask.sum()} states; reference {levels} levels against {levels + 1} ({seconds:.0f} s"
          + (", cached)" if hit is not None else ")"))
    print(f"  |change| median {np.median(change):.4f}, 90th percentile {np.quantile(change, 0.9):.4f}, "
          f"largest {resolution:.4f} nats; Spearman {spearman(declared, refined):.3f}")
    print(f"  {plateau} of {mask.sum()} states lie within {resolution:.4f} nats of the most common value "
          f"({mode:.3f} nats); the declared landscape spans {declared.min():.3f}-{declared.max():.3f}")
    rows = committed_rows(a.results, a.env, [[float(ax[0]), float(ax[-1]), len(ax)] for ax in grid.axes])
    row_reference = dict(rows.get("reference default", []))
    other_cpu = row_reference[min(row_reference)][mask] if row_reference else None
    if other_cpu is not None:
        gap = np.abs(other_cpu - declared)
        print(f"  the committed reference row's landscape differs from this CPU's by at most {gap.max():.1e} nats; "
              f"tied within TOL = {TOL:g} nats, the declared landscape has {len(np.unique(tie_within(declared, TOL)))}"
              f" distinct values (without: {len(np.unique(declared))})")
    for path in a.landscape:
        est = np.load(path)["estimate"].astype(np.float64).ravel()
        if est.size != mask.size:
            raise SystemExit(f"{path}: {est.size} values, but the {a.env} grid has {mask.size} states")
        rows[f"file {path.name}"].append((0, est))
    if not rows:
        print(f"  no committed results for {a.env} under {a.results}")
        return
    print(f"\n  {'estimator preset':34s} {'seeds':>5s} {'Spearman':>15s} {'on row CPU':>15s} {'ties at TOL':>15s}"
          f" {'refined':>15s} {'resolved-pair D':>15s}  peak regret (nats)")
    for name, runs in sorted(rows.items()):
        s_decl, s_row, s_tol, s_ref, somers, regret = [], [], [], [], [], []
        pairs = 0
        for _, est in runs:
            e = est[mask]
            if not np.all(np.isfinite(e)):
                continue
            s_decl.append(spearman(e, declared))
            s_row.append(spearman(e, other_cpu) if other_cpu is not None else np.nan)
            s_tol.append(spearman(e, tie_within(declared, TOL)))
            s_ref.append(spearman(e, refined))
            g, pairs = resolved_concordance(e, declared, resolution)
            somers.append(g)
            regret.append(float(declared.max() - declared[int(np.argmax(e))]))
        if not s_decl:
            continue
        fmt = lambda x: f"{np.mean(x):+.3f} +- {np.std(x):.3f}"  # noqa: E731
        seeds = ",".join(str(s) for s, _ in sorted(runs))
        regrets = ", ".join(f"{r:.3f}" for r in regret)
        print(f"  {name:34s} {seeds:>5s} {fmt(s_decl):>15s} {fmt(s_row):>15s} {fmt(s_tol):>15s} {fmt(s_ref):>15s}"
              f" {fmt(somers):>15s}  {regrets}")
    print(f"\n  resolved pairs: {pairs} of {mask.sum() * (mask.sum() - 1) // 2}; results without a stored landscape "
          "(older rows) are not listed")


if __name__ == "__main__":
    main()
