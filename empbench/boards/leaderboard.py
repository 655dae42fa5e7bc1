"""Leaderboards: one JSON result per run under ``leaderboards/results/<env>/<estimator>/<preset>-seed<N>.json``,
and ``leaderboards/<env>.md`` generated from those files alone (mean ± std over seeds, every metric, provenance),
with its figures (:mod:`empbench.boards.figures`). Every table reads :class:`~empbench.running.records.RunRecord`.

Regenerating from the committed results must reproduce the committed tables byte for byte, so the tables
contain nothing that is not in the result files (no dates of generation, no machine state).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.errors import writing
from empbench.base.locks import folder_lock
from empbench.boards.figures import figure_links, write_env_figures
from empbench.boards.scores import Truth, judged_metrics, row_collapsed, truth_of
from empbench.maths.metrics import UNDEFINED, across_channels, defined_summary, metric_of
from empbench.running.cells import sweep_command
from empbench.running.records import RunRecord, read_all, run_records

DEFAULT_DIR = Path("leaderboards")
COST = ("fit_seconds", "env_transitions", "eval_states_per_s", "peak_rss_mb", "wall_seconds")


def _number(value: Any, missing: float = float("nan")) -> float:
    """A table cell's number: ``missing`` for an absent or undefined (None) value."""
    return missing if value is None else float(value)


def mean_std(values: list[float | None], *, unit: str = "seeds") -> str:
    """Mean ± sample std of the defined values (None: undefined, left out), with the count where some are left out:
    ``0.840 ± 0.010 (2 of 3 seeds)``; ``undefined`` where none is defined; ``—`` for no values."""
    if not values:
        return "—"
    mean, std, kept, total = defined_summary(values)
    if mean is None:
        return "undefined" if any(v is None for v in values) else "—"
    digits = 3 if abs(mean) < 100 else 0
    text = f"{mean:.{digits}f}" + (f" ± {std:.{digits}f}" if std is not None else "")
    return text + (f" ({kept} of {total} {unit})" if kept < total else "")


def _judged(results: list[RunRecord], truth: Truth) -> dict[int, dict[str, Any]]:
    return {id(r): judged_metrics(r, truth) for r in results}


def _cell(rs: list[RunRecord], judged: dict[int, dict[str, Any]], metric: str) -> str:
    """A metric's cell: mean ± std of its defined seeds; ``other channel`` where every seed's is an absolute error
    across channels."""
    blocks = [judged[id(r)] for r in rs if metric in judged[id(r)]]
    if blocks and all(across_channels(b[UNDEFINED].get(metric)) for b in blocks):
        return "other channel"
    return mean_std([b[metric] for b in blocks])


def _collapse_note(rs: list[RunRecord]) -> str:
    flagged = sum(row_collapsed(r) for r in rs)
    if not flagged:
        return ""
    return " (collapsed)" if flagged == len(rs) else f" (collapsed: {flagged} of {len(rs)} seeds)"


def _absolute(metric: str) -> bool:
    from empbench.contract.registry import get_plugins

    metrics = get_plugins().metrics
    owner = metric_of(metric, metrics)
    return owner is not None and bool(metrics[owner].needs.absolute)


def _truth_channel(refs: list[RunRecord]) -> str:
    return next((str(r.reference["channel"]) for r in refs if (r.reference or {}).get("channel")), "alphabet")


def _truth_line(refs: list[RunRecord]) -> str:
    r = refs[0]
    ref = r.reference or {}
    lo, hi = ref.get("value_range") or (float("nan"), float("nan"))
    gap = ref.get("mean_bound_gap")
    gap_text = f", mean certified bracket width {gap:.3f} nats" if gap is not None else ""
    return (f"The truth is the reference ({r.estimator}, preset {r.preset}, {ref.get('levels')} levels, the "
            f"{ref.get('channel') or 'alphabet'} channel): its point values span [{lo:.3f}, {hi:.3f}] nats{gap_text}. "
            "It is listed as the truth, not scored against itself.")


