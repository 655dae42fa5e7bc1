"""The figures beside each leaderboard table, drawn from the result files alone (byte for byte reproducible).

``leaderboards/<env>.png``: (left) each estimator's Spearman rank correlation with the reference, mean with the
seeds' sample std as error bars; (right) that accuracy against the estimator's own compute, fit plus grid evaluation
seconds, on a log axis. ``leaderboards/<env>-landscapes.png``: the reference landscape, then one thumbnail per
estimator/preset for its best seed (highest Spearman), from the ``landscape`` block a run writes into its result
file (:func:`landscape_block`). Rows written before runs stored it have no landscape: their tile says so. Re-running
such a row (same command, same seed) gives it one; :func:`attach_landscape` instead copies the landscape of such a
re-run into the original row, keeping that row's cost and provenance, only when every metric and region mean of the
re-run equals the row's exactly (a seed fixes every result on CPU), and records which run it came from
(``landscape_from``). That keeps the cost columns from the original, quiet-machine runs.

Reproducibility: the Agg canvas of a bare :class:`matplotlib.figure.Figure` (no pyplot state), matplotlib's
bundled DejaVu Sans, fixed size and dpi, ``metadata={"Software": None}`` (no version string in the PNG) and sorted
inputs. The same matplotlib and FreeType give the same bytes; the committed figures were made with the versions
pinned in pyproject.toml.
"""

from __future__ import annotations

import io
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from empbench.base import atomic
from empbench.base.locks import folder_lock
from empbench.running.records import RunRecord

DPI = 100
STYLE: dict[str, Any] = {"font.family": "DejaVu Sans", "font.size": 9, "axes.titlesize": 10, "svg.hashsalt": "empbench",
         "image.interpolation": "nearest", "path.simplify": False}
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
            f"![Reference landscape and each estimator's best seed]({gallery})", ""]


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


def _groups(results: list[RunRecord]) -> list[Group]:
    by: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in results:
        by[(r.estimator, r.preset)].append(r)
    groups = [Group(e, p, tuple(sorted(rs, key=lambda r: r.seed))) for (e, p), rs in sorted(by.items())]
    return sorted(groups, key=lambda g: (-float(np.mean(g.values(_spearman))) if g.values(_spearman).size
                                         else math.inf, g.estimator, g.preset))


def _spearman(r: RunRecord) -> float:
    value = r.metrics.get("spearman")
    return float("nan") if value is None else float(value)


def _seconds(r: RunRecord) -> float:
    return float(r.cost.get("fit_seconds", 0.0)) + float(r.cost.get("eval_seconds", 0.0))


