"""One look for every figure empbench draws: the palette, the colour maps, the sizes, and how a figure is saved
(a PNG for screens and a PDF beside it for papers).

Colours are the Okabe-Ito set, distinguishable with the common colour-vision deficiencies; landscapes use
``viridis`` (perceptually uniform) and signed differences ``RdBu_r`` centred at 0; masked states are mid grey.
An estimator has one colour in every figure (:func:`estimator_colour`): the reference provider is black, the
others take Paul Tol's *muted* set (nine colours, also safe with colour-vision deficiencies) in the order of their
sorted registered names; an estimator's presets are told apart by marker (:func:`preset_markers`).

Sizes: every figure must stay readable when it is scaled to a paper's column width (:data:`COLUMN_IN`, 3.5 in),
that is its smallest font must be at least :data:`MIN_PT` (5 pt) at that width. The base sizes (:data:`RC`) are
right for a figure up to :func:`native_width` (5.6 in) wide; :func:`figure_style` with the figure's width scales
the fonts up for a wider one. :func:`check` finds what is wrong with a laid-out figure (overlapping texts, texts
too small or outside the figure, data outside its axes or under a legend, axes much wider than their data);
:func:`encode` runs it on every figure when ``EMPBENCH_CHECK_FIGURES`` is set (the test suite sets it).

Reproducibility: :func:`encode` lays a figure out once, freezes that layout, and writes PNG and PDF without any
date or software version, so the same inputs, matplotlib and FreeType give the same bytes.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from empbench.contract.needs import RESOLUTION

ESTIMATE = "#0072B2"  # blue: an estimator's values
REFERENCE = "#000000"  # black: the reference (truth) and its bracket
BRACKET = "#BBBBBB"  # the reference's certified [lower, upper] band
HIGHLIGHT = "#D55E00"  # vermillion: the one thing to look at (a deterministic trajectory, a start)
SERIES = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
#: the estimators' colours (Paul Tol's muted set), in the order of the non-reference estimators' sorted names
ESTIMATOR_SERIES = ("#332288", "#88CCEE", "#44AA99", "#117733", "#999933", "#DDCC77", "#CC6677", "#882255", "#AA4499")
#: an estimator's presets, in sorted order, are told apart by these markers
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h", "<", ">")
LANDSCAPE_CMAP = "viridis"
SIGNED_CMAP = "RdBu_r"
MASKED = "0.6"  # grey for states that are not scored (and for an estimator that is not installed)
GRID_LINES = "0.9"
PNG_DPI = 150
FORMATS = ("png", "pdf")
METADATA: dict[str, dict[str, Any]] = {  # nothing that changes between two runs or two matplotlib versions
    "png": {"Software": None},
    "pdf": {"Creator": None, "Producer": None, "CreationDate": None},
}
CHECK_ENV = "EMPBENCH_CHECK_FIGURES"  # set (the test suite does): every encoded figure is checked, see check()
COLUMN_IN = 3.5  # a paper's column width, inches
MIN_PT = 5.0  # the smallest font, in points, once the figure is scaled to COLUMN_IN wide
MIN_FILL = 0.5  # the data must span at least this share of each axis (where it spans anything)
GUIDE = "_guide"  # label a line that guides the eye (a diagonal) with this prefix: it is not data
GID = "estimator:"  # artists that stand for an estimator carry gid GID + name (see tagged_colours)

RC: dict[str, Any] = {
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
    "legend.fontsize": 8, "legend.title_fontsize": 8, "figure.titlesize": 10, "figure.labelsize": 9,
    "axes.spines.top": False, "axes.spines.right": False,
    "pdf.fonttype": 42,  # TrueType in PDFs: text stays text, editable in a paper's figure
    "svg.hashsalt": "empbench", "image.interpolation": "nearest", "figure.dpi": PNG_DPI,
}
FONT_KEYS = ("font.size", "axes.titlesize", "axes.labelsize", "xtick.labelsize", "ytick.labelsize",
             "legend.fontsize", "legend.title_fontsize", "figure.titlesize", "figure.labelsize")


def series_colour(i: int) -> str:
    """The i-th colour of the palette (cycling)."""
    return SERIES[i % len(SERIES)]


def estimator_colour(name: str) -> str:
    """The colour an estimator has in every figure: black for the reference provider, else its place among the other
    installed estimators' sorted names in :data:`ESTIMATOR_SERIES`; grey for a name that is not installed."""
    from empbench.base.errors import EmpbenchError
    from empbench.contract.registry import get_plugins

    plugins = get_plugins()
    try:
        reference = plugins.reference().name
    except EmpbenchError:
        reference = None
    if name == reference:
        return REFERENCE
    names = sorted(n for n in plugins.estimators if n != reference)
    return ESTIMATOR_SERIES[names.index(name) % len(ESTIMATOR_SERIES)] if name in names else MASKED