def _undefined_lines(ordered: list[tuple[tuple[str, str], list[RunRecord]]], judged: dict[int, dict[str, Any]],
                     metric_names: list[str]) -> list[str]:
    """One line per reason a metric is undefined (absolute errors across channels aside): the metrics, and the rows
    (with how many of their seeds) where it is undefined for that reason."""
    where: dict[tuple[str, tuple[str, ...]], list[str]] = defaultdict(list)
    for (est, preset), rs in ordered:
        per_reason: dict[tuple[str, tuple[str, ...]], int] = defaultdict(int)
        for r in rs:
            by_reason: dict[str, list[str]] = defaultdict(list)
            for key, why in judged[id(r)][UNDEFINED].items():
                if key in metric_names and not across_channels(why):
                    by_reason[why].append(key)
            for why, keys in by_reason.items():
                per_reason[(why, tuple(m for m in metric_names if m in keys))] += 1
        for key, count in per_reason.items():
            where[key].append(f"{est} ({preset})" + (f" {count} of {len(rs)} seeds" if count < len(rs) else ""))
    everyone = len(ordered)
    return [f"- {', '.join(names)}: {why}; " + ("every row" if len(rows) == everyone else "; ".join(rows))
            for (why, names), rows in sorted(where.items())]


def render_env_table(env_slug: str, results: list[RunRecord], *, reference_name: str | None = None) -> str:
    """The Markdown leaderboard of one env (``reference_name``: the reference provider, whose rows are the truth;
    default: the registered one)."""
    from empbench.contract.registry import get_plugins

    if reference_name is None:
        reference_name = get_plugins().reference().name
    truth = truth_of(results, reference_name)
    judged = _judged(results, truth)
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in results:
        groups[(r.estimator, r.preset)].append(r)
    registered = get_plugins().headline()
    seen = {k for r in results for k in judged[id(r)] if k != UNDEFINED}
    metric_names = [m.name for m in registered if m.name in seen]
    metric_names += sorted(seen - set(metric_names))
    direction = {m.name: m.higher_is_better for m in registered if m.name in seen}
    rank = next((m for m in metric_names if direction.get(m) is not None), metric_names[0])
    sign = -1 if direction.get(rank, True) else 1

    def names(better: bool | None) -> str:
        return ", ".join(m for m, d in direction.items() if d is better) or "none"
    env = results[0].env
    lines = [
        f"# Leaderboard: {env}",
        "",
        "Generated by `empbench leaderboard` from `leaderboards/results/"
        f"{env_slug}/*/*.json`; do not edit by hand. Every row is mean ± sample std over the seeds listed, "
        "scored against the Blahut–Arimoto reference landscape on the env's grid. Empowerment in nats. "
        f"Higher is better for {names(True)}; lower for {names(False)}; no direction for {names(None)} (see "
        f"`empbench metrics`). Rows are ranked by {rank}. A score is `undefined` where it does not exist (a "
        "constant landscape, ties at the top, an absolute error across channels: see `empbench metrics`); a mean "
        "leaves undefined seeds out and says how many it kept. An estimate that is the same everywhere is flagged "
        "`(collapsed)`.",
        "",
        "Reproduce this table (every row, then the table itself): "
        f"`{sweep_command(env, [(r.estimator, r.preset, r.seed) for r in results])}`. "
        f"One row: `empbench run ESTIMATOR {env} --preset PRESET --seed N --leaderboard leaderboards`, "
        "then `empbench leaderboard`.",
        "",
        *figure_links(env_slug),
        "## Accuracy",
        "",
        "| estimator | preset | seeds | " + " | ".join(metric_names) + " |",
        "|---|---|---|" + "---|" * len(metric_names),
    ]
    def rank_key(kv: tuple[tuple[str, str], list[RunRecord]]) -> tuple[int, float]:
        if kv[0][0] == reference_name:
            return (0, 0.0)
        mean = defined_summary([judged[id(r)].get(rank) for r in kv[1]])[0]
        return (1, sign * (mean if mean is not None else -sign * np.inf))
    ordered = sorted(groups.items(), key=rank_key)
    for (est, preset), rs in ordered:
        seeds = ",".join(str(r.seed) for r in sorted(rs, key=lambda r: r.seed))
        if est == reference_name:
            lines.append(f"| {est} (the truth) | {preset} | {seeds} | " + " | ".join(["truth"] * len(metric_names))
                         + " |")
            continue
        cells = [_cell(rs, judged, m) for m in metric_names]
        lines.append(f"| {est}{_collapse_note(rs)} | {preset} | {seeds} | " + " | ".join(cells) + " |")
    refs = [r for r in results if r.estimator == reference_name]
    if refs:
        lines += ["", _truth_line(refs)]
    undefined = _undefined_lines([kv for kv in ordered if kv[0][0] != reference_name], judged, metric_names)
    lines += ["", "`other channel`: an absolute error (" + ", ".join(m for m in metric_names if _absolute(m)) + ") is "
              f"shown only for an estimator of the truth's channel ({_truth_channel(refs)}); ranks against any."]
    if undefined:
        lines += ["", "Undefined scores (left out of the means above):", "", *undefined]
    lines += ["", "## Cost", "", "| estimator | preset | " + " | ".join(COST) + " | reference levels |",
              "|---|---|" + "---|" * (len(COST) + 1)]
    for (est, preset), rs in ordered:
        cells = [mean_std([_number(r.cost.get(c)) for r in rs]) for c in COST]
        levels = sorted({str(r.reference["levels"]) for r in rs})
        lines.append(f"| {est} | {preset} | " + " | ".join(cells) + f" | {','.join(levels)} |")
    region_names = sorted({k for r in results for k in (r.region_means or {}).get("estimate", {})})
    if region_names:
        lines += ["", "## Region means (estimate / reference, nats)", "",
                  "| estimator | preset | " + " | ".join(region_names) + " |",
                  "|---|---|" + "---|" * len(region_names)]
        for (est, preset), rs in ordered:
            cells = []
            for name in region_names:
                e = mean_std([_number((r.region_means or {}).get("estimate", {}).get(name)) for r in rs])
                f = mean_std([_number((r.region_means or {}).get("reference", {}).get(name)) for r in rs])
                cells.append(f"{e} / {f}")
            lines.append(f"| {est} | {preset} | " + " | ".join(cells) + " |")
    lines += ["", "## Provenance", "", "| estimator | preset | seed | command | git commit | versions | hardware |",
              "|---|---|---|---|---|---|---|"]
    for (est, preset), rs in ordered:
        for r in sorted(rs, key=lambda r: r.seed):
            p = r.provenance
            v = p["versions"]
            versions = ", ".join(f"{k} {v[k]}" for k in ("empbench", "mujoco", "torch", "numpy") if k in v)
            hw = p["hardware"]
            hardware = f"{hw.get('cpu')} ×{hw.get('cpu_count')}" + (f", {hw['gpu']}" if hw.get("gpu") else "")
            command = " ".join(p["command"]).replace("|", "\\|")
            commit = str(p.get("git_commit"))
            commit = commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")
            lines.append(f"| {est} | {preset} | {r.seed} | `{command}` | {commit} | "
                         f"{versions} | {hardware} |")
    return "\n".join(lines) + "\n"


