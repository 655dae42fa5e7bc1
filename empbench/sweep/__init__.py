"""``empbench sweep``: run a grid of runs (estimators x envs x presets x seeds), locally or on a Ray cluster.

Modules, one job each: :mod:`~empbench.sweep.grid` (the grid, from flags or TOML, and back to a command),
:mod:`~empbench.sweep.manifest` (the append-only event log), :mod:`~empbench.sweep.worker` (one cell in a fresh
process), :mod:`~empbench.sweep.local_engine` / :mod:`~empbench.sweep.ray_engine` (where cells run),
:mod:`~empbench.sweep.driver` (scheduling, resume, cancellation), :mod:`~empbench.sweep.report` (progress and
summary) and :mod:`~empbench.sweep.cli` (the command). See ``docs/sweep.md``.
"""
