"""``empbench run``: fit an estimator, evaluate it on the env's grid, score it against the reference, record.

The run folder's life cycle (staging, error.json, provenance) is :mod:`empbench.running.runs`'.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.deadline import deadline
from empbench.base.errors import EmpbenchError, writing
from empbench.contract.estimator import (
    EstimatorInfo,
    FitContext,
    GridLandscape,
    ReferenceProvider,
    ScoresItself,
    StateBatch,
    report_of,
)
from empbench.contract.registry import get_plugins
from empbench.contract.scene import Grid, Scene
from empbench.maths.channel import bracket_summary
from empbench.maths.metrics import (
    RESOLUTION,
    UNDEFINED,
    across_channels,
    affine_fit,
    collapsed,
    metric_values,
    region_means,
    score,
)
from empbench.running import names, provenance, runs
from empbench.running.encoders import EncoderService, parse_encoder
from empbench.running.records import Recorded, RowConflict, RunRecord, check_replaceable, record_into, thumbnail
from empbench.sim.scenes import load_scene
from empbench.viewing import style

EVAL_BATCH = 4096
PROFILE_COLOURS = {"estimate": style.ESTIMATE, "reference": style.BRACKET, "error": style.HIGHLIGHT}  # on dark
DEFAULT_REFERENCE_BUDGET = 900.0  # seconds a run's reference may take before it is refused (--reference-budget)


class EstimatorOutputError(EmpbenchError):
    """An estimator returned values of the wrong shape, non-finite values or negative empowerment."""


@dataclasses.dataclass
class RunConfig:
    """Everything that defines a run (the CLI's flags)."""

    estimator: str
    env: str
    seed: int = 0
    preset: str | None = None
    out: Path = runs.DEFAULT_OUT
    device: str = "cpu"
    progress: bool = True
    leaderboard: Path | None = None  # a leaderboards/ folder to also write results/<env>/<est>/... into
    reference_preset: str = "default"
    command: list[str] | None = None
    horizon: int | None = None  # channel overrides (None: the env's own declaration)
    noise_std: float | None = None
    power: float | None = None
    timeout: float | None = None  # seconds for fit + evaluation; past it the run fails with error.json
    threads: int | None = None  # CPU threads the fit may use (FitContext.threads; None: the estimator's own choice)
    encoder: str | None = None  # NAME[:key=value,...]: an encoder in place of the preset's (estimators that take one)
    reference: bool = True  # False: no reference, no scores (--no-reference)
    reference_budget: float = DEFAULT_REFERENCE_BUDGET  # the reference's estimated seconds past which it is refused
    echo: Callable[[str], None] | None = None  # where the run says what it is about to do (the CLI: stderr)

    def validate(self) -> None:
        """Reject out-of-range values before anything is written, naming the flag and the fix."""
        runs.check_seed(self.seed)
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise EmpbenchError(f"--device must be 'cpu' or 'cuda[:N]', got {self.device!r}")
        if self.horizon is not None:
            runs.check_whole("--horizon", self.horizon, unit="agent steps")
        for flag, value in (("--noise-std", self.noise_std), ("--power", self.power)):
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise EmpbenchError(f"{flag} must be a finite number > 0, got {value!r} (the channel needs "
                                    "positive noise and power for its capacity to be finite and non-trivial)")
        if self.threads is not None:
            runs.check_whole("--threads", self.threads, unit="CPU threads",
                             hint="leave it out to use the estimator's own setting")
        if not (isinstance(self.reference_budget, (int, float)) and self.reference_budget > 0):
            raise EmpbenchError(f"--reference-budget must be a number of seconds > 0, got {self.reference_budget!r}")
        if not self.reference and self.leaderboard is not None:
            raise EmpbenchError("a leaderboard row is a score, and --no-reference scores nothing; drop one of them")
        if self.timeout is not None and not (math.isfinite(self.timeout) and self.timeout > 0):
            raise EmpbenchError(f"--timeout must be a number of seconds > 0, got {self.timeout!r}")
        if self.leaderboard is not None and self.channel_overrides:
            raise EmpbenchError("leaderboard rows use each env's declared channel; drop --horizon/--noise-std/"
                                "--power, or run without --leaderboard")

    @property
    def channel_overrides(self) -> dict[str, float]:
        """The channel fields this run replaces, as Scene.with_channel takes them."""
        return {k: v for k, v in (("horizon", self.horizon), ("noise_std", self.noise_std),
                                  ("power", self.power)) if v is not None}


@dataclasses.dataclass
class RunResult:
    """A finished run: its folder, its record (what metrics.json holds), and the landscapes over the grid."""

    run_dir: Path
    record: RunRecord
    estimate: np.ndarray
    reference: np.ndarray | None  # None with --no-reference
    grid: Grid
    recorded: Recorded | None = None  # the leaderboard result file written, and the row it replaced, if any

    @property
    def metrics(self) -> dict[str, Any]:
        """metrics.json as a dict."""
        return self.record.to_json()


# -------------------------------------------------------------------------------------------- evaluation
def evaluate_grid(estimator: Any, info: EstimatorInfo, scene: Scene, grid: Grid, *,
                  progress: bool = False) -> tuple[np.ndarray, dict[str, float]]:
    """The estimate over the grid (NaN outside the mask), and timing figures. Validates the estimator's output."""
    from tqdm.auto import tqdm

    mask = grid.mask.ravel()
    states = grid.points[mask]
    seen = info.scene_for(scene)  # a state batch shows the estimator what it observes (empbench.contract.observed)
    values = np.full(mask.size, np.nan)
    out = np.empty(len(states))
    render_seconds = eval_seconds = 0.0
    from empbench.sim.envs import PixelRenderer

    with (PixelRenderer(scene) if info.observation == "pixels" else contextlib.nullcontext()) as renderer, \
            tqdm(total=len(states), desc=f"evaluate {info.name}", unit="state", disable=not progress,
                 leave=False) as bar:
        for lo in range(0, len(states), EVAL_BATCH):
            block = states[lo: lo + EVAL_BATCH]
            if renderer is not None:
                t0 = time.perf_counter()
                batch = StateBatch.from_pixels(scene, renderer.render(block))
                render_seconds += time.perf_counter() - t0
            else:
                batch = StateBatch.from_states(seen, block)
            t0 = time.perf_counter()
            unstable_before = scene.faults.unstable
            result = estimator.evaluate(batch)
            eval_seconds += time.perf_counter() - t0
            # NaN is legitimate only for states whose rollouts the simulator itself found unstable
            out[lo: lo + len(block)] = check_output(result, len(block), info.name,
                                                    allow_nan=scene.faults.unstable > unstable_before)
            bar.update(len(block))
    values[mask] = out
    timing = {"eval_seconds": eval_seconds, "render_seconds": render_seconds,
              "eval_states_per_s": len(states) / eval_seconds if eval_seconds > 0 else float("inf")}
    return values, timing


def check_output(result: Any, n: int, name: str, *, allow_nan: bool = False) -> np.ndarray:
    """Validate an estimator's evaluate() output: (n,) finite, >= 0 (tiny negative round-off is clipped).

    ``allow_nan`` admits NaN (never inf) for a batch in which the simulator reported unstable rollouts: those
    states are dropped from scoring and counted, not scored as numbers."""
    try:
        arr = np.asarray(result, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise EstimatorOutputError(f"estimator {name!r} returned something that is not an array of numbers: "
                                   f"{exc}") from exc
    if arr.shape != (n,):
        raise EstimatorOutputError(f"estimator {name!r} returned shape {arr.shape} for {n} states; evaluate() "
                                   f"must return one value per state, shape ({n},)")
    finite = np.isfinite(arr) | (allow_nan & np.isnan(arr))
    if not np.all(finite):
        raise EstimatorOutputError(f"estimator {name!r} returned {int(np.sum(~np.isfinite(arr)))} non-finite "
                                   "value(s); empowerment must be finite")
    if np.any(arr < -1e-9):  # NaN compares False
        raise EstimatorOutputError(f"estimator {name!r} returned negative empowerment (min {arr.min():.3g} nats); "
                                   "channel capacity is >= 0")
    return np.maximum(arr, 0.0)


def reference_estimator(scene: Scene, *, preset: str = "default") -> ReferenceProvider:
    """The estimator that declares the ``reference`` capability, built on ``scene`` (its alphabet checked now)."""
    ref = get_plugins().reference().build(scene, preset=preset, seed=0)
    if not isinstance(ref, ReferenceProvider):
        raise EmpbenchError(f"estimator {get_plugins().reference().name!r} declares the 'reference' capability but "
                            "lacks what it needs (landscape, refinement_report, levels)")
    return ref


def reference_for(scene: Scene, grid: Grid, *, preset: str = "default",
                  progress: bool = False) -> tuple[ReferenceProvider, GridLandscape]:
    """The reference landscape (values with certified bounds) of ``grid``, from the reference provider."""
    ref = reference_estimator(scene, preset=preset)
    return ref, ref.landscape(grid, progress=progress)


# ---------------------------------------------------------------------------------------------- the run
def plan(config: RunConfig) -> tuple[EstimatorInfo, str, Scene, Grid, ReferenceProvider | None]:
    """Everything of a run that is checked before any work: the estimator, its preset, the encoder, the scene (with
    the channel overrides), its grid and the reference (their resource checks). Raises naming the fault."""
    config.validate()
    info = get_plugins().estimator(config.estimator)
    preset = info.resolve_preset(config.preset)  # before anything is written
    if config.encoder:  # an unknown encoder or setting, or an estimator that takes none, is refused now
        name, settings = parse_encoder(config.encoder)
        if not info.takes_encoder:
            raise EmpbenchError(f"estimator {info.name!r} takes no encoder (it reads the {info.observation} "
                                "directly); drop --encoder, or pick one that does (`empbench estimators --all`)")
        encoder_info = get_plugins().encoder(name)
        encoder_info.resolve(settings)
        if encoder_info.observation != info.observation:
            raise EmpbenchError(f"encoder {name!r} reads {encoder_info.observation}; estimator {info.name!r} observes "
                                f"{info.observation}")
    say = config.echo or (lambda _message: None)
    scene = load_scene(config.env).with_channel(**config.channel_overrides)
    if scene.drafted_mjcf is not None:
        say(f"{config.env} declares no empowerment channel: using a drafted one (`empbench scene draft "
            f"{config.env}` prints every field and why); the run folder keeps it as scene.xml")
    grid = scene.grid()  # resource checks (grid states, the reference's alphabet and memory) before any work
    reference: ReferenceProvider | None = None
    if config.reference:
        reference = reference_estimator(scene, preset=config.reference_preset)
    elif info.capabilities and "reference" in info.capabilities:
        raise EmpbenchError(f"estimator {info.name!r} is the reference; --no-reference would leave it nothing to do")
    else:
        say("--no-reference: the reference is not computed and the run scores nothing")
    return info, preset, scene, grid, reference


def run(config: RunConfig) -> RunResult:
    """Run one estimator on one env end to end (see module docstring)."""
    info, preset, scene, grid, reference = plan(config)
    say = config.echo or (lambda _message: None)
    if config.leaderboard is not None:  # checked now, not after minutes of training
        runs.check_writable(Path(config.leaderboard) / "results", "--leaderboard")
        planned = planned_row(config, info, preset, scene, grid, reference)
        check_replaceable(Path(config.leaderboard), RunRecord.from_json(planned).path(Path(config.leaderboard)),
                          planned, RunRecord.KIND)
    if reference is not None:  # after the checks that cost nothing: this one computes a state
        runs.check_writable(Path(config.out), "--out")
        check_reference_cost(reference, grid, config.reference_budget, say)
    command = config.command or sys.argv
    with runs.staged(config.out, f"{info.name}-{names.env_slug(config.env)}-{preset}-seed{config.seed}",
                     description=f"{info.name} on {config.env}, preset {preset}, seed {config.seed}",
                     error_fields={"estimator": info.name, "plugin": info.plugin, "env": config.env,
                                   "seed": config.seed, "preset": preset}, command=command) as staged:
        result = _run_stages(config, info, preset, scene, grid, reference, staged, time.perf_counter())
    result.run_dir = result.record.source = staged.dir
    if config.leaderboard is not None:
        result.recorded = record_run(Path(config.leaderboard), result.record)
    return result


def check_reference_cost(reference: ReferenceProvider, grid: Grid, budget: float, say: Callable[[str], None]) -> None:
    """Say what the reference will cost (states x sequences x the measured seconds of one state), and refuse it,
    with the ways to make it smaller, when that is over ``budget`` seconds."""
    cost = reference.cost_estimate(grid)
    if cost.cached:
        say(f"reference: {cost.states} states x {cost.sequences} sequences, read from the cache")
        return
    say(f"reference: {cost.states} states x {cost.sequences} action sequences x {cost.per_state:.2g} s a state "
        f"(measured now): about {cost.seconds:.0f} s")
    if cost.seconds > budget:
        raise EmpbenchError(
            f"the reference would take about {cost.seconds:.0f} s ({cost.states} states x {cost.per_state:.2g} s), "
            f"over --reference-budget {budget:g} s; make it smaller: fewer levels (empbench:alphabet_levels 2), a held "
            "alphabet (empbench:alphabet_hold 2 or more), or fewer grid states (empbench:grid_shape); or pass a "
            "larger --reference-budget, or --no-reference to score nothing")


def record_run(board: Path, record: RunRecord) -> Recorded:
    """Record a finished run into the leaderboard folder ``board`` (:func:`empbench.running.records.record_into`); a
    write fault or a conflicting row says that the run folder itself is complete."""
    complete = f"the run itself is complete in {record.source}"
    try:
        with writing("record", hint="pass --leaderboard a folder on another file system", note=complete):
            return record_into(board, record)
    except RowConflict as exc:
        raise RowConflict(f"{exc}; {complete}") from None


def planned_row(config: RunConfig, info: EstimatorInfo, preset: str, scene: Scene, grid: Grid,
                reference: ReferenceProvider | None) -> dict[str, Any]:
    """What a run's result file will say of its settings, as far as they are known before the run (the encoder of a
    preset that picks its own is known only after the fit)."""
    row: dict[str, Any] = {
        "run_id": "(planned)", "estimator": info.name, "env": config.env, "env_slug": names.env_slug(config.env),
        "seed": config.seed, "preset": preset, "scene_hash": scene.content_hash, "estimates": info.channel(preset),
        "device": config.device, "units": "nats", "grid": {"shape": list(grid.shape)},
        "reference": ({"preset": config.reference_preset, "levels": int(reference.levels)} if reference is not None
                      else {"computed": False, "why": "--no-reference"}),
        "metrics": {}, "cost": {}, "provenance": {}}
    if config.encoder:
        row["encoder"] = parse_encoder(config.encoder)[0]
    return row


def _run_stages(config: RunConfig, info: EstimatorInfo, preset: str, scene: Scene, grid: Grid,
                reference_estimator: ReferenceProvider | None,
                staged: runs.StagedRun, started: float) -> RunResult:
    staging, recording = staged.dir, staged.recording
    runs.seed_everything(config.seed)
    staged.stage = "build"
    # the scene as this estimator observes it (empbench.contract.observed); one for build and fit
    seen = info.scene_for(scene)
    encoder, encoder_settings = parse_encoder(config.encoder) if config.encoder else (None, {})
    estimator = info.build(seen, preset=preset, seed=config.seed, device=config.device, encoder=encoder,
                           encoder_settings=encoder_settings)
    encoders = EncoderService()
    work_dir = staging / "work"
    context = FitContext(scene=seen, seed=config.seed, device=config.device, work_dir=work_dir,
                         recorder=recording, progress=config.progress, threads=config.threads, encoders=encoders)
    work_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    staged.stage = "fit"
    with deadline(config.timeout, f"fit of estimator {info.name!r} on {config.env!r}"):
        estimator.fit(context)
    context.shared.clear()  # the fit's data sets (possibly GBs of frames) are not needed to evaluate
    recording.flush()  # the training curves survive whatever happens next
    fit_seconds = time.perf_counter() - t0

    t0 = time.perf_counter()
    staged.stage = "evaluate"
    # the timeout covers the estimator's own work: fit above, and here what is left of it for evaluation
    left = None if config.timeout is None else max(config.timeout - fit_seconds, 1e-3)
    what = (f"evaluation of estimator {info.name!r} on {config.env!r} (--timeout {config.timeout:g} s in all)"
            if config.timeout is not None else "")
    if isinstance(estimator, ScoresItself):  # the reference scores itself from its own (cached) landscape
        with deadline(left, what):
            land = estimator.landscape(grid, progress=config.progress)
        estimate = land.value
        timing = {"eval_seconds": land.seconds, "render_seconds": 0.0,
                  "eval_states_per_s": float(grid.mask.sum()) / land.seconds if land.seconds > 0 else float("inf")}
    else:
        with deadline(left, what):
            estimate, timing = evaluate_grid(estimator, info, scene, grid, progress=config.progress)
        land = None
        if reference_estimator is not None:
            staged.stage = "reference"
            land = reference_estimator.landscape(grid, progress=config.progress)
    reference = land.value if land is not None else None
    stage_eval = time.perf_counter() - t0
    staged.stage = "score"

    # states the simulator could not roll out faithfully (NaN in the estimate or the reference) are dropped
    valid = grid.mask & np.isfinite(estimate).reshape(grid.shape)
    if reference is not None:
        valid &= np.isfinite(reference).reshape(grid.shape)
    dropped = int(grid.mask.sum() - valid.sum())
    if not valid.any():
        raise EmpbenchError(f"every grid state of {config.env!r} was dropped as numerically unstable "
                            f"({scene.faults.unstable} unstable rollouts); check the scene's timestep and contacts")
    scored_grid = dataclasses.replace(grid, mask=valid)
    truth_channel = reference_channel(config.reference_preset)
    scores = (score(estimate, reference, scored_grid, scene, estimate_channel=info.channel(preset),
                    truth_channel=truth_channel, bracket=(land.lower, land.upper))
              if land is not None and reference is not None else {})
    report = report_of(estimator)
    transitions = context.transitions + int(report.pop("eval_transitions", 0))
    metrics: dict[str, Any] = {
        "run_id": staged.run_id, "estimator": info.name, "plugin": info.plugin, "observation": info.observation,
        "needs_simulator": info.needs_simulator, "env": config.env, "env_slug": names.env_slug(config.env),
        "scene_hash": scene.content_hash,
        "seed": config.seed, "preset": preset, "tier": info.preset(preset).tier, "estimates": info.channel(preset),
        "encoder": next((u["encoder"] for u in encoders.used), None), "device": config.device, "units": "nats",
        "metrics": scores,
        "region_means": {"estimate": region_means(estimate, scored_grid, scene),
                         **({"reference": region_means(reference, scored_grid, scene)} if reference is not None
                            else {})},
        "simulation": {**scene.faults.as_dict(), "states_dropped": dropped,
                       "states_scored": int(valid.sum())},
        "reference": _reference_block(config.reference_preset, land, truth_channel),
        "estimate_range": [float(np.nanmin(estimate)), float(np.nanmax(estimate))],
        "collapsed": collapsed(estimate[valid.ravel()], None if reference is None else reference[valid.ravel()]),
        "cost": {"fit_seconds": fit_seconds, "env_transitions": transitions, "peak_rss_mb": provenance.peak_rss_mb(),
                 "encoders": encoders.used,
                 **timing, "evaluate_and_reference_seconds": stage_eval},
        "estimator_report": report,
        "grid": {"shape": list(grid.shape), "labels": list(grid.labels), "states": int(grid.mask.sum())},
        "landscape": thumbnail(estimate, grid.axes, grid.labels),  # the leaderboard's gallery thumbnail
        "channel": scene.spec.as_dict(),
        "channel_overrides": config.channel_overrides,
        "provenance": provenance.provenance(config.command or sys.argv, threads=config.threads),
    }
    if scene.drafted_mjcf is not None:  # the channel this run used, to read, edit and run again
        atomic.write_text(staging / "scene.xml", scene.drafted_mjcf)
        metrics["scene"] = {"drafted_from": config.env, "file": "scene.xml"}
    metrics["cost"]["wall_seconds"] = time.perf_counter() - started

    arrays = {"estimate": estimate.reshape(grid.shape)}
    panels = {"estimate": estimate}
    if land is not None and reference is not None:
        fitted = np.full_like(estimate, np.nan)
        m = valid.ravel()
        fitted[m] = affine_fit(estimate[m], reference[m])
        error = fitted - reference
        arrays.update(reference=reference.reshape(grid.shape), reference_lower=land.lower.reshape(grid.shape),
                      reference_upper=land.upper.reshape(grid.shape), error_affine=error.reshape(grid.shape))
        panels.update(reference=reference, error=error)
    atomic.write_npz(staging / "landscape.npz", axes_names=np.array(grid.labels),
                     **{f"axis_{i}": a for i, a in enumerate(grid.axes)}, mask=grid.mask, scored=valid, **arrays)
    from empbench.viewing.figures import landscape_figure

    rho = scores.get("spearman")
    told = ("not scored (--no-reference)" if reference is None else
            f"Spearman {rho:.3f}" if rho is not None and np.isfinite(rho) else "Spearman undefined")
    if metrics["collapsed"]:
        told += ", collapsed"
    figure = landscape_figure(scored_grid, panels, units=scene.state_units,
                              bracket=(land.lower, land.upper) if land is not None else None,
                              title=f"{info.name} ({preset}, seed {config.seed}) on {config.env}: {told}")
    for fmt, data in figure.items():
        atomic.write_bytes(staging / f"landscape.{fmt}", data)
    _record(recording, scored_grid, panels, metrics, scene.state_units)
    record = RunRecord.from_json(metrics, source=staging)
    atomic.write_json(staging / "metrics.json", record.to_json())
    return RunResult(staging, record, estimate, reference, grid)


def reference_channel(preset: str = "default") -> str:
    """The channel the reference's landscape is the capacity of: a run's truth (its ``reference.channel``)."""
    return get_plugins().reference().channel(preset)


def _reference_block(preset: str, land: GridLandscape | None, channel: str) -> dict[str, Any]:
    if land is None:
        return {"computed": False, "why": "--no-reference"}
    return {"preset": preset, "channel": channel, "levels": int(land.levels),
            "sequences_per_state": int(land.sequences),
            "cached": bool(land.cached), "seconds": float(land.seconds),
            "mean_bound_gap": float(np.nanmean(land.upper - land.lower)),
            "bracket": bracket_summary(land.lower, land.upper, int(land.sequences)).to_json(),
            "value_range": [float(np.nanmin(land.value)), float(np.nanmax(land.value))]}


def score_lines(metrics: dict[str, Any]) -> list[str]:
    """The headline scores of a metrics.json as ``empbench run`` prints them (name, value to 4 digits, or
    ``undefined`` with the reason), and a line for a collapsed estimate."""
    flat = flat_metrics(metrics)
    why = metrics["metrics"].get(UNDEFINED, {})
    lines = []
    for m in get_plugins().headline():
        if m.name in why:  # an absolute error across channels in two words (metrics.json keeps the reason)
            told = "other channel" if across_channels(why[m.name]) else why[m.name]
            lines.append(f"  {m.name:<18} undefined: {told}")
        elif isinstance(flat.get(m.name), (int, float)):
            lines.append(f"  {m.name:<18} {flat[m.name]:.4g}")
    if metrics.get("collapsed"):
        lines.append(f"  collapsed: the estimate is 0, or the same, everywhere (within {RESOLUTION:g} nats)")
    return lines


def flat_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    """The numeric headline and cost figures of a metrics.json, flattened for tables and recordings (undefined
    metrics left out)."""
    flat = {k: v for k, v in metric_values(metrics["metrics"]).items() if v is not None}
    for k in ("fit_seconds", "env_transitions", "eval_states_per_s", "peak_rss_mb", "wall_seconds"):
        if k in metrics["cost"]:
            flat[k] = metrics["cost"][k]
    return flat


def _record(recording: Any, grid: Grid, panels: dict[str, np.ndarray], metrics: dict[str, Any],
            units: tuple[str, ...]) -> None:
    varying = grid.varying
    if len(varying) == 1:
        i = varying[0]
        for name, values in panels.items():
            recording.log_profile(name, grid.axes[i], values.ravel(), label=grid.labels[i], unit=units[i],
                                  mask=grid.mask.ravel(), colour=PROFILE_COLOURS.get(name, style.ESTIMATE))
    if len(varying) == 2:
        axes = (grid.axes[varying[0]], grid.axes[varying[1]])
        labels = (grid.labels[varying[0]], grid.labels[varying[1]])
        shape2 = (len(axes[0]), len(axes[1]))
        mask = grid.mask.reshape(shape2)
        for name, values in panels.items():
            recording.log_landscape(name, values.reshape(shape2), axes=axes, labels=labels, mask=mask,
                                    signed=name == "error")
    recording.log_metrics(flat_metrics(metrics))
    recording.log_text(json.dumps({k: metrics[k] for k in ("estimator", "env", "seed", "preset")}))
