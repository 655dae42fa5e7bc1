"""Static figures (matplotlib, Agg): the estimate | reference | difference landscape panel of a run."""

from __future__ import annotations

import io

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
