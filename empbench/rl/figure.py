"""The figure of an RL run (PNG, with a PDF beside it): evaluation trajectories over the reward's landscape (seed
Figs. 4-5) and learning curves, in the style of :mod:`empbench.viewing.style`."""

from __future__ import annotations

from typing import Any

import numpy as np

from empbench.contract.scene import Grid, Scene
from empbench.rl.tasks import Episode
from empbench.viewing import style

WIDTH = 6.4  # inches


def draw_rl(scene: Scene, grid: Grid, landscape: np.ndarray, episodes: list[Episode], greedy: Episode,
            curve: list[dict[str, Any]], curve_keys: tuple[str, ...], *, title: str = "") -> Any:
    """The RL figure (see :func:`rl_figure`), laid out but not encoded."""
    from matplotlib.lines import Line2D

    with style.figure_style(WIDTH) as plt:
        fig, (ax, cax) = plt.subplots(1, 2, figsize=(WIDTH, 3.8), layout="constrained", width_ratios=[1.35, 1])
        varying = grid.varying
        if len(varying) == 2:
            i, j = varying
            xs, ys = grid.axes[i], grid.axes[j]
            img = np.asarray(landscape, dtype=float).reshape(len(xs), len(ys)).T
            im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=[xs[0], xs[-1], ys[0], ys[-1]],
                           aspect="auto", cmap=style.cmap(), interpolation="nearest", **style.colour_limits(img))
            fig.colorbar(im, ax=ax, label="empowerment (nats)", fraction=0.08, pad=0.03)
            lo, hi = np.array([xs[0], ys[0]], dtype=float), np.array([xs[-1], ys[-1]], dtype=float)
            for k, ep in enumerate(episodes + [greedy]):
                pts = scene.wrap(ep.states)[:, [i, j]].astype(float)
                lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
                # break the line where a wrapped angle jumps across the grid
                jump = np.abs(np.diff(pts, axis=0)) > np.array([np.ptp(xs), np.ptp(ys)]) / 2
                last = k == len(episodes)
                for seg in np.split(pts, np.flatnonzero(jump.any(axis=1)) + 1):
                    ax.plot(seg[:, 0], seg[:, 1], color=style.HIGHLIGHT if last else "white",
                            lw=1.4 if last else 0.6, alpha=1.0 if last else 0.6)
                if not last:
                    ax.scatter(pts[:, 0], pts[:, 1], s=2, color="black", alpha=0.3)
            s0 = scene.wrap(greedy.states[0])
            ax.scatter([s0[i]], [s0[j]], marker="*", s=110, color=style.HIGHLIGHT, edgecolors="white",
                       linewidths=0.8, zorder=5)
            ax.set_xlim(lo[0], hi[0])  # the grid, and wherever an episode went beyond it
            ax.set_ylim(lo[1], hi[1])
            ax.set_xlabel(grid.labels[i])
            ax.set_ylabel(grid.labels[j])
            ax.set_title("evaluation trajectories")
            handles = [Line2D([], [], color="0.5", lw=0.8, label="sampled episode"),
                       Line2D([], [], color=style.HIGHLIGHT, lw=1.4, label="deterministic episode"),
                       Line2D([], [], ls="", marker="*", ms=8, color=style.HIGHLIGHT, label="start")]
        else:
            handles = []
            ax.set_axis_off()
            ax.text(0.5, 0.5, "grid is not 2-D:\nno landscape picture", ha="center", va="center",
                    transform=ax.transAxes)
        steps = [c["step"] for c in curve]
        for k, key in enumerate(curve_keys):
            vals = [c.get(key, np.nan) for c in curve]
            if np.isfinite(np.asarray(vals, dtype=float)).any():
                cax.plot(steps, vals, marker=style.MARKERS[k % len(style.MARKERS)], ms=3,
                         color=style.series_colour(k), label=key)
        cax.set_xlabel("PPO env steps")
        cax.set_title("learning curve")
        cax.grid(True, color=style.GRID_LINES)
        handles += cax.get_lines()
        if handles:  # one legend for both panels, below them
            fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False)
        if title:
            fig.suptitle(style.wrap(title, 0.95 * WIDTH, style.size("title")))
        return fig


def rl_figure(scene: Scene, grid: Grid, landscape: np.ndarray, episodes: list[Episode], greedy: Episode,
              curve: list[dict[str, Any]], curve_keys: tuple[str, ...], *, title: str = "") -> dict[str, bytes]:
    """``{"png": ..., "pdf": ...}``: left, the landscape (nats) with the sampled episodes (thin white) and the
    deterministic one (vermillion) drawn over it, start marked; right, the evaluation metrics against PPO steps."""
    return style.encode(draw_rl(scene, grid, landscape, episodes, greedy, curve, curve_keys, title=title))
