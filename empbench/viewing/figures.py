"""Static figures (matplotlib, Agg, styled by :mod:`empbench.viewing.style`): a run's landscape panels, and the
paper's Fig. 3 prediction layout."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from empbench.contract.scene import Grid
from empbench.viewing import style
from empbench.viewing.style import png_bytes

__all__ = ["axis_label", "landscape_figure", "png_bytes", "prediction_panels"]

IMAGE_WIDTH = 2.4  # inches per image panel (a 2-D grid)
PROFILE_WIDTH = 3.3  # inches per line-plot panel (a 1-D grid)
PANEL_TITLES = {"estimate": "estimate", "reference": "reference (Blahut-Arimoto)",
                "error": "affine-fitted estimate - reference"}


def axis_label(label: str, unit: str | None) -> str:
    return f"{label} ({unit})" if unit else label


def landscape_figure(grid: Grid, panels: dict[str, np.ndarray], *, title: str = "",
                     units: tuple[str, ...] | None = None,
                     bracket: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, bytes]:
    """A run's landscapes over its grid, as ``{"png": ..., "pdf": ...}``.

    A grid that varies in two components gets one image per panel (``estimate``, ``reference``, ``error``; the error
    on a diverging map centred at 0; unscored states grey). One that varies in one component gets line plots
    against that coordinate: the estimate and the reference (with its certified ``bracket`` shaded) on one axis, the
    error on another. ``units`` are the grid components' units, shown on the axes. Any other grid gets a figure
    that says what it varies in.
    """
    varying = grid.varying
    width = (IMAGE_WIDTH * len(panels) if len(varying) == 2 else
             PROFILE_WIDTH * (2 if "error" in panels else 1) if len(varying) == 1 else 5.0)
    with style.figure_style(width) as plt:
        if len(varying) == 2:
            fig = _images(plt, grid, panels, varying, units)
        elif len(varying) == 1:
            fig = _profiles(plt, grid, panels, varying[0], units, bracket)
        else:
            fig, ax = plt.subplots(figsize=(width, 1.6))
            ax.axis("off")
            ax.text(0.5, 0.5, style.wrap(f"the grid varies in {len(varying)} components: no landscape picture "
                                         "(landscape.npz holds the values)", 0.9 * width, style.size("label")),
                    ha="center", va="center", transform=ax.transAxes)
        if title:
            fig.suptitle(style.wrap(title, 0.95 * width, style.size("title")))
        return style.encode(fig)


def _images(plt: Any, grid: Grid, panels: dict[str, np.ndarray], varying: tuple[int, ...],
            units: tuple[str, ...] | None) -> Any:
    from matplotlib.ticker import MaxNLocator

    i, j = varying
    xs, ys = grid.axes[i], grid.axes[j]
    fig, axes = plt.subplots(1, len(panels), figsize=(IMAGE_WIDTH * len(panels), 3.3), squeeze=False,
                             sharey=True, layout="constrained")
    extent = [xs[0], xs[-1], ys[0], ys[-1]]
    for k, (ax, (name, values)) in enumerate(zip(axes[0], panels.items())):
        img = np.asarray(values, dtype=float).reshape(len(xs), len(ys)).T  # rows = y
        kwargs = style.colour_limits(img, signed=name == "error")
        im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=extent, aspect="auto",
                       cmap=style.cmap(style.SIGNED_CMAP if name == "error" else style.LANDSCAPE_CMAP),
                       interpolation="nearest", **kwargs)
        bar = fig.colorbar(im, ax=ax, fraction=0.08, pad=0.03, aspect=25)
        bar.locator = MaxNLocator(4)
        bar.update_ticks()
        ax.xaxis.set_major_locator(MaxNLocator(3))
        ax.set_xlabel(axis_label(grid.labels[i], units[i] if units else None))
        if k == 0:  # the panels share the grid: its y coordinate is named once
            ax.set_ylabel(axis_label(grid.labels[j], units[j] if units else None))
        ax.set_title(style.wrap(PANEL_TITLES.get(name, name) + " (nats)", 0.7 * IMAGE_WIDTH, style.size("label")),
                     fontsize=style.size("label"))
    return fig


def _profiles(plt: Any, grid: Grid, panels: dict[str, np.ndarray], i: int, units: tuple[str, ...] | None,
              bracket: tuple[np.ndarray, np.ndarray] | None) -> Any:
    xs = grid.axes[i]
    lines = {k: np.asarray(v, dtype=float).ravel() for k, v in panels.items() if k != "error"}
    error = panels.get("error")
    fig, axes = plt.subplots(1, 2 if error is not None else 1, squeeze=False, layout="constrained",
                             figsize=(PROFILE_WIDTH * (2 if error is not None else 1), 3.4))
    ax = axes[0, 0]
    if bracket is not None:
        ax.fill_between(xs, np.ravel(bracket[0]), np.ravel(bracket[1]), color=style.BRACKET, lw=0,
                        label="reference bracket (certified)")
    for k, (name, values) in enumerate(lines.items()):
        colour = {"estimate": style.ESTIMATE, "reference": style.REFERENCE}.get(name, style.series_colour(k + 1))
        ax.plot(xs, values, color=colour, marker="o", ms=2.5, lw=1.2, label=PANEL_TITLES.get(name, name))
    ax.set_ylabel("empowerment (nats)")
    ax.set_title("estimate and reference", fontsize=style.size("label"))
    fig.legend(*ax.get_legend_handles_labels(), frameon=False, loc="outside lower center", ncol=3)
    if error is not None:
        err_ax = axes[0, 1]
        err_ax.axhline(0.0, color=style.GRID_LINES, lw=1.0)
        err_ax.plot(xs, np.ravel(error), color=style.HIGHLIGHT, marker="o", ms=2.5, lw=1.2)
        err_ax.set_ylabel("nats")
        err_ax.set_title(style.wrap(PANEL_TITLES["error"], 0.9 * PROFILE_WIDTH, style.size("label")),
                         fontsize=style.size("label"))
    for a in axes[0]:
        a.set_xlabel(axis_label(grid.labels[i], units[i] if units else None))
        a.set_xlim(xs[0], xs[-1])
    return fig


def prediction_panels(start: np.ndarray, true: np.ndarray, predicted: np.ndarray, labels: list[str], *,
                      title: str = "", path: str | Path | None = None) -> np.ndarray:
    """The paper's Fig. 3 layout: the start frame, then for each action sequence the true frame at t+k above the
    model's decoded prediction. Frames are RGB floats in [0, 1] (``start`` uint8 or float); returns the figure as
    an RGB uint8 image, and writes it as PNG to ``path`` when given."""
    with style.figure_style() as plt:
        return _prediction_panels(plt, start, true, predicted, labels, title=title, path=path)


def _prediction_panels(plt: Any, start: np.ndarray, true: np.ndarray, predicted: np.ndarray, labels: list[str], *,
                       title: str, path: str | Path | None) -> np.ndarray:
    count = len(true)
    fig, axes = plt.subplots(2, count + 1, figsize=(2.2 * (count + 1), 4.6), dpi=80)
    axes[0, 0].imshow(start)
    axes[0, 0].set_title("S_t")
    axes[1, 0].axis("off")
    for j in range(count):
        axes[0, j + 1].imshow(np.clip(true[j], 0, 1))
        axes[0, j + 1].set_title(f"true S_t+k\na={labels[j]}", fontsize=8)
        axes[1, j + 1].imshow(np.clip(predicted[j], 0, 1))
        axes[1, j + 1].set_title("dec(A(z)b)", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()  # Agg's canvas
    if path is not None:
        from empbench.base.atomic import write_bytes

        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        write_bytes(path, buf.getvalue())
    plt.close(fig)
    return image