def preset_markers(rows: Iterable[tuple[str, str]]) -> dict[tuple[str, str], str]:
    """(estimator, preset) -> marker: each estimator's presets in sorted order take :data:`MARKERS` in turn."""
    by: dict[str, list[str]] = {}
    for estimator, preset in sorted(set(rows)):
        by.setdefault(estimator, []).append(preset)
    return {(e, p): MARKERS[i % len(MARKERS)] for e, presets in by.items() for i, p in enumerate(presets)}


def tag(artist: Any, estimator: str) -> Any:
    """Mark ``artist`` as standing for ``estimator`` (see :func:`tagged_colours`); returns it."""
    artist.set_gid(GID + estimator)
    return artist


def tagged_colours(fig: Any) -> dict[str, set[str]]:
    """estimator -> the colours (hex) of the artists tagged with it (:func:`tag`) in ``fig``."""
    from matplotlib.collections import Collection
    from matplotlib.colors import to_hex
    from matplotlib.lines import Line2D

    out: dict[str, set[str]] = {}
    for artist in fig.findobj(lambda a: str(a.get_gid() or "").startswith(GID)):
        name = str(artist.get_gid())[len(GID):]
        if isinstance(artist, Line2D):
            colours = [artist.get_color()]
        elif isinstance(artist, Collection):
            colours = list(np.atleast_2d(np.asarray(artist.get_edgecolor(), dtype=float)))
        else:
            colours = [artist.get_edgecolor()]
        out.setdefault(name, set()).update(to_hex(c) for c in colours)
    return out


def cmap(name: str = LANDSCAPE_CMAP) -> Any:
    """A matplotlib colour map with masked (NaN) values drawn in :data:`MASKED`."""
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=MASKED)


def colour_limits(values: Any, *, signed: bool = False) -> dict[str, float]:
    """``vmin``/``vmax`` for an image of ``values``: their finite range, symmetric about 0 when ``signed``; a
    constant (to round-off) landscape gets a range around its value, so its colour bar reads that value rather than
    an offset and round-off ticks."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"vmin": -1.0, "vmax": 1.0} if signed else {"vmin": 0.0, "vmax": 1.0}
    if signed:  # errors below the scores' resolution are none: they get a scale of +-RESOLUTION, not round-off
        lim = max(float(np.abs(v).max()), RESOLUTION)
        return {"vmin": -lim, "vmax": lim}
    lo, hi = float(v.min()), float(v.max())
    if hi - lo <= 1e-9 * max(1.0, abs(hi)):
        pad = 0.01 * max(1.0, abs(hi))
        lo, hi = lo - pad, hi + pad
    return {"vmin": lo, "vmax": hi}


def native_width() -> float:
    """The widest figure (inches) the base sizes keep readable at :data:`COLUMN_IN`."""
    return COLUMN_IN * min(float(RC[k]) for k in FONT_KEYS) / MIN_PT


def rc(width: float | None = None) -> dict[str, Any]:
    """:data:`RC` with every font scaled for a figure ``width`` inches wide (unchanged up to :func:`native_width`)."""
    scale = max(1.0, (width or 0.0) / native_width())
    return {**RC, **{k: math.ceil(float(RC[k]) * scale * 10 - 1e-6) / 10 for k in FONT_KEYS}}


def size(kind: str = "small") -> float:
    """A font size of the style in force: ``small`` (ticks, legends, notes: the smallest allowed), ``label`` or
    ``title``."""
    import matplotlib

    key = {"small": "xtick.labelsize", "label": "axes.labelsize", "title": "axes.titlesize"}[kind]
    return float(matplotlib.rcParams[key])  # type: ignore[index]  # typed as literal keys


@contextlib.contextmanager
def figure_style(width: float | None = None) -> Iterator[Any]:
    """matplotlib (Agg) with empbench's sizes applied (fonts scaled for a figure ``width`` inches wide); yields
    ``pyplot``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with plt.rc_context(rc(width)):  # type: ignore[arg-type]  # matplotlib types the keys as literals
        yield plt


