"""The ``empbench`` command line. Each command is a thin layer over a library function."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from empbench.base.errors import EmpbenchError, WriteError, is_write_fault


class Main(click.Group):
    """The one error policy of every subcommand: an :class:`EmpbenchError` (a message meant for the user, naming
    the thing at fault and the fix) prints as one line with exit status 2, never as a traceback; so does a write
    the file system refused (a full disk, an I/O error, no permission) wherever it was raised."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except EmpbenchError as exc:
            click.echo(f"error: {exc}", err=True)
            ctx.exit(2)
        except OSError as exc:
            if not is_write_fault(exc):
                raise
            click.echo(f"error: {WriteError.of(exc).at(ctx.invoked_subcommand or 'empbench')}", err=True)
            ctx.exit(2)


def _command_line() -> list[str]:
    return ["empbench", *sys.argv[1:]]


@click.group(cls=Main, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="empbench")
def main() -> None:
    """empbench: estimate empowerment in MuJoCo scenes and score estimators against an exact reference.

    \b
    Typical use:
      empbench run analytic pendulum          fit, evaluate on the grid, score, record
      empbench reference double_tunnel        compute (or show) the reference landscape
      empbench leaderboard                    regenerate leaderboards/<env>.md
      empbench plugins                        what is installed

    ENV is a registered env name (see `empbench envs`), the path of an MJCF file with an empbench channel block,
    or gymnasium:ID / dmc:DOMAIN-TASK, whose channel is drafted (`empbench scene draft`). All empowerment values
    are in nats.
    """


# --------------------------------------------------------------------------------------------- listings
@main.command()
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def plugins(as_json: bool) -> None:
    """List every plugin (built-ins included) with its distribution, version, hooks and what it provides."""
    from empbench.contract.registry import get_plugins

    records = sorted(get_plugins().records.values(), key=lambda r: r.name)
    if as_json:
        click.echo(json.dumps([r.as_dict() for r in records], indent=2))
        return
    for r in records:
        status = "FAILED" if r.error else "ok"
        click.echo(f"{r.name:<14} {status:<6} {r.distribution or '?'} {r.version or '?'}  hooks: "
                   f"{', '.join(r.hooks) or '-'}")
        if r.provides:
            click.echo(f"{'':<22}provides: {', '.join(r.provides)}")
        if r.error:
            click.echo(f"{'':<22}error: {r.error.splitlines()[0]}")


@main.command()
def envs() -> None:
    """List the registered envs."""
    from empbench.contract.registry import get_plugins

    for info in sorted(get_plugins().envs.values(), key=lambda e: e.name):
        click.echo(f"{info.name:<24} [{info.plugin}] {info.description}")


@main.command()
def metrics() -> None:
    """List the registered scoring metrics, each with the cases where it is undefined."""
    from empbench.contract.registry import get_plugins
    from empbench.maths.metrics import RESOLUTION

    for info in sorted(get_plugins().metrics.values(), key=lambda m: m.name):
        better = {True: "higher is better", False: "lower is better", None: ""}[info.higher_is_better]
        click.echo(f"{info.name:<20} [{info.plugin}] {info.description} {f'({better})' if better else ''}".rstrip())
        click.echo(f"{'':<20} {info.needs.describe()}")
    click.echo(f"(an undefined metric is recorded as null with its reason, shown as 'undefined' and left out of means; "
               f"one resolution, {RESOLUTION:g} nats, decides what is constant and what ties at the top; absolute "
               "errors only against a truth of the estimate's channel)")


@main.command()
@click.option("--all", "show_all", is_flag=True, help="Every preset (experimental and smoke-test ones too) and the "
              "registered encoders.")
