"""The Python API: :func:`run` fits, evaluates, scores and records one estimator on one env (what ``empbench run``
does), and :func:`load` reads a run folder or any result file back, both as typed records
(:mod:`empbench.running.records`)::

    import empbench

    record = empbench.run("analytic", "pendulum", out="runs")
    print(record.metrics["spearman"], record.cost["fit_seconds"])
    landscape = record.estimate            # over the grid, nats
    record.plot("analytic.png")
    again = empbench.load(record.run_dir)  # the same record, from its folder
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from empbench.running.records import Record, RunRecord
from empbench.running.records import load as load_record


def run(estimator: str, env: str, **settings: Any) -> RunRecord:
    """Run ``estimator`` on ``env`` end to end and return its record (the run folder is ``record.run_dir``).

    ``settings`` are :class:`empbench.running.runner.RunConfig`'s fields, as ``empbench run``'s flags name them:
    ``seed``, ``preset``, ``encoder``, ``out`` (default ``empbench-runs``), ``threads``, ``leaderboard``, ``horizon``,
    ``noise_std``, ``power``, ``timeout``, ``device``, ``progress`` (default False here)."""
    from empbench.running.runner import RunConfig
    from empbench.running.runner import run as run_config

    settings.setdefault("progress", False)
    if "out" in settings:
        settings["out"] = Path(settings["out"])
    if settings.get("leaderboard") is not None:
        settings["leaderboard"] = Path(settings["leaderboard"])
    settings.setdefault("command", cli_command(estimator, env, settings))
    result = run_config(RunConfig(estimator=estimator, env=env, **settings))
    if result.recorded is not None:  # recorded into a leaderboard: its env's table lists the new row
        from empbench.boards.leaderboard import regenerate_env

        regenerate_env(settings["leaderboard"], result.record.env_slug)
    return result.record


def cli_command(estimator: str, env: str, settings: dict[str, Any]) -> list[str]:
    """The ``empbench run`` command line that does what ``run(estimator, env, **settings)`` does (the provenance a
    result records must be a command anyone can rerun)."""
    command = ["empbench", "run", estimator, str(env)]
    for key, value in sorted(settings.items()):
        if key in ("progress", "command") or value is None:
            continue
        command += [f"--{key.replace('_', '-')}", str(value)]
    return command


def load(path: str | Path) -> Record:
    """The record at ``path``: a run folder (:class:`~empbench.running.records.RunRecord` with its landscape
    arrays), an RL run folder, or a leaderboard, downstream or suite result file."""
    return load_record(path)