def wrap(text: str, width_in: float, fontsize: float | None = None) -> str:
    """``text`` broken into lines no wider than ``width_in`` inches at ``fontsize`` (default: the style's small
    size): at spaces, and a word wider than the line (a path) after a ``/``, ``-`` or ``_``, or anywhere as a last
    resort; existing line breaks are kept."""
    import re

    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    prop = FontProperties(size=fontsize or size("small"))
    measure = TextToPath()

    def inches(s: str) -> float:
        return float(measure.get_text_width_height_descent(s, prop, ismath=False)[0]) / 72.0

    def pieces(word: str) -> list[str]:
        """A word as parts that each fit, to be joined without spaces."""
        if inches(word) <= width_in:
            return [word]
        parts = [q for q in re.split(r"(?<=[/_-])", word) if q]
        out: list[str] = []
        for part in parts:
            while inches(part) > width_in and len(part) > 1:
                cut = max(k for k in range(1, len(part) + 1) if k == 1 or inches(part[:k]) <= width_in)
                out.append(part[:cut])
                part = part[cut:]
            if out and inches(out[-1] + part) <= width_in:
                out[-1] += part
            else:
                out.append(part)
        return out

    lines = []
    for para in text.split("\n"):
        line = ""
        for word in para.split(" "):
            for k, piece in enumerate(pieces(word)):
                trial = (f"{line} {piece}" if k == 0 else line + piece) if line else piece
                if line and inches(trial) > width_in:
                    lines.append(line)
                    line = piece
                else:
                    line = trial
        lines.append(line)
    return "\n".join(lines)


def fitted(values: Iterable[float], *, pad: float = 0.06, log: bool = False,
           bounds: tuple[float, float] = (-math.inf, math.inf)) -> tuple[float, float] | None:
    """Axis limits that fit ``values`` with a margin of ``pad`` of their span on each side (a factor on a log
    axis), kept within ``bounds``; None for no finite value."""
    v = np.asarray(list(values), dtype=float)
    v = v[np.isfinite(v) & ((v > 0) if log else True)]
    if not v.size:
        return None
    lo, hi = float(v.min()), float(v.max())
    if log:
        span = math.log10(hi / lo) or 1.0
        lo, hi = lo / 10 ** (pad * span), hi * 10 ** (pad * span)
    else:
        span = (hi - lo) or max(abs(hi), 1.0) * 0.2
        lo, hi = lo - pad * span, hi + pad * span
    return max(lo, bounds[0]), min(hi, bounds[1])


def log_label(x: float, _pos: Any = None) -> str:
    """A log axis's tick label: a plain number between 1e-3 and 1e4, a power of ten otherwise."""
    if 1e-3 <= x < 1e4:
        return f"{x:g}"
    k = round(math.log10(x))
    return f"$10^{{{k}}}$" if math.isclose(x, 10.0 ** k) else f"{x:.0e}"


def _label_chars(x: float) -> float:
    """About how many characters wide :func:`log_label` draws ``x`` (a superscript counts 0.7)."""
    text = log_label(x)
    if text.startswith("$10^"):
        return 2 + 0.7 * len(text[5:-2])
    return len(text)


def _log_steps() -> Any:
    """A matplotlib locator for log axes (see :func:`log_ticks`), made on first use (matplotlib is imported late)."""
    from matplotlib.ticker import Locator

    class LogSteps(Locator):
        """Major ticks of a log axis at the densest of 1-2-3-4-5-6-8, 1-2-5, 1-3, decade, and every 2nd, 3rd,
        5th or 10th decade steps whose closest two labels still leave the widest label's room (and a gap) between
        them at the axis's drawn length and tick-label size."""

        def __call__(self) -> Any:
            axis: Any = self.axis
            lo, hi = sorted(axis.get_view_interval())
            return self.tick_values(lo, hi)

        def tick_values(self, vmin: float, vmax: float) -> Any:
            lo, hi = sorted((vmin, vmax))
            if not (lo > 0 and hi > lo):
                return []
            axis: Any = self.axis
            axes = axis.axes
            box = axes.get_window_extent()
            horizontal = axis.axis_name == "x"
            length_pt = (box.width if horizontal else box.height) * 72.0 / axes.figure.dpi
            label_pt = float(axis.get_major_ticks(1)[0].label1.get_fontsize())
            span = math.log10(hi / lo)
            first, last = math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1
            steps: list[list[float]] = [[m * 10.0 ** k for k in range(first, last + 1) for m in mantissas]
                                        for mantissas in ((1, 2, 3, 4, 5, 6, 8), (1, 2, 5), (1, 3), (1,))]
            steps += [[10.0 ** k for k in range(first, last + 1) if k % stride == 0] for stride in (2, 3, 5, 10)]
            candidates = []
            for ticks in steps:
                ticks = [t for t in ticks if lo <= t <= hi * (1 + 1e-12)]
                if len(ticks) < 2:
                    continue
                candidates.append(ticks)
                # room for the widest label (x: its characters, y: one line) and a gap, in points
                need = label_pt * ((0.62 * max(_label_chars(t) for t in ticks) + 1.0) if horizontal else 1.8)
                if float(np.min(np.diff(np.log10(ticks)))) / span * length_pt >= need:
                    return ticks
            return candidates[-1] if candidates else []

    return LogSteps()