def regenerate(root: Path = DEFAULT_DIR, *, envs: Iterable[str] | None = None) -> list[Path]:
    """Rewrite every ``<env>.md`` and its figures (or those of the env slugs ``envs``) from the accuracy result files;
    returns the paths written (``downstream.md`` is :func:`empbench.rl.leaderboard.regenerate_downstream`'s).

    Under the folder's lock (:mod:`empbench.base.locks`), the result files read inside it: a table is never written
    from fewer results than were recorded before it."""
    from empbench.contract.registry import get_plugins

    root = Path(root)
    with folder_lock(root, purpose="regenerate the tables", what="leaderboard folder"):
        if envs is None:
            records = run_records(root)
        else:
            files = sorted(p for slug in set(envs) for p in (root / "results" / slug).glob("*/*.json"))
            records = read_all(files, RunRecord)
        by_env: dict[str, list[RunRecord]] = defaultdict(list)
        for r in records:
            by_env[r.env_slug].append(r)
        reference = get_plugins().reference().name
        written = []
        for slug, results in sorted(by_env.items()):
            written.append(atomic.write_text(root / f"{slug}.md",
                                             render_env_table(slug, results, reference_name=reference)))
            written += write_env_figures(root, slug, results, reference=reference)  # <env>.png, -landscapes.png
    return written


def regenerate_env(root: Path, env_slug: str) -> list[Path]:
    """After a run recorded into ``root``: regenerate its env's table and figures (under the folder's lock, as
    :func:`regenerate`); a write fault says that the run and its result file are complete."""
    with writing("leaderboard", note=f"the run and its result file are complete; regenerate the tables with "
                                     f"`empbench leaderboard --dir {root}`"):
        return regenerate(root, envs=[env_slug])