def estimators(show_all: bool) -> None:
    """List the registered estimators with their observation, recommended presets (tier, purpose, fit cost)."""
    from empbench.contract.registry import get_plugins

    system = get_plugins()
    for info in sorted(system.estimators.values(), key=lambda e: e.name):
        sim = "simulator" if info.needs_simulator else "experience"
        click.echo(f"{info.name:<18} {info.observation:<6} {sim:<10} [{info.plugin}]"
                   + ("  takes --encoder" if info.takes_encoder else ""))
        if info.description:
            click.echo(f"{'':<4}{info.description}")
        shown = [p for p in info.preset_info if show_all or p.tier == "recommended" or p.name == info.default_preset]
        for p in shown:
            default = " (default)" if p.name == info.default_preset else ""
            cost = f" Fit: {p.fit_cost}." if p.fit_cost else ""
            click.echo(f"{'':<4}{p.name}{default} [{p.tier}, estimates: {p.channel}] {p.purpose}.{cost}")
        hidden = len(info.preset_info) - len(shown)
        if hidden:
            click.echo(f"{'':<4}(+{hidden} more: --all)")
    if show_all:
        click.echo("\nencoders (empbench run ESTIMATOR ENV --encoder NAME):")
        for enc in sorted(system.encoders.values(), key=lambda e: e.name):
            click.echo(f"{enc.name:<18} {enc.observation:<6} [{enc.plugin}] {enc.description}")


# ---------------------------------------------------------------------------------------------- running
@main.command()
@click.argument("estimator")
@click.argument("env")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed for every random choice (>= 0).")
@click.option("--preset", default=None, help="Estimator preset (default: the estimator's own default).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("empbench-runs"), show_default=True,
              help="Folder that receives the run folder <run-id>/.")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda[:N] for learned estimators.")
@click.option("--leaderboard", type=click.Path(path_type=Path), default=None,
              help="Also write the result into LEADERBOARD/results/<env>/<estimator>/<preset>-seed<N>.json.")
@click.option("--horizon", type=int, default=None, help="Override the env's k (agent steps per action sequence).")
@click.option("--noise-std", type=float, default=None, help="Override the env's channel noise std (normalised "
              "state units).")
@click.option("--power", type=float, default=None, help="Override the env's action power P.")
@click.option("--timeout", type=float, default=None, help="Fail the run (with error.json) if fitting and "
              "evaluating take longer than this many seconds.")
@click.option("--threads", type=int, default=None, help="CPU threads the fit may use (default: the estimator's "
              "preset; the latent presets use 1, so that two runs share 2 cores). A speed setting: the latent "
              "presets on a fixed embedding or a PCA-started encoder give the same result for any value.")
@click.option("--encoder", default=None, help="NAME[:key=value,...]: a registered encoder, with its default settings "
              "updated with these, in place of the preset's (e.g. learned, or pca:d_z=16); estimators that take one. "
              "`empbench estimators --all` lists the encoders.")
@click.option("--metric", "shown", multiple=True, help="Print only this metric (repeatable; metrics.json always "
              "holds every metric). See `empbench metrics`.")
@click.option("--reference-budget", type=float, default=None, help="Refuse the run when the reference is estimated to "
              "take longer than this many seconds (default: 900; the estimate is printed before any work).")
@click.option("--no-reference", is_flag=True, help="Compute no reference and score nothing (for scenes whose "
              "reference cannot be afforded; the estimate is still evaluated, drawn and recorded).")
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
def run(estimator: str, env: str, seed: int, preset: str | None, out: Path, device: str,
        leaderboard: Path | None, horizon: int | None, noise_std: float | None, power: float | None,
        timeout: float | None, threads: int | None, encoder: str | None, shown: tuple[str, ...],
        reference_budget: float | None, no_reference: bool, no_progress: bool) -> None:
    """Fit ESTIMATOR on ENV, evaluate it on the env's grid and score it against the reference.

    Writes OUT/<run-id>/ with metrics.json, landscape.npz, landscape.png and run.rrd.
    """
    from empbench.contract.registry import get_plugins
    from empbench.running.runner import DEFAULT_REFERENCE_BUDGET, RunConfig, flat_metrics, score_lines
    from empbench.running.runner import run as do_run

    for name in shown:  # unknown names fail before any work, with suggestions
        get_plugins().metric(name)
    result = do_run(RunConfig(estimator=estimator, env=env, seed=seed, preset=preset, out=out, device=device,
                              progress=not no_progress, leaderboard=leaderboard, command=_command_line(),
                              horizon=horizon, noise_std=noise_std, power=power, timeout=timeout,
                              threads=threads, encoder=encoder, reference=not no_reference,
                              reference_budget=(DEFAULT_REFERENCE_BUDGET if reference_budget is None
                                                else reference_budget),
                              echo=lambda message: click.echo(message, err=True)))
    flat = flat_metrics(result.metrics)
    click.echo(f"run folder: {result.run_dir}")
    if leaderboard is not None and result.recorded is not None:
        from empbench.boards.leaderboard import regenerate_env

        tables = [p for p in regenerate_env(leaderboard, result.record.env_slug) if p.suffix == ".md"]
        click.echo(f"recorded: {result.recorded.path}; table: {', '.join(str(t) for t in tables)}")
        if result.recorded.replaced is not None:
            click.echo(f"  {result.recorded.describe()}", err=True)
    if not shown:
        for line in score_lines(result.metrics):  # the lines the README's first run shows
            click.echo(line)
    keys = ([k for k in flat if k in shown or k.startswith(tuple(f"{m}_" for m in shown))] if shown else
            ["fit_seconds", "eval_states_per_s", "env_transitions", "wall_seconds"])
    for key in keys:
        if isinstance(flat.get(key), (int, float)):
            click.echo(f"  {key:<18} {flat[key]:.4g}")
    if no_reference:
        click.echo("  no scores (--no-reference); the estimate is in landscape.npz and landscape.png")
    saturation = (result.metrics.get("reference", {}).get("bracket") or {}).get("message")
    if saturation:
        click.echo(f"  reference: {saturation}", err=True)
    click.echo("  (empowerment in nats)")
    if result.metrics.get("tier") == "smoke-test":
        click.echo(f"  note: preset {result.metrics['preset']!r} is a smoke test: it checks that the pipeline runs, "
                   "and its scores mean nothing", err=True)
    sim = result.metrics.get("simulation", {})
    if sim.get("unstable_rollouts"):
        click.echo(f"  simulation: {sim['unstable_rollouts']} of {sim['rollouts']} rollouts were unstable (MuJoCo "
                   f"reset them); {sim['states_dropped']} grid state(s) dropped from scoring", err=True)