def log_ticks(axis: Any, lo: float | None = None, hi: float | None = None) -> None:
    """Tick a log ``axis`` with labels that cannot collide: the densest of 1-2-3-4-5-6-8, 1-2-5, 1-3, decade and
    sparser decade steps that leaves a label's room between labels at the axis's drawn length; labels by
    :func:`log_label`; minor ticks unlabelled. (``lo`` and ``hi`` are accepted for callers that know the
    limits; the locator reads the axis's own.)"""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    del lo, hi
    axis.set_major_locator(_log_steps())
    axis.set_major_formatter(FuncFormatter(log_label))
    axis.set_minor_locator(LogLocator(subs="auto"))
    axis.set_minor_formatter(NullFormatter())


def layout(fig: Any) -> Any:
    """Lay ``fig`` out once (its own layout engine, else ``tight_layout``) and freeze that layout, so that checking
    and saving (PNG, then PDF) draw the same thing; returns ``fig``."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.canvas.draw()
    fig.set_layout_engine("none")
    return fig


def encode(fig: Any, formats: tuple[str, ...] = FORMATS) -> dict[str, bytes]:
    """Lay out (:func:`layout`), check (where ``EMPBENCH_CHECK_FIGURES`` is set), encode (PNG at :data:`PNG_DPI`,
    PDF as vectors, neither with a date or version) and close a figure: format -> bytes."""
    import matplotlib.pyplot as plt

    layout(fig)
    if os.environ.get(CHECK_ENV):
        problems = check(fig)
        if problems:
            plt.close(fig)
            raise AssertionError("figure check failed: " + "; ".join(problems))
    out = {}
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, metadata=METADATA.get(fmt))
        out[fmt] = buf.getvalue()
    plt.close(fig)
    return out


def png_bytes(fig: Any) -> bytes:
    """The figure as PNG only (for recordings and thumbnails)."""
    return encode(fig, ("png",))["png"]


def _texts(fig: Any, renderer: Any) -> list[tuple[str, Any, Any]]:
    """(short text, its window box, the Text) of every visible, non-empty text of a drawn figure."""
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
    found = []
    for text in sorted(set(fig.findobj(Text)), key=lambda t: (str(t.get_text()), id(t))):
        hidden = (not text.get_visible() or id(text) in out_of_view
                  or (text.axes is not None and not text.axes.get_visible()))
        if hidden or not str(text.get_text()).strip():
            continue
        box = text.get_window_extent(renderer)
        if box.width > 0 and box.height > 0:
            found.append((str(text.get_text()).strip().replace("\n", " ")[:40], box, text))
    return found


def _data(ax: Any) -> tuple[np.ndarray, np.ndarray]:
    """(points in data coordinates, points in display coordinates) of an axes' data: the vertices of its lines in
    data coordinates (not axhline or axvline; a line labelled ``_guide...``, such as a diagonal, is a guide, not data)
    and its scatter points, error bars and filled bands (fill_between)."""
    from matplotlib.collections import LineCollection, PathCollection, PolyCollection

    data, shown = [], []
    for line in ax.get_lines():
        if str(line.get_label()).startswith(GUIDE) or line.get_transform() != ax.transData:
            continue
        xy = np.column_stack([np.asarray(v, dtype=float) for v in line.get_data()])
        data.append(xy)
    for coll in ax.collections:
        if isinstance(coll, PathCollection) and coll.get_offset_transform() == ax.transData:
            data.append(np.asarray(coll.get_offsets(), dtype=float).reshape(-1, 2))
        elif isinstance(coll, (LineCollection, PolyCollection)) and coll.get_transform() == ax.transData:
            data += [np.asarray(p.vertices, dtype=float) for p in coll.get_paths()]
    pts = np.concatenate(data) if data else np.zeros((0, 2))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if ax.get_xscale() == "log" or ax.get_yscale() == "log":
        pts = pts[((pts[:, 0] > 0) | (ax.get_xscale() != "log")) & ((pts[:, 1] > 0) | (ax.get_yscale() != "log"))]
    if pts.size:
        shown.append(ax.transData.transform(pts))
    return pts, (shown[0] if shown else np.zeros((0, 2)))


def _is_number(text: str) -> bool:
    try:
        float(text.replace("\u2212", "-"))
    except ValueError:
        return False
    return True


def check(fig: Any) -> list[str]:
    """What is wrong with a laid-out figure (empty: nothing): pairs of visible texts whose boxes overlap (titles,
    labels, tick labels, legend entries, annotations); texts smaller than :data:`MIN_PT` once the figure is scaled
    to :data:`COLUMN_IN` wide, or reaching outside the figure; labelled lines and scatter points outside their axes'
    limits; data under a legend; data that spans less than :data:`MIN_FILL` of an axis it varies along (axes that
    show an image fit the image instead, and categorical axes are spaced by their rows)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = _texts(fig, renderer)
    from matplotlib.ticker import FixedLocator

    # a hair's slack: touching is not overlapping
    boxes = [(name, box.shrunk(0.96, 0.9)) for name, box, _ in texts]
    problems = [f"text {a!r} overlaps {b!r}" for i, (a, box_a) in enumerate(boxes)
                for b, box_b in boxes[i + 1:] if box_a.overlaps(box_b)]
    width_in = float(fig.get_figwidth())
    frame = fig.bbox.padded(1.0)
    for name, box, text in texts:
        at_column = float(text.get_fontsize()) * COLUMN_IN / width_in
        if at_column < MIN_PT - 1e-6:
            problems.append(f"text {name!r} is {at_column:.1f} pt at {COLUMN_IN} in wide (< {MIN_PT} pt)")
        if not (frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1):
            problems.append(f"text {name!r} reaches outside the figure")
    legends = [leg for leg in [*(ax.get_legend() for ax in fig.axes), *fig.legends] if leg and leg.get_visible()]
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        title = ax.get_title() or ax.get_label()
        pts, shown = _data(ax)
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        slack_x, slack_y = 1e-9 * max(abs(x0), abs(x1), 1.0), 1e-9 * max(abs(y0), abs(y1), 1.0)
        if pts.size and (pts[:, 0].min() < x0 - slack_x or pts[:, 0].max() > x1 + slack_x
                         or pts[:, 1].min() < y0 - slack_y or pts[:, 1].max() > y1 + slack_y):
            problems.append(f"data runs outside its axes {title!r}")
        for leg in legends:
            box = leg.get_window_extent(renderer)
            if shown.size and ((shown[:, 0] > box.x0) & (shown[:, 0] < box.x1) & (shown[:, 1] > box.y0)
                               & (shown[:, 1] < box.y1)).any():
                problems.append(f"a legend covers data of the axes {title!r}")
        frac = (ax.transData + ax.transAxes.inverted()).transform(pts) if pts.size else pts
        for k, axis in enumerate("xy"):
            names = [t.get_text() for t in (ax.get_xticklabels, ax.get_yticklabels)[k]() if t.get_text()]
            if isinstance((ax.xaxis, ax.yaxis)[k].get_major_locator(), FixedLocator) and names and not any(
                    map(_is_number, names)):
                continue  # a categorical axis (a named tick a row): its rows are spaced, not fitted
            if pts.size and not ax.images and np.ptp(pts[:, k]) > 1e-9 * max(1.0, float(np.abs(pts[:, k]).max())):
                fill = float(np.ptp(frac[:, k]))
                if fill < MIN_FILL:
                    problems.append(f"the data spans {fill:.0%} of the {axis} axis of {title!r} "
                                    f"(< {MIN_FILL:.0%}): fit the axis to the data")
    return problems
