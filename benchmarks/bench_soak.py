"""Soak: many short runs in one process; resident memory and open file descriptors at the start and the end.

    .venv/bin/python benchmarks/bench_soak.py [--runs 30] [--env tests/data/pendulum_9x9.xml]

Each run is a whole ``empbench.running.runner.run`` (a recording opened and closed, a landscape figure, the reference
from its cache). Runs alternate between ``analytic`` (state) and ``latent --preset tiny`` (pixels, so
renderers are created and closed) and an estimator that fails on purpose (the error path must clean up too).
A leak shows as descriptors or memory that keep growing after the first round (the first round loads
libraries, so the baseline is taken after it). The output is a table, not a pass/fail.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import empbench  # noqa: F401, I001 - selects the GL backend before mujoco is imported
from empbench.contract.registry import get_plugins
from empbench.running.runner import RunConfig, run

REPO = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


class Failing:
    """Fails inside evaluate, after fit: exercises the error path of the runner."""

    def __init__(self, scene, *, preset, seed, device):
        pass

    def fit(self, context):
        pass

    def evaluate(self, batch):
        return np.full(len(batch), np.nan)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=30, help="runs after the warm-up round")
    ap.add_argument("--env", default=str(REPO / "tests" / "data" / "pendulum_9x9.xml"))
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    get_plugins()._add_estimator("soak-failing", Failing, plugin_name="soak", observation="state")
    plan = [("analytic", None), ("latent", "tiny"), ("soak-failing", None)]
    out = Path(tempfile.mkdtemp(prefix="empbench-soak-"))
    os.environ.setdefault("EMPBENCH_CACHE", str(out / "cache"))
    failures = 0

    def one(i: int) -> None:
        nonlocal failures
        name, preset = plan[i % len(plan)]
        try:
            run(RunConfig(name, args.env, seed=i, preset=preset, out=out / "runs", progress=False))
        except Exception:  # noqa: BLE001 - the failing estimator fails by design
            failures += 1

    try:
        start_rss, start_fds = rss_mb(), open_fds()
        for i in range(len(plan)):  # warm-up round: imports, GL context, the reference cache
            one(i)
        base_rss, base_fds = rss_mb(), open_fds()
        samples = []
        t0 = time.perf_counter()
        for i in range(len(plan), len(plan) + args.runs):
            one(i)
            samples.append((rss_mb(), open_fds()))
        seconds = time.perf_counter() - t0
        end_rss, end_fds = samples[-1]
        half = samples[len(samples) // 2]
        print(f"soak: {args.runs} runs after a warm-up round of {len(plan)} ({', '.join(n for n, _ in plan)}), "
              f"{seconds:.1f} s, {failures} failed on purpose")
        print(f"{'':<22}{'RSS MiB':>10}{'open fds':>10}")
        print(f"{'process start':<22}{start_rss:>10.1f}{start_fds:>10d}")
        print(f"{'after warm-up':<22}{base_rss:>10.1f}{base_fds:>10d}")
        print(f"{'half-way':<22}{half[0]:>10.1f}{half[1]:>10d}")
        print(f"{'end':<22}{end_rss:>10.1f}{end_fds:>10d}")
        print(f"growth after warm-up: {end_rss - base_rss:+.1f} MiB, {end_fds - base_fds:+d} fds; "
              f"second half: {end_rss - half[0]:+.1f} MiB, {end_fds - half[1]:+d} fds")
    finally:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
