"""Mismatch detection: which frames of a clip disagree with the video's 2D evidence.

Two per-frame signals, each with its own threshold (`CorrectConfig`):
  - OKS between the clip's projected COCO-17 keypoints and the 2D detections (`metrics.keypoints`);
  - mask share: the share of the clip's body-surface points (`metrics.body.surface_points`) whose
    projection falls inside the human mask (`metrics.keypoints.mask_share_per_frame`).
A frame is flawed when a signal that has evidence for it (visible keypoints; a non-empty mask) is
under its threshold.

Drift compensation (`align_window`): monocular capture's global translation drifts slowly (depth
ambiguity, skating); that is the physics stage's job, not a flawed frame. Before scoring, the 2D
offset between evidence and projection (median over keypoints; mask centroid minus projected body
centroid) is smoothed by a running median over `align_window` frames and removed, so only errors
that come and go within a few frames (limb swaps, flips, collapses, root jumps) stay visible.

Flags are dilated, merged across short clean gaps and turned into segments [start, end) (end
exclusive); a segment may touch a clip end, which leaves it one-sided context.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mjxrestore.correct.config import CorrectConfig
from mjxrestore.correct.inputs import Camera
from mjxrestore.metrics import body, keypoints as KP
from mjxrestore.metrics import camera as M_camera
from mjxrestore.motion.kinematics import forward_kinematics


class Detection(NamedTuple):
    """flags [T] bool (final, dilated and merged), segments [(start, end)] end-exclusive, the
    signals oks [T] / mask_share [T] (NaN where there is no evidence) and each signal's raw flags
    [T] (before dilation)."""

    flags: np.ndarray
    segments: list
    oks: np.ndarray
    mask_share: np.ndarray
    oks_flags: np.ndarray
    mask_flags: np.ndarray


def running_median(x, window: int) -> np.ndarray:
    """Running median of x [T, D] over `window` frames, ignoring NaN rows (frames without
    evidence); 0 where a whole window has none. The window is centred, and shifted inwards at the
    clip ends so that it stays full: bursts shorter than window / 2 do not move it."""
    x = np.asarray(x, np.float64)
    T, window = x.shape[0], max(window, 1)
    out = np.zeros_like(x)
    for t in range(T):
        lo = int(np.clip(t - window // 2, 0, max(T - window, 0)))
        seg = x[lo: lo + window]
        seg = seg[~np.isnan(seg).any(axis=1)]
        if len(seg):
            out[t] = np.median(seg, axis=0)
    return out


def oks_signal(joint_pos, joint_rot, keypoints, camera: Camera, vis_threshold: float,
               align_window: int = 0):
    """Per-frame OKS [T] of the projected clip against 2D keypoints [T, 17, 3]; NaN for frames
    without a visible keypoint. `align_window` > 0 removes the slowly varying 2D offset first."""
    uv, depth = KP.project_coco(joint_pos, joint_rot, camera.K, camera.R, camera.t)
    uv, depth, kp = np.asarray(uv, np.float64), np.asarray(depth), np.asarray(keypoints)
    vis = (kp[..., 2] > vis_threshold) & (depth > 0)
    if align_window > 0:
        diff = np.where(vis[..., None], kp[..., :2] - uv, np.nan)
        with np.errstate(all="ignore"):
            offset = np.nanmedian(diff, axis=1) if vis.any() else np.zeros((len(uv), 2))
        uv = uv + running_median(offset, align_window)[:, None, :]
    # A keypoint behind the camera cannot match anything: push it far away.
    uv = np.where((depth > 0)[..., None], uv, 1e6)
    oks, has = KP.oks_per_frame(jnp.asarray(uv, jnp.float32), jnp.asarray(kp), vis_threshold)
    return np.where(np.asarray(has), np.asarray(oks), np.nan)


def mask_signal(joint_pos, joint_rot, masks, camera: Camera, n_along: int = 3, n_around: int = 6,
                align_window: int = 0):
    """Per-frame share [T] of body-surface points inside the mask; NaN for empty masks.
    `align_window` > 0 removes the slowly varying offset between mask and body centroids first
    (as a shift of the camera at the pelvis depth, which moves every point by about that offset)."""
    masks = np.asarray(masks, bool)
    T, H, W = masks.shape
    pts = body.surface_points(joint_pos, joint_rot, n_along, n_around)
    empty = ~masks.reshape(T, -1).any(axis=1)
    t = np.asarray(camera.t, np.float64)
    if align_window > 0:
        uv, z = (np.asarray(a, np.float64) for a in camera_project(pts, camera))
        seen = z > 0
        body_c = np.where(seen[..., None], uv, np.nan)
        ii, jj = np.mgrid[0:H, 0:W]
        count = np.maximum(masks.sum(axis=(1, 2)), 1)
        mask_c = np.stack([(masks * jj).sum(axis=(1, 2)) / count,
                           (masks * ii).sum(axis=(1, 2)) / count], -1)
        with np.errstate(all="ignore"):
            offset = mask_c - np.nanmean(body_c, axis=1)
        offset[empty | ~seen.any(axis=1)] = np.nan
        d = running_median(offset, align_window)
        pelvis_z = np.einsum("tj,tj->t", np.asarray(camera.R)[:, 2], np.asarray(joint_pos)[:, 0]) \
            + t[:, 2]
        K = np.asarray(camera.K, np.float64)
        zc = np.maximum(pelvis_z, 1e-3)
        t = t + np.stack([d[:, 0] * zc / K[0, 0], d[:, 1] * zc / K[1, 1], np.zeros(T)], -1)
    share = KP.mask_share_per_frame(pts, jnp.asarray(masks), camera.K, camera.R,
                                    jnp.asarray(t, jnp.float32))
    return np.where(empty, np.nan, np.asarray(share))


def camera_project(points, camera: Camera):
    """(uv [T, N, 2], depth [T, N]) of world points [T, N, 3] (`metrics.camera.project`)."""
    return M_camera.project(points, camera.K, camera.R, camera.t)


def dilate(flags, radius: int) -> np.ndarray:
    """Flags [T] grown by `radius` frames on each side."""
    flags = np.asarray(flags, bool)
    if radius <= 0 or not flags.any():
        return flags.copy()
    kernel = np.ones(2 * radius + 1)
    return np.convolve(flags.astype(float), kernel, mode="same") > 0


def segments_from_flags(flags, merge_gap: int = 0, min_length: int = 1) -> list[tuple[int, int]]:
    """Runs of True in flags [T] as [(start, end)] (end exclusive); runs separated by at most
    `merge_gap` False frames are merged, runs shorter than `min_length` dropped."""
    f = np.asarray(flags, bool)
    edges = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    runs = list(zip(np.nonzero(edges == 1)[0].tolist(), np.nonzero(edges == -1)[0].tolist()))
    merged: list[list[int]] = []
    for s, e in runs:
        if merged and s - merged[-1][1] <= merge_gap:
            merged[-1][1] = e
        else:
            merged.append([s, e])
    return [(s, e) for s, e in merged if e - s >= min_length]


def flags_from_segments(segments, num_frames: int) -> np.ndarray:
    out = np.zeros(num_frames, bool)
    for s, e in segments:
        out[s:e] = True
    return out


def detect(clip, masks=None, keypoints=None, camera: Camera | None = None,
           config: CorrectConfig | None = None) -> Detection:
    """Flag the frames of `clip` that disagree with the masks and/or keypoints.

    Args:
      clip: the motion to check (world frame).
      masks: [T, H, W] bool human masks (`inputs.load_masks`) or None.
      keypoints: [T, 17, 3] COCO-17 (u, v, confidence) (`inputs.load_keypoints`) or None.
      camera: the `Camera` of the video (required with masks or keypoints).
      config: thresholds, dilation, merging (`CorrectConfig`).
    Returns:
      `Detection`. With neither signal nothing is flagged.
    Example:
      det = detect(clip, masks=load_masks("masks/", clip.num_frames), camera=camera_from_clip(clip))
    """
    cfg = config or CorrectConfig()
    T = clip.num_frames
    nan = np.full(T, np.nan)
    if (masks is not None or keypoints is not None) and camera is None:
        raise ValueError(f"{clip.name}: detection with masks or keypoints needs a camera (pass "
                         "camera=..., or a clip carrying cam_K/cam_R/cam_t extras)")
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    oks = nan if keypoints is None else oks_signal(pos, rot, keypoints, camera, cfg.vis_threshold,
                                                   cfg.align_window)
    share = nan if masks is None else mask_signal(pos, rot, masks, camera, cfg.surface_n_along,
                                                  cfg.surface_n_around, cfg.align_window)
    with np.errstate(invalid="ignore"):
        oks_flags = np.nan_to_num(oks, nan=1.0) < cfg.oks_threshold
        mask_flags = np.nan_to_num(share, nan=1.0) < cfg.mask_threshold
    segs = segments_from_flags(dilate(oks_flags | mask_flags, cfg.dilate), cfg.merge_gap,
                               cfg.min_segment)
    return Detection(flags_from_segments(segs, T), segs, oks, share, oks_flags, mask_flags)
