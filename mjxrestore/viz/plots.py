"""Diagnostic plots (matplotlib, Agg): per-frame 2D scores with the flawed frames shaded, foot
heights and contacts, root height, and metric bars of a benchmark table.

Every plot function takes clips (a Clip, or a dict label -> Clip to overlay several, e.g. clean and
degraded), writes one PNG and returns its path. Skeleton snapshots: `viz.skeleton_plot.plot_clip`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import jax
import numpy as np

from mjxrestore.metrics import body
from mjxrestore.metrics import keypoints as kp
from mjxrestore.metrics.body import SOLE_POINTS, lowest_point_height, sole_points
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import forward_kinematics

DEFAULT_BAR_METRICS = ("wa_mpjpe", "w_mpjpe", "mpjpe", "pa_mpjpe", "accel", "oks", "mps", "gp",
                       "float", "fs", "sp")


def _plt():
    # Local: the Agg backend is chosen when a plot is drawn, not when this module is imported
    # (importing it leaves a notebook's matplotlib backend alone).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _named(clips) -> dict:
    if isinstance(clips, Clip):
        return {clips.name: clips}
    clips = dict(clips)
    if not clips:
        raise ValueError("plot: need at least one clip")
    return clips


def _save(fig, path: str) -> str:
    plt = _plt()
    path = os.path.abspath(os.fspath(path))
    if not path.lower().endswith(".png"):
        plt.close(fig)
        raise ValueError(f"plot: {path}: output must be a .png file")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = os.path.join(os.path.dirname(path), f".tmp-{os.getpid()}-{os.path.basename(path)}")
    try:
        fig.savefig(tmp, dpi=90, format="png")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def segments(flags) -> list[tuple[int, int]]:
    """Runs of consecutive True frames in flags [T] as half-open (start, stop) index pairs."""
    f = np.asarray(flags, bool).astype(np.int8)
    edges = np.diff(np.concatenate([[0], f, [0]]))
    return list(zip(np.nonzero(edges == 1)[0].tolist(), np.nonzero(edges == -1)[0].tolist()))


def _shade(ax, flagged, fps: float, color="tab:red", label="flawed"):
    for k, (a, b) in enumerate(segments(flagged)):
        ax.axvspan((a - 0.5) / fps, (b - 0.5) / fps, color=color, alpha=0.15,
                   label=label if k == 0 else None, lw=0)


def _frame_scores(root_pos, local_rot, keypoints, masks, K, Rc, t):
    pos, rot = forward_kinematics(root_pos, local_rot)
    uv, _ = kp.project_coco(pos, rot, K, Rc, t)
    oks, has = kp.oks_per_frame(uv, keypoints)
    share = kp.mask_share_per_frame(body.surface_points(pos, rot), masks, K, Rc, t)
    return oks, has, share


def frame_scores(clip, keypoints, masks, cam_K, cam_R, cam_t) -> dict:
    """Per-frame OKS against 2D keypoints [T, 17, 3] and mask share (MPS) against masks [T, H, W]
    of a clip seen by the camera (K [3, 3], R [T, 3, 3], t [T, 3]); dict of numpy [T] arrays
    (`has_keypoints` marks frames with a visible keypoint; OKS is 0 elsewhere)."""
    oks, has, share = jax.device_get(jax.jit(_frame_scores)(
        clip.root_pos, clip.local_rot, keypoints, masks, cam_K, cam_R, cam_t))
    return dict(oks=np.asarray(oks), has_keypoints=np.asarray(has), mps=np.asarray(share))


def plot_scores(scores: Mapping[str, Mapping[str, np.ndarray]], fps: float, path: str,
                flawed=None, title: str | None = None) -> str:
    """Per-frame OKS (top) and MPS (bottom) of several motions, flawed frames [T] shaded.

    scores: label -> `frame_scores(...)` dict (or any dict with 'oks' and 'mps' [T]).
    """
    plt = _plt()
    if not scores:
        raise ValueError("plot_scores: need at least one series")
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for ax, key, name in ((axes[0], "oks", "OKS"), (axes[1], "mps", "MPS (mask share)")):
        for label, s in scores.items():
            if key not in s:
                raise ValueError(f"plot_scores: series '{label}' has no '{key}'")
            v = np.asarray(s[key], float)
            ax.plot(np.arange(len(v)) / fps, v, lw=1.2, label=f"{label} (mean {v.mean():.3f})")
        if flawed is not None:
            _shade(ax, flawed, fps)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel(name)
        ax.legend(fontsize=7, loc="lower left")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time (s)")
    fig.suptitle(title or "2D agreement with the video per frame")
    fig.tight_layout()
    return _save(fig, path)


def plot_feet(clips, path: str, threshold: float = 0.03, title: str | None = None) -> str:
    """Sole heights (heel and toe of both feet, `metrics.body.sole_points`) over time and, below,
    the frames where each sole point is in contact (height < `threshold` m), per clip."""
    plt = _plt()

    clips = _named(clips)
    n = len(clips)
    fig, axes = plt.subplots(2, n, figsize=(6 * n, 5.5), squeeze=False,
                             gridspec_kw=dict(height_ratios=[3, 1]))
    colors = ("tab:blue", "tab:cyan", "tab:red", "tab:orange")
    for k, (label, clip) in enumerate(clips.items()):
        pos, rot = forward_kinematics(clip.root_pos, clip.local_rot)
        soles = np.asarray(jax.device_get(sole_points(pos, rot)))  # [T, 4, 3]
        t = np.arange(clip.num_frames) / clip.fps
        ax = axes[0, k]
        for i, name in enumerate(SOLE_POINTS):
            ax.plot(t, soles[:, i, 2], color=colors[i], lw=1, label=name)
        ax.axhline(0.0, color="0.4", lw=1)
        ax.axhline(threshold, color="0.6", lw=0.8, ls="--", label=f"contact < {threshold:g} m")
        ax.set_ylabel("height (m)")
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7, ncol=3, loc="upper right")
        ax.grid(alpha=0.3)
        ax = axes[1, k]
        contact = soles[..., 2] < threshold  # [T, 4]
        for i in range(len(SOLE_POINTS)):
            for a, b in segments(contact[:, i]):
                ax.broken_barh([((a - 0.5) / clip.fps, (b - a) / clip.fps)], (i - 0.4, 0.8),
                               color=colors[i])
        ax.set_yticks(range(len(SOLE_POINTS)), SOLE_POINTS, fontsize=7)
        ax.set_ylim(-0.6, len(SOLE_POINTS) - 0.4)
        ax.set_xlim(t[0] - 0.5 / clip.fps, t[-1] + 0.5 / clip.fps)
        ax.set_xlabel("time (s)")
    fig.suptitle(title or "foot heights and contacts")
    fig.tight_layout()
    return _save(fig, path)


def plot_root_height(clips, path: str, title: str | None = None) -> str:
    """Pelvis height (solid) and the lowest body point's height (dashed: below 0 is ground
    penetration, well above 0 floating or flight) over time, clips overlaid."""
    plt = _plt()

    clips = _named(clips)
    fig, ax = plt.subplots(figsize=(10, 4))
    for k, (label, clip) in enumerate(clips.items()):
        pos, rot = forward_kinematics(clip.root_pos, clip.local_rot)
        low = np.asarray(jax.device_get(lowest_point_height(pos, rot)))
        t = np.arange(clip.num_frames) / clip.fps
        color = f"C{k}"
        ax.plot(t, np.asarray(clip.root_pos)[:, 2], color=color, lw=1.5, label=f"{label}: pelvis")
        ax.plot(t, low, color=color, lw=1, ls="--", label=f"{label}: lowest point")
    ax.axhline(0.0, color="0.4", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height (m)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.suptitle(title or "root height")
    fig.tight_layout()
    return _save(fig, path)


def plot_metric_bars(table: Mapping[str, Mapping[str, float]], path: str, metrics=None,
                     labels: Mapping[str, str] | None = None, title: str | None = None) -> str:
    """One small bar chart per metric with one bar per row (e.g. clean / input / restored).

    table: row -> {metric: value} (e.g. the `rows` of a benchmark summary.json; missing or
    non-finite values are drawn as empty bars). metrics: which keys, in order (default
    DEFAULT_BAR_METRICS that the table has); labels: metric -> axis title.
    """
    plt = _plt()
    if not table:
        raise ValueError("plot_metric_bars: empty table")
    rows = list(table)
    present = {k for r in rows for k in table[r]}
    metrics = list(metrics) if metrics else [m for m in DEFAULT_BAR_METRICS if m in present]
    missing = [m for m in metrics if m not in present]
    if missing or not metrics:
        raise ValueError(f"plot_metric_bars: metrics {missing or '(none)'} not in the table; it "
                         f"has {sorted(present)}")
    labels = dict(labels or {})
    cols = min(len(metrics), 4)
    nr = -(-len(metrics) // cols)
    fig, axes = plt.subplots(nr, cols, figsize=(3.2 * cols, 2.8 * nr), squeeze=False)
    for ax in axes.flat[len(metrics):]:
        ax.axis("off")
    for ax, m in zip(axes.flat, metrics):
        vals = np.array([float(table[r].get(m, np.nan)) for r in rows])
        ok = np.isfinite(vals)
        ax.bar(np.arange(len(rows))[ok], vals[ok], color=[f"C{i}" for i in np.nonzero(ok)[0]])
        for i in np.nonzero(ok)[0]:
            ax.text(i, vals[i], f"{vals[i]:.3g}", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(rows)), rows, fontsize=7, rotation=20)
        ax.set_title(labels.get(m, m), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title or "metrics")
    fig.tight_layout()
    return _save(fig, path)
