"""The figures beside each leaderboard table, drawn from the result files alone (byte for byte reproducible).

``leaderboards/<env>.png``: (left) each estimator's Spearman rank correlation with the reference, mean with the
seeds' sample std as error bars; (right) that accuracy against the estimator's own compute, fit plus grid evaluation
seconds, on a log axis. ``leaderboards/<env>-landscapes.png``: the reference landscape, then one thumbnail per
estimator/preset for its best seed (highest Spearman) among those that stored one, from the ``landscape`` block a run
writes into its result file (:func:`landscape_block`). Rows written before runs stored it have no landscape: a tile
whose rows all lack one says so. Re-running
such a row (same command, same seed) gives it one; :func:`attach_landscape` instead copies the landscape of such a
re-run into the original row, keeping that row's cost and provenance, only when every metric and region mean of the
re-run equals the row's exactly (a seed fixes every result on CPU), and records which run it came from
(``landscape_from``). That keeps the cost columns from the original, quiet-machine runs.

Each figure is written as PNG with a PDF beside it, in the one style of :mod:`empbench.viewing.style`: an
estimator's colour is the same in every figure, its presets differ by marker, and no annotation sits on the data
(the accuracy panel is the cost panel's key).

Reproducibility: matplotlib's bundled DejaVu Sans, fixed sizes, sorted inputs, a layout computed once and files
without dates or version strings (:func:`empbench.viewing.style.encode`). The same matplotlib and FreeType give
the same bytes; the committed figures were made with the versions pinned in pyproject.toml.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.locks import folder_lock
from empbench.boards.scores import Truth, judged_metrics, row_collapsed, truth_of
from empbench.running.records import RunRecord
from empbench.viewing import style

#: Seconds below this are drawn at it on the log axis (a cached or closed-form estimator costs ~0).
MIN_SECONDS = 1e-2


def figure_names(env_slug: str) -> tuple[str, str]:
    """File names (beside ``<env>.md``) of the accuracy/cost figure and the landscape gallery."""
    return f"{env_slug}.png", f"{env_slug}-landscapes.png"


def figure_links(env_slug: str) -> list[str]:
    """The Markdown lines that show both figures in ``<env>.md``."""
    accuracy, gallery = figure_names(env_slug)
    return ["## Figures", "",
            f"![Spearman per estimator with seed error bars; accuracy against fit + evaluation time]({accuracy})", "",
            f"![Reference landscape and each estimator's best seed]({gallery})", "",
            f"For a paper: [{Path(accuracy).with_suffix('.pdf')}]({Path(accuracy).with_suffix('.pdf')}), "
            f"[{Path(gallery).with_suffix('.pdf')}]({Path(gallery).with_suffix('.pdf')}).", ""]


# ------------------------------------------------------------------------------------- what a run stores
def attach_landscape(row_path: Path, rerun_metrics: Path) -> dict[str, Any]:
    """Give the result file ``row_path`` the landscape of a re-run of the same row (its ``metrics.json``).

    Refuses (ValueError, naming what differs) unless the re-run has the row's estimator, preset, env, scene, seed and
    grid, and exactly the same metrics and region means. Writes the row with ``landscape`` and ``landscape_from``
    (the re-run's id, command, commit and time) and returns it.
    """
    root = Path(row_path).parents[3]  # ROOT/results/<env>/<estimator>/<row>.json
    with folder_lock(root, purpose=f"attach a landscape to {row_path}", what="leaderboard folder"):
        return _attach_landscape(Path(row_path), Path(rerun_metrics))


def _attach_landscape(row_path: Path, rerun_metrics: Path) -> dict[str, Any]:
    import json

    row = json.loads(Path(row_path).read_text())
    other = json.loads(Path(rerun_metrics).read_text())
    for key in ("estimator", "preset", "env", "env_slug", "scene_hash", "seed", "grid", "metrics", "region_means"):
        if row.get(key) != other.get(key):
            raise ValueError(f"{rerun_metrics} is not a re-run of {row_path}: {key} differs "
                             f"({row.get(key)!r} != {other.get(key)!r})")
    if "landscape" not in other:
        raise ValueError(f"{rerun_metrics} holds no landscape; re-run the row with this version of empbench")
    p = other["provenance"]
    row["landscape"] = other["landscape"]
    row["landscape_from"] = {"run_id": other["run_id"], "command": p["command"], "git_commit": p["git_commit"],
                             "created_utc": p["created_utc"],
                             "check": "every metric and region mean equal to this row's"}
    atomic.write_json(Path(row_path), row)
    return row


def _landscape_image(block: dict[str, Any]) -> tuple[np.ndarray, list[float], tuple[str, str]] | None:
    """(rows = second varying axis, upwards; columns = first) image, extent and labels, or None if not 2-D."""
    shape = [int(a[2]) for a in block["axes"]]
    varying = [i for i, n in enumerate(shape) if n > 1]
    if len(varying) != 2:
        return None
    vals = np.array([np.nan if v is None else v for v in block["estimate"]], dtype=float).reshape(shape)
    i, j = varying
    index = tuple(slice(None) if k in varying else 0 for k in range(len(shape)))
    img = vals[index].reshape(shape[i], shape[j]).T
    extent = [block["axes"][i][0], block["axes"][i][1], block["axes"][j][0], block["axes"][j][1]]
    return img, extent, (block["labels"][i], block["labels"][j])


# ------------------------------------------------------------------------------------------ the figures
@dataclass(frozen=True)
class Group:
    estimator: str
    preset: str
    results: tuple[RunRecord, ...]

    @property
    def name(self) -> str:
        return f"{self.estimator} ({self.preset})"

    def values(self, getter) -> np.ndarray:  # noqa: ANN001
        arr = np.array([getter(r) for r in self.results], dtype=float)
        return arr[np.isfinite(arr)]


def _groups(results: list[RunRecord], spearman: Callable[[RunRecord], float]) -> list[Group]:
    by: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in results:
        by[(r.estimator, r.preset)].append(r)
    groups = [Group(e, p, tuple(sorted(rs, key=lambda r: r.seed))) for (e, p), rs in sorted(by.items())]
    return sorted(groups, key=lambda g: (-float(np.mean(g.values(spearman))) if g.values(spearman).size
                                         else math.inf, g.estimator, g.preset))


def spearman_reader(results: list[RunRecord], reference: str | None) -> Callable[[RunRecord], float]:
    """A row's Spearman as the tables show it (:mod:`empbench.boards.scores`): NaN where undefined."""
    truth = truth_of(results, reference) if reference else Truth()

    def spearman(r: RunRecord) -> float:
        value = judged_metrics(r, truth).get("spearman")
        return float("nan") if value is None else float(value)
    return spearman


def _seconds(r: RunRecord) -> float:
    return float(r.cost.get("fit_seconds", 0.0)) + float(r.cost.get("eval_seconds", 0.0))


def _mean_std(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return float("nan"), 0.0
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0


def _group_names(groups: list[Group]) -> list[tuple[str, str]]:
    return [(g.estimator, g.preset) for g in groups]


def draw_accuracy(env: str, results: list[RunRecord], reference: str | None = None) -> Any:
    """The accuracy figure (see :func:`accuracy_figure`), laid out but not encoded."""
    spearman = spearman_reader(results, reference)
    groups = [g for g in _groups(results, spearman) if g.estimator != reference]  # the truth is not scored
    markers = style.preset_markers(_group_names(groups))
    width, row = 5.6, 0.24
    rows = [(g, g.values(spearman), np.maximum(g.values(_seconds), MIN_SECONDS)) for g in groups]
    spread = [v for _, s, _ in rows for v in (*s, *(_mean_std(s)[0] + k * _mean_std(s)[1] for k in (-1, 1)))]
    rho_lim = style.fitted(spread, bounds=(-1.05, 1.05)) or (-1.05, 1.05)
    with style.figure_style(width) as plt:
        fig = plt.figure(figsize=(width, row * len(groups) + 4.4), layout="constrained")
        top, bottom = fig.subfigures(2, 1, height_ratios=[row * len(groups) + 1.0, 3.4])
        left = top.subplots()
        right = bottom.subplots()
        y_of = {id(g): len(groups) - 1 - k for k, g in enumerate(groups)}
        secs_all = []
        for g, rho, secs in rows:
            mean, std = _mean_std(rho)
            colour, marker = style.estimator_colour(g.estimator), markers[(g.estimator, g.preset)]
            y = y_of[id(g)]
            if rho.size:
                bars = left.errorbar([mean], [y], xerr=[std] if rho.size > 1 else None, fmt=marker, color=colour,
                                     capsize=3, ms=5, label=g.name)
                style.tag(bars.lines[0], g.estimator)
            count = (f"n={rho.size}" if rho.size == len(g.results) else
                     f"n={rho.size} of {len(g.results)}" if rho.size else "undefined")
            left.text(1.01, y, count, va="center", fontsize=style.size("small"),
                      transform=left.get_yaxis_transform())
            if rho.size and secs.size:
                s_mean, s_std = _mean_std(secs)
                low = min(s_std, 0.9 * s_mean)
                bars = right.errorbar([s_mean], [mean], xerr=[[low], [s_std]] if secs.size > 1 else None,
                                      yerr=[std] if rho.size > 1 else None, fmt=marker, color=colour, capsize=2,
                                      ms=5, label=g.name)
                style.tag(bars.lines[0], g.estimator)
                secs_all += [s_mean - low, s_mean + s_std]
        left.set_yticks(range(len(groups)), [g.name for g in reversed(groups)])
        left.set_ylim(-0.6, len(groups) - 0.4)
        left.set_xlim(*rho_lim)
        right.set_ylim(*rho_lim)
        for ax, line in ((left, left.axvline), (right, right.axhline)):
            if rho_lim[0] < 0.0 < rho_lim[1]:
                line(0.0, color=style.MASKED, lw=0.8)
            ax.grid(True, which="major", color=style.GRID_LINES)
            ax.set_axisbelow(True)
        left.set_xlabel("Spearman with the reference (mean ± std over seeds)")
        left.set_title("accuracy")
        right.set_xscale("log")
        lim = style.fitted(secs_all, log=True, pad=0.08)
        if lim:
            right.set_xlim(*lim)
            style.log_ticks(right.xaxis, *lim)
        right.set_xlabel(f"fit + grid evaluation time (s; under {MIN_SECONDS:g} s drawn at {MIN_SECONDS:g})")
        right.set_ylabel("Spearman")
        right.set_title("accuracy against cost (markers as above)")
        fig.suptitle(style.wrap(f"{env} leaderboard", 0.95 * width, style.size("title")))
        return fig


def accuracy_figure(env: str, results: list[RunRecord], reference: str | None = None) -> dict[str, bytes]:
    """PNG and PDF: (top) Spearman per estimator/preset with the seeds' std as error bars, one colour per
    estimator and one marker per preset; (bottom) Spearman against fit + evaluation seconds (log) in the same
    colours and markers, so the top panel is the bottom one's key. Undefined scores are left out (``n=k of m``, or
    ``undefined``); the ``reference`` estimator's rows are the truth and are not drawn."""
    return style.encode(draw_accuracy(env, results, reference))


def draw_gallery(env: str, results: list[RunRecord], reference: str | None = None) -> Any:
    """The landscape gallery (see :func:`gallery_figure`), laid out but not encoded."""
    from matplotlib.ticker import MaxNLocator

    spearman = spearman_reader(results, reference)
    groups = _groups(results, spearman)
    truth = next((g for g in groups if g.estimator == reference), None)  # the reference provider's own row
    tiles: list[tuple[Group, str, dict[str, Any] | None]] = []
    ordered = ([truth] if truth else []) + [g for g in groups if g is not truth]
    for g in ordered:
        drawn = [r for r in g.results if r.landscape] or g.results  # the best seed that stored its landscape
        best = max(drawn, key=lambda r: (np.nan_to_num(spearman(r), nan=-2.0), -r.seed))
        rho = spearman(best)
        told = f"Spearman {rho:.3f}" if math.isfinite(rho) else "Spearman undefined"
        note = ("reference (Blahut–Arimoto): the truth" if g is truth
                else f"seed {best.seed}: {told}" + (", collapsed" if row_collapsed(best) else ""))
        tiles.append((g, f"{g.estimator}\n{g.preset}\n{note}", best.landscape))
    cols = min(3, max(1, len(tiles)))
    rows = math.ceil(len(tiles) / cols)
    tile = 2.1
    width = tile * cols
    with style.figure_style(width) as plt:
        fig = plt.figure(figsize=(width, 2.35 * rows + 0.5), layout="constrained")
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
        for ax in axes[len(tiles):]:
            ax.set_axis_off()
        small = style.size("small")
        pictures = [_landscape_image(block) if block else None for _, _, block in tiles]
        lowest = {k % cols: k for k, pic in enumerate(pictures) if pic is not None}  # per column: its x labels
        for k, (ax, (g, title, block), picture) in enumerate(zip(axes, tiles, pictures)):
            ax.set_title(style.wrap(title, 0.95 * tile, small), fontsize=small)
            for spine in ax.spines.values():  # the estimator's colour frames its tile
                spine.set_visible(True)
                spine.set_edgecolor(style.estimator_colour(g.estimator))
                spine.set_linewidth(1.6)
            style.tag(ax.spines["left"], g.estimator)
            if picture is None:
                ax.set_xticks([])
                ax.set_yticks([])
                why = ("no landscape in this result file (it predates result files storing one): re-run this row "
                       "to add it") if not block else "grid is not two-dimensional"
                ax.text(0.5, 0.5, style.wrap(why, 0.55 * tile, small), ha="center", va="center", fontsize=small,
                        color="0.35", transform=ax.transAxes)
                continue
            img, extent, (xl, yl) = picture
            im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=extent, aspect="auto",
                           cmap=style.cmap(), interpolation="nearest", **style.colour_limits(img))
            bar = fig.colorbar(im, ax=ax, fraction=0.07, pad=0.03, aspect=18)
            bar.locator = MaxNLocator(3)
            bar.update_ticks()
            ax.xaxis.set_major_locator(MaxNLocator(3))
            ax.yaxis.set_major_locator(MaxNLocator(4))
            if k % cols == 0:  # every tile has the same grid: its coordinates are named on the outer tiles
                ax.set_ylabel(yl)
            else:
                ax.tick_params(labelleft=False)
            if lowest.get(k % cols) == k:
                ax.set_xlabel(xl)
            else:
                ax.tick_params(labelbottom=False)
        title = f"{env}: landscapes (nats), each row's best seed with a stored landscape, on its own colour scale"
        fig.suptitle(style.wrap(title + "; grey: masked", 0.95 * width, style.size("title")))
        return fig


def gallery_figure(env: str, results: list[RunRecord], reference: str | None = None) -> dict[str, bytes]:
    """PNG and PDF: the reference landscape, then each estimator/preset's best seed (its own colour scale, nats),
    each tile framed in its estimator's colour."""
    return style.encode(draw_gallery(env, results, reference))


def write_env_figures(root: Path, env_slug: str, results: list[RunRecord], *, reference: str | None = None
                      ) -> list[Path]:
    """Write ``<env>.png`` and ``<env>-landscapes.png``, each with its PDF beside it, under ``root``
    (``reference``: the name of the estimator whose row is the truth's tile); returns their paths."""
    env = results[0].env
    accuracy, gallery = figure_names(env_slug)
    written = []
    figures = ((accuracy, accuracy_figure(env, results, reference)),
               (gallery, gallery_figure(env, results, reference)))
    for name, encoded in figures:
        for fmt, data in encoded.items():
            written.append(atomic.write_bytes(Path(root) / Path(name).with_suffix(f".{fmt}"), data))
    return written
