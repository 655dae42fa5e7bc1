"""The ``empbench sweep`` command (registered on the main CLI group by ``empbench.cli``)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from empbench.sweep.engines import ENGINES


@click.command("sweep")
@click.option("--grid", "grid_file", type=click.Path(path_type=Path), default=None,
              help="A TOML file with estimators, envs, seeds, preset, [resources] (flags override it).")
@click.option("--estimators", default=None, help="NAME[:PRESET][@SEEDS],... e.g. analytic,latent:cpu@0-2.")
@click.option("--envs", default=None, help="Env names or MJCF paths, comma-separated.")
@click.option("--seeds", default=None, help="Seeds: 0-2, 0,3,5 or 0-2+7 (default 0).")
@click.option("--preset", default=None, help="Preset for estimators without their own :PRESET "
                                             "(default: each estimator's default).")
@click.option("--engine", default="local", show_default=True, help=f"Where cells run: {' or '.join(ENGINES)}.")
@click.option("--address", default=None, help="Ray cluster address (--engine ray; default: $RAY_ADDRESS, else a "
                                              "private local Ray instance).")
@click.option("--workers", type=int, default=None,
              help="Cells at once (default: CPUs / --cpus; with Ray: what the cluster holds).")
@click.option("--cpus", type=float, default=None, help="CPUs per cell, also its torch thread count (default 1).")
@click.option("--gpus", type=float, default=None, help="GPUs per cell (default 0; Ray engine).")
@click.option("--memory", default=None, help="Memory per cell, e.g. 4GB (Ray schedules by it; the local engine "
                                             "caps --workers by available memory).")
@click.option("--device", default=None, help="cpu or cuda[:N] for learned estimators (default cpu).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("empbench-sweep"), show_default=True,
              help="Sweep folder: manifest.jsonl, runs/, logs/.")
@click.option("--leaderboard", type=click.Path(path_type=Path), default=None,
              help="Also write each cell's result to LEADERBOARD/results/... and regenerate the tables at the end "
                   "(a result file already there is replaced only by a row of the same preset, seed and settings).")
@click.option("--no-leaderboard", is_flag=True, help="Write run folders only (the default; kept for older scripts).")
@click.option("--resume", is_flag=True, help="Continue the sweep in --out: redo only the cells not done.")
@click.option("--no-progress", is_flag=True, help="No live progress line.")
def sweep(**options: Any) -> None:
    """Run a grid of `empbench run`s (estimators x envs x presets x seeds), each in a fresh process.

    \b
    Examples:
      empbench sweep --estimators analytic,latent:cpu@0-2 --envs pendulum
      empbench sweep --grid grid.toml --engine ray --address auto
      empbench sweep --resume --out empbench-sweep

    Every cell is recorded in OUT/manifest.jsonl; a failed cell is recorded and the sweep goes on; Ctrl-C
    cancels cleanly and --resume continues. Results go into a leaderboard only with --leaderboard. Exit status 1
    when a cell failed or a result was not recorded, 2 on bad input or a write the file system refused (the sweep
    stops; --resume continues), 130/143 when cancelled.
    """
    sys.exit(_sweep(**options))


def _sweep(grid_file: Path | None, estimators: str | None, envs: str | None, seeds: str | None, preset: str | None,
           engine: str, address: str | None, workers: int | None, cpus: float | None, gpus: float | None,
           memory: str | None, device: str | None, out: Path, leaderboard: Path | None, no_leaderboard: bool,
           resume: bool, no_progress: bool) -> int:
    from empbench.running.runner import RunConfig
    from empbench.sweep.driver import SweepConfig, run_sweep
    from empbench.sweep.grid import Resources, build_grid, load_grid_file, parse_memory

    data: dict[str, Any] = load_grid_file(grid_file) if grid_file is not None else {}
    res = data.get("resources", {})
    given = {"estimators": estimators, "envs": envs, "seeds": seeds, "preset": preset}
    merged = {k: v if v is not None else data.get(k) for k, v in given.items()}
    grid = None
    if not (resume and all(v is None for v in merged.values())):
        grid = build_grid(**merged)
    device = device or data.get("device", "cpu")
    RunConfig("check", "check", device=device).validate()
    resources = Resources(cpus=float(cpus if cpus is not None else res.get("cpus", 1.0)),
                          gpus=float(gpus if gpus is not None else res.get("gpus", 0.0)),
                          memory=parse_memory(memory if memory is not None else res.get("memory")))
    summary = run_sweep(SweepConfig(grid=grid, out=out, engine=engine, workers=workers, address=address,
                                    resources=resources, device=device,
                                    leaderboard=None if no_leaderboard else leaderboard, resume=resume,
                                    progress=not no_progress, command=["empbench", *sys.argv[1:]]))
    click.echo(summary.table())
    if summary.cancelled_by:
        return 130 if summary.cancelled_by == "SIGINT" else 143
    return 1 if summary.count("failed") or summary.refused else 0