def _mean_std(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return float("nan"), 0.0
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0


def _png(fig) -> bytes:  # noqa: ANN001 - a matplotlib Figure on an Agg canvas
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def _new_figure(width: float, height: float):  # noqa: ANN202
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def accuracy_figure(env: str, results: list[RunRecord]) -> bytes:
    """PNG: Spearman per estimator (seed error bars) and Spearman against fit + evaluation seconds (log)."""
    import matplotlib

    groups = _groups(results)
    with matplotlib.rc_context(STYLE):  # type: ignore[arg-type]
        fig = _new_figure(11.0, 0.45 * len(groups) + 2.2)
        left, right = fig.subplots(1, 2, width_ratios=[1, 1.2])
        colours = matplotlib.colormaps["tab10"]
        for k, g in enumerate(groups):
            mean, std = _mean_std(g.values(_spearman))
            n = g.values(_spearman).size
            y = len(groups) - 1 - k
            left.errorbar([mean], [y], xerr=[std] if n > 1 else None, fmt="o", color=colours(k % 10), capsize=4)
            left.text(1.02, y, f"n={n}", va="center", fontsize=8, transform=left.get_yaxis_transform())
            secs, sstd = _mean_std(np.maximum(g.values(_seconds), MIN_SECONDS))
            right.errorbar([secs], [mean], xerr=[min(sstd, secs - MIN_SECONDS / 2)] if n > 1 else None,
                           yerr=[std] if n > 1 else None, fmt="o", color=colours(k % 10), capsize=3, label=g.name)
            right.annotate(g.name, (secs, mean), textcoords="offset points", xytext=(5, 4), fontsize=7)
        left.set_yticks(range(len(groups)), [g.name for g in reversed(groups)])
        left.axvline(0.0, color="0.6", lw=0.8)
        left.set_xlim(-1.05, 1.05)
        left.set_xlabel("Spearman rank correlation with the reference (mean ± sample std over seeds)")
        left.set_title(f"{env}: accuracy")
        right.set_xscale("log")
        spent = [max(float(np.mean(g.values(_seconds))), MIN_SECONDS) for g in groups if g.values(_seconds).size]
        if spent:  # room on the right for the labels
            right.set_xlim(min(spent) / 2, max(spent) * 8)
        right.set_xlabel(f"fit + grid evaluation time, s (log; < {MIN_SECONDS:g} s drawn at {MIN_SECONDS:g})")
        right.set_ylabel("Spearman")
        right.set_ylim(-1.05, 1.1)
        right.axhline(0.0, color="0.6", lw=0.8)
        right.set_title(f"{env}: accuracy against cost")
        right.grid(True, which="major", color="0.9")
        return _png(fig)


def gallery_figure(env: str, results: list[RunRecord], reference: str | None = None) -> bytes:
    """PNG: the reference landscape, then each estimator/preset's best seed (its own colour scale, nats)."""
    import matplotlib

    groups = _groups(results)
    truth = next((g for g in groups if g.estimator == reference), None)  # the reference provider's own row
    tiles: list[tuple[str, dict[str, Any] | None]] = []
    ordered = ([truth] if truth else []) + [g for g in groups if g is not truth]
    for g in ordered:
        best = max(g.results, key=lambda r: (np.nan_to_num(_spearman(r), nan=-2.0), -r.seed))
        title = (f"{g.name}\nreference (Blahut–Arimoto)" if g is truth
                 else f"{g.name}\nbest seed {best.seed}: Spearman {_spearman(best):.3f}")
        tiles.append((title, best.landscape))
    cols = min(4, max(1, len(tiles)))
    rows = math.ceil(len(tiles) / cols)
    with matplotlib.rc_context(STYLE):  # type: ignore[arg-type]
        fig = _new_figure(3.1 * cols, 2.9 * rows + 0.4)
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
        for ax in axes[len(tiles):]:
            ax.set_axis_off()
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.6")
        for ax, (title, block) in zip(axes, tiles):
            ax.set_title(title, fontsize=8)
            picture = _landscape_image(block) if block else None
            if picture is None:
                ax.set_xticks([])
                ax.set_yticks([])
                why = ("no landscape in this result file:\nit predates result files storing one;\n"
                       "re-run this row to add it") if not block else "grid is not two-dimensional"
                ax.text(0.5, 0.5, why, ha="center", va="center", fontsize=7, color="0.35", transform=ax.transAxes)
                continue
            img, extent, (xl, yl) = picture
            im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=extent, aspect="auto", cmap=cmap)
            fig.colorbar(im, ax=ax, shrink=0.85, label="nats")
            ax.set_xlabel(xl, fontsize=7)
            ax.set_ylabel(yl, fontsize=7)
            ax.tick_params(labelsize=6)
        fig.suptitle(f"{env}: landscapes (each on its own colour scale; grey = masked)")
        return _png(fig)


def write_env_figures(root: Path, env_slug: str, results: list[RunRecord], *, reference: str | None = None
                      ) -> list[Path]:
    """Write ``<env>.png`` and ``<env>-landscapes.png`` under ``root`` (``reference``: the name of the estimator
    whose row is the truth's tile); returns their paths."""
    env = results[0].env
    accuracy, gallery = figure_names(env_slug)
    return [atomic.write_bytes(Path(root) / accuracy, accuracy_figure(env, results)),
            atomic.write_bytes(Path(root) / gallery, gallery_figure(env, results, reference))]