@main.command()
@click.argument("env")
@click.option("--levels", type=int, default=None, help="Action levels per dimension (default: sized per scene).")
@click.option("--refine/--no-refine", default=True, show_default=True,
              help="Also compute with levels+1 on a coarser grid and report how much the landscape moves.")
@click.option("--no-progress", is_flag=True)
def reference(env: str, levels: int | None, refine: bool, no_progress: bool) -> None:
    """Compute (or show from the cache) the Blahut–Arimoto reference landscape of ENV."""
    import numpy as np

    from empbench.maths.channel import bracket_summary
    from empbench.running.runner import reference_estimator
    from empbench.sim.scenes import load_scene

    if levels is not None and levels < 2:
        raise EmpbenchError(f"--levels must be >= 2, got {levels}")
    scene = load_scene(env)
    grid = scene.grid()
    ref = reference_estimator(scene)
    ref.levels = levels = levels or ref.levels
    land = ref.landscape(grid, progress=not no_progress)
    m = grid.mask.ravel()
    v = land.value[m]
    click.echo(f"reference of {scene.name}: {int(m.sum())} grid states, {land.sequences} action sequences per state "
               f"({levels} levels), {'from cache' if land.cached else f'computed in {land.seconds:.1f} s'}")
    click.echo(f"  value  min {v.min():.3f}  mean {v.mean():.3f}  max {v.max():.3f} nats")
    bracket = bracket_summary(land.lower[m], land.upper[m], int(land.sequences))
    click.echo(f"  bounds mean lower {np.nanmean(land.lower):.3f}  mean upper {np.nanmean(land.upper):.3f} nats "
               "(Kolchinsky-Tracey, certified)")
    click.echo(f"  bracket width mean {bracket.mean_width:.3f}  max {bracket.max_width:.3f} nats; "
               f"{bracket.saturated} of {bracket.states} states saturated at ln M = {bracket.ln_m:.3f}")
    if bracket.message:
        click.echo(f"  note: {bracket.message}")
    i = int(np.nanargmax(land.value))
    click.echo(f"  argmax at {dict(zip(grid.labels, np.round(grid.points[i], 3).tolist()))}")
    if refine:
        click.echo(ref.refinement_report(progress=not no_progress))


@main.group()
def scene() -> None:
    """Scenes: draft the channel block of a model that has none."""


@scene.command("draft")
@click.argument("source")
@click.option("-o", "--out", type=click.Path(path_type=Path), default=None,
              help="Write the drafted MJCF to this file (default: print it).")
@click.option("--reference-budget", "budget", type=float, default=None,
              help="Seconds of reference computation the drafted grid and alphabet may cost (default: 60).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random-action rollouts.")
