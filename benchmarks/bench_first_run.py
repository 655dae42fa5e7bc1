"""A newcomer's first command, from a fresh clone to the printed score: the README's first set-up command, timed.

    .venv/bin/python benchmarks/bench_first_run.py [--cold-uv-cache] [--keep]

Clones this repository's committed HEAD into a temporary folder (``git clone --no-hardlinks``, so nothing of this
checkout's ``.venv`` or caches comes along), reads the first fenced ``bash`` block of its README's "Set-up" section
and runs that command there with an empty ``EMPBENCH_CACHE``. It prints the seconds of the whole command, of the
install part and of the ``empbench run`` part, and their ratio (install / run): the share of a newcomer's first
wait that is set-up. ``--cold-uv-cache`` gives uv an empty cache too, so every package is fetched (the README's
"fresh machine"; the default keeps the user's uv cache, as a second clone on the same machine has). System
packages already present are not reinstalled by either (``scripts/install.sh`` installs only missing ones).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def first_command(readme: str) -> str:
    """The first ``bash`` block's command under the README's "Set-up" heading."""
    setup = readme.split("## Set-up", 1)[1]
    block = re.search(r"```bash\n(.*?)```", setup, flags=re.S)
    if block is None:
        raise SystemExit("README.md has no bash block under '## Set-up'")
    return block.group(1).strip()


def timed(command: str, cwd: Path, env: dict[str, str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    done = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit(f"`{command}` failed (exit {done.returncode})")
    return seconds, done.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cold-uv-cache", action="store_true", help="an empty uv cache: every package fetched")
    parser.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="empbench-first-run-"))
    try:
        clone = work / "empbench"
        subprocess.run(["git", "clone", "-q", "--no-hardlinks", str(ROOT), str(clone)], check=True)
        command = first_command((clone / "README.md").read_text())
        install, _, job = command.partition("&&")
        if not job.strip().startswith(".venv/bin/empbench run"):
            raise SystemExit(f"the README's first command is not install && empbench run: {command!r}")
        env = {**os.environ, "EMPBENCH_CACHE": str(work / "empbench-cache")}
        env.pop("PYTHONPATH", None)
        if args.cold_uv_cache:
            env["UV_CACHE_DIR"] = str(work / "uv-cache")
        commit = subprocess.run(["git", "-C", str(clone), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
        cache = "empty" if args.cold_uv_cache else "warm (the user's)"
        print(f"fresh clone of {commit} in {clone}; uv cache {cache}")
        print(f"command: {command}")
        t_install, _ = timed(install.strip(), clone, env)
        t_job, out = timed(job.strip(), clone, env)
        score = next((ln.strip() for ln in out.splitlines() if ln.strip().startswith("spearman")), "(no score)")
        print(f"install {t_install:.1f} s, empbench run {t_job:.1f} s, whole command {t_install + t_job:.1f} s "
              f"(target 90 s on 2 cores); install / run = {t_install / t_job:.2f}")
        print(f"printed: {score}")
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
