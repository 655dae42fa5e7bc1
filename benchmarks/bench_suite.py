"""The whole suite for ``analytic`` and ``reference`` from cold caches, against its 15-minute budget, one run.

    .venv/bin/python benchmarks/bench_suite.py [--tasks GLOB] [--workers N]

Runs ``empbench suite analytic,reference`` (every task, seed 0, each run in a fresh process through the sweep
machinery, as the command does) into a private, empty reference cache, so every reference landscape is computed,
not read. Prints the wall time of the whole suite, the share of it each family took (summed over its runs), the
per-run process overhead (the analytic runs on linear tasks do almost no work: their wall time is mostly start-up),
and the ratio of the wall time to the 900 s budget (below 1.0 meets it). On a machine shared with other work the
time grows by however much CPU the others take; the load average is printed beside it, and so is the CPU time all
run processes used (user + sys), which divided by the cores is what the suite needs of an idle machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import empbench  # noqa: F401  (GL backend before mujoco)

BUDGET_SECONDS = 900.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=None, help="Task glob (default: every task).")
    parser.add_argument("--workers", type=int, default=None, help="Runs at once (default: CPUs).")
    args = parser.parse_args()

    from empbench.suite.run import SuiteConfig, run_suite
    from empbench.suite.tasks import select

    tasks = select(args.tasks)
    with tempfile.TemporaryDirectory(prefix="ebsuite-") as tmp:
        os.environ["EMPBENCH_CACHE"] = str(Path(tmp) / "cache")  # cold: every reference is computed
        load_before = os.getloadavg()
        cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        report = run_suite(SuiteConfig(estimators="analytic,reference", pattern=args.tasks, workers=args.workers,
                                       out=Path(tmp) / "suite", progress=False))
        wall = time.perf_counter() - start
        cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
        load_after = os.getloadavg()
    cpu = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    cores = os.cpu_count() or 1
    by_family: dict[str, float] = defaultdict(float)
    for r in report.results:
        by_family[r["family"]] += float(r["cost"].get("wall_seconds") or 0.0)
    total_runs = sum(by_family.values()) or 1.0
    linear_analytic = [float(r["cost"]["wall_seconds"]) for r in report.results
                       if r["family"] == "linear" and r["estimator"] == "analytic"]
    print(f"suite analytic,reference: {len(tasks)} tasks, {len(report.results)} runs done, "
          f"{len(report.failed)} failed, cpus {os.cpu_count()}, load average {load_before[0]:.1f} -> "
          f"{load_after[0]:.1f}")
    print(f"  wall time {wall:.1f} s; ratio to the {BUDGET_SECONDS:.0f} s budget {wall / BUDGET_SECONDS:.2f}")
    print(f"  CPU time of the runs (user + sys, every cell process) {cpu:.1f} s = {cpu / cores:.1f} s of wall time "
          f"on {cores} idle cores; ratio to the budget {cpu / cores / BUDGET_SECONDS:.2f}")
    for family, seconds in sorted(by_family.items(), key=lambda kv: -kv[1]):
        print(f"  {family:9s} {seconds:7.1f} s in its runs ({seconds / total_runs:.0%} of all run time)")
    if linear_analytic:
        print(f"  an analytic run on a linear task (almost all start-up): {min(linear_analytic):.1f}-"
              f"{max(linear_analytic):.1f} s inside the run; the rest of a cell is process start and imports")


if __name__ == "__main__":
    main()
