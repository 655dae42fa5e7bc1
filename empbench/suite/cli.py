"""The ``empbench suite`` command (registered on the main CLI group by ``empbench.cli``)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from empbench.running.provenance import rerunnable
from empbench.sweep.engines import ENGINES


@click.command("suite")
@click.argument("estimator", required=False)
@click.option("--list", "list_tasks", is_flag=True, help="List every task (family, dimensions, horizon, truth).")
@click.option("--tasks", "pattern", default=None, help="Shell glob(s) of task names, comma-separated, e.g. "
                                                       "'suite/linear-*' (default: every task).")
@click.option("--preset", default=None, help="Estimator preset (default: its own).")
@click.option("--seeds", default="0", show_default=True, help="Seeds: 0-2, 0,3,5 or 0-2+7.")
@click.option("--engine", default="local", show_default=True, help=f"Where runs go: {' or '.join(ENGINES)}.")
@click.option("--workers", type=int, default=None, help="Runs at once (default: CPUs).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Sweep folder (manifest.jsonl, runs/, logs/); default empbench-suite/<UTC time>.")
@click.option("--resume", is_flag=True, help="Continue the suite in --out: redo only the runs not done.")
@click.option("--leaderboard", type=click.Path(path_type=Path), default=None,
              help="Also write LEADERBOARD/suite/results/... and regenerate LEADERBOARD/suite.md and suite.png.")
@click.option("--no-progress", is_flag=True, help="No live progress line.")
def suite(**options: Any) -> None:
    """Run ESTIMATOR (or a comma-separated list) on the suite's tasks with known empowerment, score each run
    against its task's truth and print the table.

    \b
    Examples:
      empbench suite --list
      empbench suite analytic --tasks 'suite/linear-*'
      empbench suite analytic,reference --leaderboard leaderboards
    """
    sys.exit(_suite(**options))  # errors: the CLI's one policy (empbench.cli.Main)


def _suite(estimator: str | None, list_tasks: bool, pattern: str | None, preset: str | None, seeds: str,
           engine: str, workers: int | None, out: Path | None, resume: bool, leaderboard: Path | None,
           no_progress: bool) -> int:
    import datetime as dt

    from empbench.base.errors import EmpbenchError
    from empbench.suite.run import SuiteConfig, run_suite, task_listing

    if list_tasks:
        click.echo(task_listing(pattern))
        return 0
    if not estimator:
        raise EmpbenchError("name an estimator (e.g. `empbench suite analytic`), or pass --list to see the tasks")
    if out is None:
        if resume:
            raise EmpbenchError("--resume needs the --out folder of the suite to continue")
        out = Path("empbench-suite") / dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S")
    report = run_suite(SuiteConfig(estimators=estimator, pattern=pattern, preset=preset, seeds=seeds, engine=engine,
                                   workers=workers, out=out, resume=resume, leaderboard=leaderboard,
                                   progress=not no_progress,
                                   command=rerunnable(["empbench", *sys.argv[1:]])))
    click.echo(report.table())
    return 0 if not report.failed and not report.refused else 1
