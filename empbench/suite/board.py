"""``leaderboards/suite.md`` and ``leaderboards/suite.png`` (with ``suite.pdf`` beside it), generated from the suite
result files alone.

Regenerating from the committed files reproduces them byte for byte (no dates, no machine state; the figures are
written by :func:`empbench.viewing.style.encode`, without software or date metadata).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.maths.metrics import UNDEFINED, across_channels, defined_summary
from empbench.running.records import SuiteRecord, suite_records
from empbench.suite.results import rescore
from empbench.suite.tasks import FAMILIES, all_tasks
from empbench.viewing import style

TABLE = "suite.md"
FIGURE = "suite.png"
MATRIX_FAMILIES = FAMILIES
PANELS_PER_ROW = 2  # the figure wraps its one panel per family into rows of this many (readable at a column)


def _num(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    x = float(x)
    if x != 0 and abs(x) < 10 ** -digits:
        return f"{x:.1e}"
    return f"{x:.{digits}f}"


def _mean(values: list[Any]) -> float | None:
    return defined_summary(values)[0]


def _shown(values: list[Any], digits: int = 3, unit: str = "seeds") -> str:
    """The mean of the defined values, ``undefined`` where none is, and the count where some are left out."""
    mean, _, kept, total = defined_summary(values)
    if mean is None:
        return "undefined" if values else "—"
    return _num(mean, digits) + (f" ({kept} of {total} {unit})" if kept < total else "")


def _group(results: list[SuiteRecord]) -> dict[tuple[str, str, str], list[SuiteRecord]]:
    groups: dict[tuple[str, str, str], list[SuiteRecord]] = defaultdict(list)
    for r in results:
        groups[(r.task, r.estimator, r.preset)].append(r)
    return groups


def _order(task: str) -> int:
    names = list(all_tasks())
    return names.index(task) if task in names else len(names)


def _seeds(rs: list[SuiteRecord]) -> str:
    return ",".join(str(r.seed) for r in sorted(rs, key=lambda r: r.seed))


def _bracket(r: SuiteRecord) -> str:
    ref = r.reference
    return f"[{_num(min(ref['lower']))}, {_num(max(ref['upper']))}]"


def _limit(ref: dict) -> str:
    """What bounds a reference row's bracket: ``alphabet (ln M, n/N states)`` where states saturate at ln M
    (:func:`empbench.maths.channel.bracket_summary`), else ``channel``; ``—`` for a row recorded without it."""
    b = ref.get("bracket")
    if not b:
        return "—"
    if not b["saturated"]:
        return "channel"
    return f"alphabet (ln M = {_num(b['ln_m'])}, {b['saturated']}/{b['states']} states)"


def truth_label(r: SuiteRecord) -> str:
    """How a task's truth is named: its value (flat), or the reference with its certified bracket (landscape: only
    the bracket is certified; the point values inside it are what ranks are scored against)."""
    tr = r.truth
    if tr["flat"]:
        return _num(tr["value"], 6)
    return (f"reference (certified bracket {_bracket(r)}; point values "
            f"{_num(min(tr['values']))}–{_num(max(tr['values']))})")


def _collapsed(rs: list[SuiteRecord], scores: dict[int, dict[str, Any]]) -> str:
    flagged = sum(bool(scores[id(r)].get("collapsed")) for r in rs)
    if not flagged:
        return ""
    return " (collapsed)" if flagged == len(rs) else f" (collapsed: {flagged} of {len(rs)} seeds)"


def _absolute_cell(rs: list[SuiteRecord], scores: dict[int, dict[str, Any]], name: str, digits: int) -> str:
    """An absolute score's cell: ``·`` across channels, else the mean of its defined seeds."""
    blocks = [scores[id(r)] for r in rs]
    if all(across_channels(b[UNDEFINED].get(name)) for b in blocks):
        return "·"
    return _shown([b.get(name) for b in blocks], digits)


def median_abs_error(rs: list[SuiteRecord], scores: dict[int, dict[str, Any]]) -> float | None:
    """The median over the flat tasks of ``rs`` of each task's mean |error_nats| over its seeds, of the tasks where it
    is defined (None where none is): a family's summary that one task far off does not set."""
    per_task: dict[str, list[Any]] = defaultdict(list)
    for r in rs:
        if r.truth["flat"]:
            per_task[r.task].append(None if (v := scores[id(r)].get("error_nats")) is None else abs(v))
    means = [m for values in per_task.values() if (m := _mean(values)) is not None]
    return float(np.median(means)) if means else None


