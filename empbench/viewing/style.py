"""One look for every figure empbench draws: the palette, the colour maps, the sizes, and how a figure is saved
(a PNG for screens and a PDF beside it for papers).

Colours are the Okabe-Ito set, distinguishable with the common colour-vision deficiencies; landscapes use
``viridis`` (perceptually uniform) and signed differences ``RdBu_r`` centred at 0; masked states are mid grey.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from typing import Any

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

RC: dict[str, Any] = {
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "xtick.labelsize": 8, "ytick.labelsize": 8,
    "legend.fontsize": 8, "figure.titlesize": 10, "axes.spines.top": False, "axes.spines.right": False,
    "pdf.fonttype": 42,  # TrueType in PDFs: text stays text, editable in a paper's figure
}


def series_colour(i: int) -> str:
    """The i-th colour of the palette (cycling)."""
    return SERIES[i % len(SERIES)]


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
