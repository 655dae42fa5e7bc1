"""The main job, ``empbench run analytic pendulum`` with a cold reference cache: this tree against an older commit.

    .venv/bin/python benchmarks/bench_main_job.py [--baseline 608c283] [--repeats 2] [--job "analytic pendulum"]

The baseline's code is exported with ``git archive`` into a temporary folder and run from there (its
``empbench`` and built-in plugins shadow the installed ones through PYTHONPATH); this tree runs as installed.
Each repeat runs both commands as fresh processes, each with its own empty EMPBENCH_CACHE, alternating, and
prints the wall time of the whole command (imports included) and the ratio baseline / this tree. Both first
run ``empbench plugins`` once so that byte-compilation is not timed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def export(commit: str, into: Path) -> dict[str, str]:
    """The environment that runs ``commit``'s code from ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    shutil.copytree(into / "envs_xml", into / "empbench" / "envs_xml")  # the wheel's package-dir mapping
    # Old commits found their built-in plugins through entry points of the installed distribution, which this
    # tree no longer declares (it names them in DEFAULT_PLUGINS): give the export its own entry-point metadata.
    project = tomllib.loads((into / "pyproject.toml").read_text())["project"]
    entry_points = project.get("entry-points", {})
    if "empbench" in entry_points:
        info = into / "empbench_baseline-0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: empbench-baseline\nVersion: 0\n")
        (info / "entry_points.txt").write_text(
            "[empbench]\n" + "".join(f"{k} = {v}\n" for k, v in entry_points["empbench"].items()))
    return {"PYTHONPATH": f"{into}{os.pathsep}{into / 'plugins'}"}


def timed(cmd: list[str], env: dict[str, str], cwd: Path) -> float:
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="608c283", help="the commit to compare against (the old code path)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--job", default="analytic pendulum", help="ESTIMATOR ENV")
    args = ap.parse_args()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain"], capture_output=True,
                           text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="empbench-bench-") as tmp:
        tmp = Path(tmp)
        (tmp / "old").mkdir()
        base = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
        base.pop("PYTHONPATH", None)
        envs = {f"baseline {args.baseline}": {**base, **export(args.baseline, tmp / "old")},
                f"this tree {head}{' (+uncommitted)' if dirty else ''}": dict(base)}
        cli = [sys.executable, "-m", "empbench.cli"]
        for env in envs.values():
            timed([*cli, "plugins"], env, tmp)
        times: dict[str, list[float]] = {label: [] for label in envs}
        for _ in range(args.repeats):
            for label, env in envs.items():
                cache = tmp / f"cache-{len(times[label])}-{abs(hash(label))}"
                run_env = {**env, "EMPBENCH_CACHE": str(cache)}
                times[label].append(timed([*cli, "run", *args.job.split(), "--no-progress", "--out",
                                           str(tmp / "runs")], run_env, tmp))
        print(f"`empbench run {args.job}`, cold cache, whole command (s), {args.repeats} repeats:")
        for label, ts in times.items():
            print(f"  {label:<34} " + " / ".join(f"{t:6.1f}" for t in ts))
        old, new = times.values()
        print("  ratio baseline / this tree        " + " / ".join(f"{o / n:6.2f}x" for o, n in zip(old, new)))


if __name__ == "__main__":
    main()