@click.option("--force", is_flag=True, help="Overwrite OUT if it exists.")
def draft(source: str, out: Path | None, budget: float | None, seed: int, force: bool) -> None:
    """Draft an empbench channel for SOURCE: gymnasium:ID, dmc:DOMAIN-TASK or an MJCF path.

    Prints every guess and its reason, then writes the model's MJCF with the commented channel block to OUT (or
    stdout). Read it, change what does not fit the task, and run it: `empbench run analytic OUT`.
    """
    from empbench.base import atomic
    from empbench.sim.draft import DEFAULT_BUDGET
    from empbench.sim.draft import draft as do_draft

    if out is not None and out.exists() and not force:
        raise EmpbenchError(f"{out} exists; pass --force to overwrite it, or another -o path")
    if budget is not None and not budget > 0:
        raise EmpbenchError(f"--reference-budget must be a number of seconds > 0, got {budget!r}")
    drafted = do_draft(source, budget=budget or DEFAULT_BUDGET, seed=seed)
    click.echo(f"drafted a channel for {source} (each field and why):", err=True)
    click.echo(drafted.summary(), err=True)
    if out is None:
        click.echo(drafted.mjcf(), nl=False)
        return
    atomic.write_text(out, drafted.mjcf())
    click.echo(f"wrote {out}; next: read it, then `empbench run analytic {out}`", err=True)


@main.command()
@click.option("--dir", "root", type=click.Path(path_type=Path), default=Path("leaderboards"), show_default=True)
def leaderboard(root: Path) -> None:
    """Regenerate <dir>/<env>.md, downstream.md and suite.md (with their figures) from the result files, and the
    score block of the README beside <dir> (between its markers, where it has them)."""
    from empbench.base.errors import writing
    from empbench.base.locks import folder_lock
    from empbench.boards.front_page import write_blocks
    from empbench.boards.leaderboard import regenerate
    from empbench.rl.leaderboard import regenerate_downstream
    from empbench.suite.board import regenerate_suite

    with writing("leaderboard"), folder_lock(root, purpose="regenerate the tables", what="leaderboard folder"):
        written = [*regenerate(root), *filter(None, [regenerate_downstream(root)]), *regenerate_suite(root)]
    readme = write_blocks(Path(root).resolve().parent / "README.md", root)  # its marked blocks, if any
    written += [readme] if readme is not None else []
    if not written:
        click.echo(f"no results under {root / 'results'}; run `empbench run ... --leaderboard {root}` first")
    for path in written:
        click.echo(f"wrote {path}")


@main.command()
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--web", is_flag=True, help="Serve the Rerun web viewer bundled with rerun-sdk instead of opening the "
              "native one (for machines without a display; see docs/viewing.md).")
@click.option("--host", default="127.0.0.1", show_default=True, help="With --web: the address both servers bind "
              "to. 0.0.0.0 exposes the recordings to the network.")
@click.option("--port", type=int, default=9090, show_default=True, help="With --web: the viewer page's port (0: a "
              "free one, printed).")
@click.option("--grpc-port", type=int, default=0, show_default=True, help="With --web: the port the recordings "
              "are served from (0: a free one, printed).")
def view(runs: tuple[Path, ...], web: bool, host: str, port: int, grpc_port: int) -> None:
    """Open RUNS (run folders, a sweep's output folder or .rrd files) in the Rerun viewer.

    One run opens as it is; several open side by side (one reference view per env, one estimate and error view per
    run). With --web the viewer is served to a browser; Ctrl-C or SIGTERM stops it.
    """
    from empbench.viewing.webview import view as do_view

    do_view(runs, web=web, host=host, port=port, grpc_port=grpc_port, echo=click.echo)


# ----------------------------------------------------------------- commands defined in their own packages
def _add_package_commands() -> None:
    from empbench.rl.cli import rl  # empowerment as intrinsic reward
    from empbench.suite.cli import suite  # the ladder of tasks with known empowerment
    from empbench.sweep.cli import sweep  # grids of runs, local or Ray
    from empbench.testing.scaffold import new_plugin  # scaffold an estimator plugin distribution

    for command in (rl, sweep, suite, new_plugin):
        main.add_command(command)


_add_package_commands()

if __name__ == "__main__":  # pragma: no cover
    main()
