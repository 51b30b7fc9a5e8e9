"""A PNG that shows a clip: skeleton snapshots from the side and from above, and the heights of the
root, head and soles over time. Enough to see whether a retargeted motion looks right."""

from __future__ import annotations

import os

import numpy as np

from mjxrestore.humanoid.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from mjxrestore.motion.kinematics import joint_positions
from mjxrestore.motion.processing import lowest_sole_height


def plot_clip(clip, path: str, num_snapshots: int = 8, title: str | None = None) -> str:
    """Write a PNG of `clip` to `path` and return the path.

    Top row: `num_snapshots` poses side by side seen from the side (x-z plane, later frames shifted
    right by their own root x so the path reads left to right). Middle: the path from above (x-y).
    Bottom: heights over time (pelvis, head, lowest sole).
    """
    import matplotlib  # local: the Agg backend is chosen here, not at import (as viz.plots)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = np.asarray(joint_positions(clip))
    T = pos.shape[0]
    frames = np.linspace(0, T - 1, num_snapshots).round().astype(int)
    fig = plt.figure(figsize=(2.0 * num_snapshots, 9))
    grid = fig.add_gridspec(3, num_snapshots, height_ratios=[3, 2, 1.5])
    left = {j for n, j in JOINT_INDEX.items() if n.startswith("L_")}
    zmax = max(2.0, float(pos[..., 2].max()) + 0.1)
    for k, t in enumerate(frames):
        ax = fig.add_subplot(grid[0, k])
        p = pos[t]
        cx = p[0, 0]
        for j, par in enumerate(PARENTS):
            if par < 0:
                continue
            color = "tab:blue" if j in left else ("tab:red" if JOINT_NAMES[j].startswith("R_") else "k")
            ax.plot([p[par, 0] - cx, p[j, 0] - cx], [p[par, 2], p[j, 2]], color=color, lw=2)
        ax.axhline(0.0, color="0.6", lw=1)
        ax.set_xlim(-1.0, 1.0)
        ax.set_ylim(-0.1, zmax)
        ax.set_aspect("equal")
        ax.set_title(f"t={t / clip.fps:.2f}s", fontsize=8)
        ax.tick_params(labelsize=6)
    ax = fig.add_subplot(grid[1, :])
    ax.plot(pos[:, 0, 0], pos[:, 0, 1], "k-", lw=1, label="pelvis")
    for name, c in (("L_Ankle", "tab:blue"), ("R_Ankle", "tab:red")):
        j = JOINT_INDEX[name]
        ax.plot(pos[:, j, 0], pos[:, j, 1], color=c, lw=0.8, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x forward (m)")
    ax.set_ylabel("y left (m)")
    ax.legend(fontsize=7, loc="best")
    ax = fig.add_subplot(grid[2, :])
    t = np.arange(T) / clip.fps
    ax.plot(t, pos[:, 0, 2], label="pelvis z")
    ax.plot(t, pos[:, JOINT_INDEX["Head"], 2], label="head z")
    ax.plot(t, np.asarray(lowest_sole_height(pos)), label="lowest sole z")
    ax.axhline(0.0, color="0.6", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height (m)")
    ax.legend(fontsize=7, loc="best", ncol=3)
    fig.suptitle(title or f"{clip.name}: {T} frames at {clip.fps:g} fps")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path