def render_table(results: list[SuiteRecord], *, reference_name: str = "") -> str:
    """The Markdown of ``suite.md`` (``reference_name``: the reference provider, whose row gives each task's bracket
    first and, on landscape tasks, is the truth itself). Every score is computed again from the files with the rules
    of :mod:`empbench.maths.metrics`."""
    groups = _group(results)
    scores = {id(r): rescore(r) for r in results}
    keys = sorted(groups, key=lambda k: (_order(k[0]), k[1], k[2]))
    estimators = sorted({(k[1], k[2]) for k in keys})
    tasks = sorted({k[0] for k in keys}, key=_order)
    first = {t: groups[next(k for k in keys if k[0] == t)][0] for t in tasks}
    # the row whose reference block gives a task's bracket: the reference's own where it has one (every run computes
    # the reference, but a row recorded before the reference's last re-run holds that run's bracket)
    bracketed = {t: sorted((r for (tt, _, _), rs in groups.items() if tt == t for r in rs),
                           key=lambda r: (r.estimator != reference_name, r.estimator, r.seed))[0] for t in tasks}
    names = ", ".join(sorted({e for e, _ in estimators}))

    def is_truth(task: str, estimator: str) -> bool:  # the reference's own rows on a landscape task
        return estimator == reference_name and not first[task].truth["flat"]
    lines = [
        "# Suite: tasks with known empowerment",
        "",
        "Generated by `empbench suite` (or `empbench leaderboard`) from `leaderboards/suite/results/*/*/*.json`; do "
        "not edit by hand. Empowerment in nats. Each task declares which channel its truth belongs to: `gaussian` "
        "(input power P, closed-form water-filling on the exact k-step matrix) or `alphabet` (the declared discrete "
        "action alphabet: Blahut-Arimoto in numpy on closed-form means for flat tasks; on landscape tasks the "
        "reference, of which only the bracket is certified: its point values are what ranks are scored against, "
        "and its own rows are the truth, not scored). Errors, log-ratios and the fraction inside the reference's "
        "bracket are shown only where the estimator estimates the truth's channel (analytic and latent: gaussian; "
        "reference: alphabet; `·` elsewhere); ranks "
        "(Spearman, top-10% IoU) are scored against either. A score is `undefined` where it does not exist (a "
        "constant landscape, more states tied at the top than it picks: `empbench metrics`), never 0, and a mean "
        "leaves it out, with the count kept. An estimate that is the same everywhere is flagged `(collapsed)`. "
        "Figure: [suite.png](suite.png) (for a paper: [suite.pdf](suite.pdf)).",
        "",
        f"Reproduce: `empbench suite {','.join(sorted({e for e, _ in estimators}))} --leaderboard leaderboards` "
        "(`--tasks 'suite/linear-*'` for a family); estimators here: " + names + ".",
        "",
        "## Tasks",
        "",
        "| task | family | state dim | horizon | actuators | truth channel | truth (nats) "
        "| where the truth comes from |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in tasks:
        r = first[t]
        d = r.dims or {}
        lines.append(f"| {t} | {r.family} | {d['state']} | {d['horizon']} | {d['actuators']} | {r.truth['kind']} | "
                     f"{truth_label(bracketed[t])} | {r.truth['source']} |")

    lines += ["", "## Summary (task x estimator)", "",
              "Flat tasks: error in nats (estimate − truth; `·` where the channels differ, with the estimate in "
              "brackets). Landscape tasks: Spearman against the reference's point values.", "",
              "| task | " + " | ".join(f"{e}:{p}" for e, p in estimators) + " |",
              "|---|" + "---|" * len(estimators)]
    for t in tasks:
        cells = []
        for e, p in estimators:
            rs = groups.get((t, e, p))
            if not rs:
                cells.append("")
                continue
            s = [scores[id(r)] for r in rs]
            flagged = all(x["collapsed"] for x in s)
            if is_truth(t, e):
                cells.append("truth")
            elif first[t].truth["flat"] and not rs[0].same_channel:
                cells.append(f"· ({_num(_mean([x['estimate_mean'] for x in s]))}{', collapsed' if flagged else ''})")
            else:
                value = _shown([x.get("error_nats" if first[t].truth["flat"] else "spearman") for x in s],
                               6 if first[t].truth["flat"] else 3)
                cells.append(value + (" (collapsed)" if flagged else ""))
        lines.append(f"| {t} | " + " | ".join(cells) + " |")

    lines += ["", "## Flat tasks: absolute accuracy", "",
              "| task | estimator | preset | seeds | truth | estimate | error (nats) | max abs error | log-ratio | "
              "fit s | wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in keys:
        rs = groups[k]
        if not rs[0].truth["flat"]:
            continue
        s = [scores[id(r)] for r in rs]
        lines.append(f"| {k[0]} | {k[1]}{_collapsed(rs, scores)} | {k[2]} | {_seeds(rs)} | "
                     f"{_num(rs[0].truth['value'], 6)} | {_num(_mean([x['estimate_mean'] for x in s]), 6)} | "
                     f"{_absolute_cell(rs, scores, 'error_nats', 6)} | "
                     f"{_absolute_cell(rs, scores, 'max_abs_error', 6)} | "
                     f"{_absolute_cell(rs, scores, 'log_ratio', 6)} | "
                     f"{_num(_mean([(r.cost or {}).get('fit_seconds') for r in rs]), 2)} | "
                     f"{_num(_mean([(r.cost or {}).get('wall_seconds') for r in rs]), 2)} |")

    lines += ["", "## Landscape tasks: ranks", "",
              "Scored against the reference's point values; the reference's own rows are that truth. Inside "
              "bracket: the fraction of states whose estimate lies inside the reference's certified bracket "
              "[lower, upper].", "",
              "| task | estimator | preset | seeds | spearman | inside bracket | top-10% IoU | error (nats) | "
              "estimate range | fit s | wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in keys:
        rs = groups[k]
        if rs[0].truth["flat"]:
            continue
        s = [scores[id(r)] for r in rs]
        est = [v for r in rs for v in r.estimate]
        ranks = (["truth"] * 4 if is_truth(k[0], k[1]) else
                 [_shown([x.get("spearman") for x in s]), _absolute_cell(rs, scores, "inside_bracket", 3),
                  _shown([x.get("top10_iou") for x in s]), _absolute_cell(rs, scores, "error_nats", 3)])
        lines.append(f"| {k[0]} | {k[1]}{_collapsed(rs, scores)} | {k[2]} | {_seeds(rs)} | " + " | ".join(ranks) +
                     f" | {_num(min(est))}–{_num(max(est))} | "
                     f"{_num(_mean([(r.cost or {}).get('fit_seconds') for r in rs]), 2)} | "
                     f"{_num(_mean([(r.cost or {}).get('wall_seconds') for r in rs]), 2)} |")
    undefined = _undefined_lines(results, scores, is_truth)
    if undefined:
        lines += ["", "Undefined scores (left out of every mean):", "", *undefined]

    lines += ["", "## Family ranks", "",
              "Mean Spearman over a family's landscape tasks (undefined ones left out, with the count kept) and the "
              "median over its flat tasks of |error| in nats (each task's mean over seeds) where the channels agree: "
              "one task far off moves a median little, where it would set a mean.", "",
              "| family | estimator | preset | mean spearman | median abs error (nats) | tasks |",
              "|---|---|---|---|---|---|"]
    fam: dict[tuple[str, str, str], list[SuiteRecord]] = defaultdict(list)
    for r in results:
        fam[(str(r.family), r.estimator, r.preset)].append(r)
    for (f, e, p) in sorted(fam, key=lambda k: (FAMILIES.index(k[0]) if k[0] in FAMILIES else 99, k[1], k[2])):
        rs = fam[(f, e, p)]
        landscape = [r for r in rs if not r.truth["flat"]]
        if landscape and all(is_truth(r.task, e) for r in landscape):
            family_rho = "truth"
        else:
            family_rho = _shown([scores[id(r)].get("spearman") for r in landscape], unit="runs") if landscape else "—"
        lines.append(f"| {f} | {e} | {p} | {family_rho} | {_num(median_abs_error(rs, scores), 6)} | "
                     f"{len({r.task for r in rs})} |")

    lines += ["", "## The reference's certified bounds", "",
              "Every run also computes the reference on its task (the declared alphabet; KT bounds). Where the task's "
              "truth is that same channel and flat, the bracket must contain the independent truth. *Limit* says "
              "what bounds the bracket: the channel, or the alphabet where both bounds sit at ln M (every sequence "
              "told apart, so the capacity there measures the alphabet: declare more levels, "
              "`empbench:alphabet_levels`, held over several steps, `empbench:alphabet_hold`, to keep the sequence "
              "count within the cap).", "",
              "| task | sequences/state | mean bound gap (nats) | bracket [lower, upper] | truth [lower, upper] | "
              "contains truth | limit |", "|---|---|---|---|---|---|---|"]
    for t in tasks:
        r = bracketed[t]
        ref, tr = r.reference, r.truth
        truth = f"[{_num(tr['bounds'][0], 6)}, {_num(tr['bounds'][1], 6)}]" if "bounds" in tr else "—"
        contains = {True: "yes", False: "NO", None: "—"}[ref.get("contains_truth")]
        lines.append(f"| {t} | {ref['sequences']} | {_num(ref['mean_gap'])} | {_bracket(r)} | {truth} | {contains} | "
                     f"{_limit(ref)} |")

    lines += ["", "## Provenance", "",
              "| task | estimator | preset | seed | command | git commit | versions | hardware |",
              "|---|---|---|---|---|---|---|---|"]
    for k in keys:
        for r in sorted(groups[k], key=lambda r: r.seed):
            prov = r.provenance
            v = prov["versions"]
            versions = ", ".join(f"{n} {v[n]}" for n in ("empbench", "mujoco", "numpy") if n in v)
            hw = prov["hardware"]
            hardware = f"{hw.get('cpu')} ×{hw.get('cpu_count')}" + (f", {hw['gpu']}" if hw.get("gpu") else "")
            command = " ".join(prov.get("suite_command") or prov["command"]).replace("|", "\\|")
            commit = str(prov.get("git_commit"))
            commit = commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")
            lines.append(f"| {k[0]} | {k[1]} | {k[2]} | {r.seed} | `{command}` | {commit} | {versions} | "
                         f"{hardware} |")
    return "\n".join(lines) + "\n"


def _undefined_lines(results: list[SuiteRecord], scores: dict[int, dict[str, Any]],
                     is_truth: Callable[[str, str], bool]) -> list[str]:
    """One line per (score, reason) undefined on a landscape task (absolute errors across channels aside): the runs."""
    where: dict[tuple[str, str], list[str]] = defaultdict(list)
    for r in sorted(results, key=lambda r: (_order(r.task), r.estimator, r.preset, r.seed)):
        if r.truth["flat"] or is_truth(r.task, r.estimator):
            continue
        for name, why in scores[id(r)][UNDEFINED].items():
            if not across_channels(why):
                where[(name, why)].append(f"{r.task} {r.estimator} ({r.preset}, seed {r.seed})")
    return [f"- {name}: {why}: {'; '.join(runs)}" for (name, why), runs in sorted(where.items())]


def draw_figure(results: list[SuiteRecord], reference_name: str = "") -> Any:
    """The suite figure (see :func:`render_figure`), laid out but not encoded."""
    from matplotlib.lines import Line2D

    # on a landscape task the reference's own points are the truth, not an estimate of it
    results = [r for r in results if r.truth["flat"] or r.estimator != reference_name] or results
    families = [f for f in FAMILIES if any(r.family == f for r in results)]
    estimators = sorted({r.estimator for r in results})
    n = max(1, len(families))
    cols = min(n, PANELS_PER_ROW)
    rows = -(-n // cols)
    width = max(2.8 * cols, style.COLUMN_IN)  # one family alone still has room for the legend
    with style.figure_style(width) as plt:
        fig, axes = plt.subplots(rows, cols, figsize=(width, 2.45 * rows + 1.2), squeeze=False, layout="constrained")
        for ax in axes.ravel()[len(families):]:
            ax.set_visible(False)
        for ax, family in zip(axes.ravel(), families):
            rs = sorted((r for r in results if r.family == family), key=lambda r: (r.estimator, r.task, r.seed))
            flat = rs[0].truth["flat"]
            series = []
            for e in estimators:
                for matched in (True, False):
                    xs, ys = [], []
                    for r in rs:
                        if r.estimator != e or r.same_channel != matched:
                            continue
                        if r.truth["flat"]:
                            xs.append(r.truth["value"])
                            ys.append(float(np.mean(r.estimate)))
                        else:
                            xs.extend(r.truth["values"])
                            ys.extend(r.estimate)
                    if xs:
                        series.append((e, matched, np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)))
            xs_all = np.concatenate([s[2] for s in series])
            ys_all = np.concatenate([s[3] for s in series])
            both = np.concatenate([xs_all, ys_all])
            both = both[np.isfinite(both)]
            log = bool(both.size) and float(both.min()) > 0 and float(both.max()) / float(both.min()) > 10
            # each axis fits its own data (the truth's range is not the estimates')
            x_lo, x_hi = style.fitted(xs_all, log=log) or (0.0, 1.0)
            y_lo, y_hi = style.fitted(ys_all, log=log) or (0.0, 1.0)
            for e, matched, px, py in series:
                colour = style.estimator_colour(e)
                style.tag(ax.scatter(px, py, marker="o", s=24 if flat else 6, alpha=0.9 if flat else 0.45,
                                     linewidths=0.8, facecolors=colour if matched else "none", edgecolors=colour), e)
            lo, hi = max(x_lo, y_lo), min(x_hi, y_hi)
            if lo < hi:
                ax.plot([lo, hi], [lo, hi], color=style.MASKED, lw=0.8, ls="--", label=style.GUIDE + "identity")
            if log:
                ax.set_xscale("log")
                ax.set_yscale("log")
                style.log_ticks(ax.xaxis, x_lo, x_hi)
                style.log_ticks(ax.yaxis, y_lo, y_hi)
            ax.set_xlim(x_lo, x_hi)
            ax.set_ylim(y_lo, y_hi)
            ax.set_title(family)
            ax.set_xlabel("truth (nats)" if flat else "reference point value (nats)")
            ax.set_ylabel("estimate (nats)")
            ax.grid(True, color=style.GRID_LINES)
            ax.set_axisbelow(True)
        handles = [Line2D([], [], ls="", marker="o", color=style.estimator_colour(e), label=e) for e in estimators]
        handles += [Line2D([], [], ls="", marker="o", mfc="none", color="0.3",
                           label="hollow: another channel than the truth's"),
                    Line2D([], [], ls="", marker="o", ms=3, color="0.3",
                           label="small: a landscape's state; large: a run"),
                    Line2D([], [], ls="--", color=style.MASKED, label="estimate = truth")]
        fig.legend(handles=handles, loc="outside lower center", ncol=2 if cols > 1 else 1, frameon=False)
        fig.suptitle("empbench suite: estimate against truth")
        return fig


def render_figure(results: list[SuiteRecord], reference_name: str = "") -> dict[str, bytes]:
    """PNG and PDF: estimate against truth, one panel per family, one colour per estimator (the colour it has in
    every figure). Flat tasks give one point per run (mean over states); landscape tasks one point per grid state;
    hollow markers where the estimator estimates another channel than the truth's. Log axes where all values are
    positive and span over a decade; each axis fits its own data; the legend below the panels. The reference's own
    points on landscape tasks (``reference_name``) are the truth there and are not drawn."""
    return style.encode(draw_figure(results, reference_name))


def regenerate_suite(leaderboard: Path) -> list[Path]:
    """Rewrite ``suite.md``, ``suite.png`` and ``suite.pdf`` from the suite result files; [] when there are none."""
    results = suite_records(leaderboard)
    if not results:
        return []
    root = Path(leaderboard)
    from empbench.contract.registry import get_plugins

    reference = get_plugins().reference().name
    written = [atomic.write_text(root / TABLE, render_table(results, reference_name=reference))]
    for fmt, data in render_figure(results, reference).items():
        written.append(atomic.write_bytes(root / Path(FIGURE).with_suffix(f".{fmt}"), data))
    return written
