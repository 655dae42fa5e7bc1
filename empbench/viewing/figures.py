"""Static figures (matplotlib, Agg): the estimate | reference | difference landscape panel of a run."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from empbench.contract.scene import Grid


def landscape_figure(grid: Grid, panels: dict[str, np.ndarray], *, title: str = "") -> bytes:
    """PNG bytes with one image per panel over the grid's two varying axes, each with axes and a colour bar.

    Panels whose name is ``error`` use a diverging map centred at 0. Masked (NaN) states are grey. Grids that
    do not vary in exactly two components get a text-only figure saying so.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    varying = grid.varying
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    if len(varying) != 2:
        axes[0, 0].text(0.5, 0.5, f"grid varies in {len(varying)} components; no 2-D picture", ha="center")
    else:
        i, j = varying
        xs, ys = grid.axes[i], grid.axes[j]
        shape2 = (len(xs), len(ys))
        extent = [xs[0], xs[-1], ys[0], ys[-1]]
        for ax, (name, values) in zip(axes[0], panels.items()):
            img = np.asarray(values, dtype=float).reshape(shape2).T  # rows = y
            cmap = plt.get_cmap("RdBu_r" if name == "error" else "viridis").with_extremes(bad="0.6")
            kwargs = {}
            if name == "error":
                lim = float(np.nanmax(np.abs(img))) if np.isfinite(img).any() else 1.0
                kwargs = {"vmin": -lim, "vmax": lim}
            im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=extent, aspect="auto", cmap=cmap,
                           interpolation="nearest", **kwargs)
            label = {"error": "affine-fitted estimate - reference (nats)"}.get(name, f"{name} (nats)")
            fig.colorbar(im, ax=ax, label=label)
            ax.set_xlabel(grid.labels[i])
            ax.set_ylabel(grid.labels[j])
            ax.set_title(name)
    if title:
        fig.suptitle(title)
    return png_bytes(fig)


def png_bytes(fig) -> bytes:  # noqa: ANN001 - a matplotlib Figure
    """Lay out, encode as PNG (100 dpi) and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def prediction_panels(start: np.ndarray, true: np.ndarray, predicted: np.ndarray, labels: list[str], *,
                      title: str = "", path: str | Path | None = None) -> np.ndarray:
    """The seed's Fig. 3 layout: the start frame, then for each action sequence the true frame at t+k above the
    model's decoded prediction. Frames are RGB floats in [0, 1] (``start`` uint8 or float); returns the figure as
    an RGB uint8 image, and writes it as PNG to ``path`` when given."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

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
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]  # Agg's canvas
    if path is not None:
        from empbench.base.atomic import write_bytes

        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        write_bytes(path, buf.getvalue())
    plt.close(fig)
    return image
