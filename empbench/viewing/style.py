"""One look for every figure empbench draws: the palette, the colour maps, the sizes, and how a figure is saved
(a PNG for screens and a PDF beside it for papers).

Colours are the Okabe-Ito set, distinguishable with the common colour-vision deficiencies; landscapes use
``viridis`` (perceptually uniform) and signed differences ``RdBu_r`` centred at 0; masked states are mid grey.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator
from typing import Any

import numpy as np

ESTIMATE = "#0072B2"  # blue: an estimator's values
REFERENCE = "#000000"  # black: the reference (truth) and its bracket
BRACKET = "#BBBBBB"  # the reference's certified [lower, upper] band
HIGHLIGHT = "#D55E00"  # vermillion: the one thing to look at (a deterministic trajectory, a start)
SERIES = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
LANDSCAPE_CMAP = "viridis"
SIGNED_CMAP = "RdBu_r"
MASKED = "0.6"  # grey for states that are not scored
GRID_LINES = "0.9"
PNG_DPI = 150
FORMATS = ("png", "pdf")
CHECK_ENV = "EMPBENCH_CHECK_FIGURES"  # set (the test suite does): every encoded figure is checked, see check()

RC: dict[str, Any] = {
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
    "legend.fontsize": 8, "figure.titlesize": 10, "axes.spines.top": False, "axes.spines.right": False,
    "pdf.fonttype": 42,  # TrueType in PDFs: text stays text, editable in a paper's figure
}


def series_colour(i: int) -> str:
    """The i-th colour of the palette (cycling)."""
    return SERIES[i % len(SERIES)]


def estimator_colour(name: str) -> str:
    """The colour an estimator has in every figure: its place among the installed estimators' sorted names."""
    from empbench.contract.registry import get_plugins

    names = sorted(get_plugins().estimators)
    return series_colour(names.index(name)) if name in names else MASKED


def cmap(name: str = LANDSCAPE_CMAP) -> Any:
    """A matplotlib colour map with masked (NaN) values drawn in :data:`MASKED`."""
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=MASKED)


@contextlib.contextmanager
def figure_style() -> Iterator[Any]:
    """matplotlib (Agg) with empbench's sizes applied; yields ``pyplot``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with plt.rc_context(RC):  # type: ignore[arg-type]  # matplotlib types the keys as literals
        yield plt


def encode(fig: Any, formats: tuple[str, ...] = FORMATS) -> dict[str, bytes]:
    """Lay out, encode (PNG at :data:`PNG_DPI`, PDF as vectors) and close a figure: format -> bytes."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    if os.environ.get(CHECK_ENV):
        problems = check(fig)
        if problems:
            plt.close(fig)
            raise AssertionError("figure check failed: " + "; ".join(problems))
    out = {}
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, metadata={"CreationDate": None} if fmt == "pdf" else None)
        out[fmt] = buf.getvalue()
    plt.close(fig)
    return out


def png_bytes(fig: Any) -> bytes:
    """The figure as PNG only (for recordings and thumbnails)."""
    return encode(fig, ("png",))["png"]


def check(fig: Any) -> list[str]:
    """What is wrong with a laid-out figure: pairs of visible texts whose boxes overlap (titles, labels, tick labels,
    legend entries, annotations), and labelled lines drawn outside their axes' limits."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    from matplotlib.text import Text

    out_of_view: set[int] = set()  # tick labels matplotlib keeps beyond the axes' limits (not drawn)
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            slack = 1e-9 * max(abs(lo), abs(hi), 1.0)
            for ticks, locs in ((axis.get_major_ticks(), axis.get_majorticklocs()),
                                (axis.get_minor_ticks(), axis.get_minorticklocs())):
                for tick, loc in zip(ticks, locs):
                    if not lo - slack <= loc <= hi + slack:
                        out_of_view.update((id(tick.label1), id(tick.label2)))
    boxes = []
    for text in set(fig.findobj(Text)):
        hidden = (not text.get_visible() or id(text) in out_of_view
                  or (text.axes is not None and not text.axes.get_visible()))
        if hidden or not str(text.get_text()).strip():
            continue
        box = text.get_window_extent(renderer)
        if box.width > 0 and box.height > 0:  # a hair's slack: touching is not overlapping
            boxes.append((str(text.get_text()).strip()[:40], box.shrunk(0.96, 0.9)))
    problems = [f"text {a!r} overlaps {b!r}" for i, (a, box_a) in enumerate(boxes)
                for b, box_b in boxes[i + 1:] if box_a.overlaps(box_b)]
    for ax in fig.axes:
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        for line in ax.get_lines():
            if str(line.get_label()).startswith("_"):  # reference lines (axhline ...) span the axes by design
                continue
            xs, ys = (np.asarray(v, dtype=float) for v in line.get_data())
            ok = np.isfinite(xs) & np.isfinite(ys)
            slack_x, slack_y = 1e-9 * max(abs(x0), abs(x1), 1.0), 1e-9 * max(abs(y0), abs(y1), 1.0)
            if ok.any() and (xs[ok].min() < x0 - slack_x or xs[ok].max() > x1 + slack_x
                             or ys[ok].min() < y0 - slack_y or ys[ok].max() > y1 + slack_y):
                problems.append(f"line {line.get_label()!r} runs outside its axes {ax.get_title()!r}")
    return problems
