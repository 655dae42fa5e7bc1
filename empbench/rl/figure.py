"""The PNG of an RL run: evaluation trajectories over the reward's landscape (seed Figs. 4-5) and learning curves."""

from __future__ import annotations

from typing import Any

import numpy as np

from empbench.contract.scene import Grid, Scene
from empbench.rl.tasks import Episode
from empbench.viewing.figures import png_bytes


def rl_figure(scene: Scene, grid: Grid, landscape: np.ndarray, episodes: list[Episode], greedy: Episode,
              curve: list[dict[str, Any]], curve_keys: tuple[str, ...], *, title: str = "") -> bytes:
    """PNG bytes: left, the landscape (nats) with the sampled episodes (thin white) and the deterministic one
    (red) drawn over it, start marked; right, the evaluation metrics against PPO steps."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax, cax) = plt.subplots(1, 2, figsize=(11, 4.4))
    varying = grid.varying
    if len(varying) == 2:
        i, j = varying
        xs, ys = grid.axes[i], grid.axes[j]
        img = np.asarray(landscape, dtype=float).reshape(len(xs), len(ys)).T
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.6")
        im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=[xs[0], xs[-1], ys[0], ys[-1]],
                       aspect="auto", cmap=cmap, interpolation="nearest")
        fig.colorbar(im, ax=ax, label="empowerment (nats)")
        for k, ep in enumerate(episodes + [greedy]):
            pts = scene.wrap(ep.states)[:, [i, j]]
            # break the line where a wrapped angle jumps across the grid
            jump = np.abs(np.diff(pts, axis=0)) > np.array([np.ptp(xs), np.ptp(ys)]) / 2
            pts = pts.astype(float).copy()
            segs = np.split(pts, np.flatnonzero(jump.any(axis=1)) + 1)
            last = k == len(episodes)
            for seg in segs:
                ax.plot(seg[:, 0], seg[:, 1], color="red" if last else "white", lw=1.4 if last else 0.6,
                        alpha=1.0 if last else 0.6)
            if not last:
                ax.scatter(pts[:, 0], pts[:, 1], s=2, color="black", alpha=0.3)
        s0 = scene.wrap(greedy.states[0])
        ax.scatter([s0[i]], [s0[j]], marker="*", s=120, color="orange", zorder=5, label="start")
        ax.set_xlim(xs[0], xs[-1])
        ax.set_ylim(ys[0], ys[-1])
        ax.set_xlabel(grid.labels[i])
        ax.set_ylabel(grid.labels[j])
        ax.set_title("evaluation trajectories (red: deterministic)")
    else:
        ax.text(0.5, 0.5, "grid is not 2-D; no landscape picture", ha="center")
    steps = [c["step"] for c in curve]
    for key in curve_keys:
        vals = [c.get(key, np.nan) for c in curve]
        if np.isfinite(np.asarray(vals, dtype=float)).any():
            cax.plot(steps, vals, marker="o", ms=3, label=key)
    cax.set_xlabel("PPO env steps")
    cax.set_title("evaluation during training")
    cax.grid(alpha=0.3)
    if curve:
        cax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return png_bytes(fig)
