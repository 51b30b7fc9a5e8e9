"""Mismatch detection: which frames of a clip disagree with the video's 2D evidence.

Two signals, each scored per frame by a jitted kernel (`keypoint_scores`, `mask_scores`):
  - keypoints: the clip's projected COCO-17 keypoints against the 2D detections. keypoint_error
    [T] is the worst visible keypoint's distance from its detection in metres at the person's depth
    (pixels divided by f / pelvis depth); oks [T] the whole-body OKS (`metrics.keypoints`).
  - masks: the clip's body-surface points (`metrics.body.surface_points`) against the human mask.
    mask_error [T] is the worst body part's mean distance outside the mask (metres at the person's
    depth, each point capped at 2 * mask_tolerance; points beyond the image border left out);
    mask_share [T] the share of points inside.
A frame is flawed when a signal with evidence for it (visible keypoints; a non-empty mask) crosses
a threshold (`CorrectConfig`: keypoint_tolerance, oks_threshold, mask_tolerance, mask_threshold)
on most of the `vote_frames` frames around it: detector noise lasts one frame, a burst of flawed
frames at least two.

With `side_invariant` (default) a frame's keypoint scores are those against the detections or
against them with left and right exchanged as a whole, whichever matches better: 2D detectors
confuse the sides of a person seen from behind or side-on, which says nothing about the clip; a
capture that swaps one pair of limbs (legs or arms) still disagrees with both.

Why the worst keypoint / part and not only whole-body averages: a knee or elbow bent the wrong way
moves one keypoint (ankle or wrist), a left/right swap two per limb; averaged over 17 keypoints or
~560 surface points such a change drowns in noise, while its keypoint moves 0.2-0.5 m.

Drift compensation (`align_window`): monocular capture's global translation drifts slowly (depth
ambiguity; foot skating accumulates to metres over a long clip). Moving along the camera ray
changes the person's image size as well as position, so the slowly varying 2D similarity between
the clip's projection and the evidence is removed: per frame, the offset of the centroids (in
metres at the person's depth) and the log ratio of their RMS spreads (visible keypoints against
their detections; the clip's silhouette, rendered in a small crop, against the mask), smoothed
by a running median over `align_window` frames. Bursts shorter than half the window do not move
it, so errors that come and go within a few frames (swaps, flips, collapses, root jumps) stay
visible while slow drift does not flag anything. A second pass estimates the similarity again
from the frames the first one found consistent, over half the window truncated at the clip ends:
two bursts close together no longer shift the clean frames between them, and fast drift near a
clip end does not lag behind.

Frames are bucket-padded (`bucket`: multiples of `PAD`, coarser for long clips) so that clips of
different lengths share compiled kernels. Flags are dilated, merged across short clean gaps and
turned into segments [start, end) (end exclusive) on the host; a segment may touch a clip end,
which leaves it one-sided context.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.correction.config import CorrectConfig
from mjxrestore.correction.inputs import Camera
from mjxrestore.correction.masks import COVER_PX, crop_intrinsics, silhouette_box
from mjxrestore.degrade.video import capsule_mask
from mjxrestore.humanoid.skeleton import JOINT_NAMES
from mjxrestore.metrics import body
from mjxrestore.metrics import camera as M_camera
from mjxrestore.metrics import keypoints as KP
from mjxrestore.motion.kinematics import forward_kinematics

PAD = 64  # padding granularity of short clips (see `bucket`)
MIN_ALIGN_KEYPOINTS = 4  # visible keypoints a frame needs to measure the 2D similarity
BEHIND = 1e3  # error (m) of a detected keypoint that the clip puts behind the camera
RENDER_SIZE = 32  # pixels across the silhouette rendered for the mask alignment
# Body parts of the mask check (capsules of `metrics.body` by owning joint): a flipped or swapped
# limb leaves the mask with its own part, which the whole-body share barely notices.
MASK_PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("left_forearm", ("L_Elbow", "L_Wrist", "L_Hand")),
    ("right_forearm", ("R_Elbow", "R_Wrist", "R_Hand")),
    ("left_upper_arm", ("L_Shoulder",)),
    ("right_upper_arm", ("R_Shoulder",)),
    ("left_shank", ("L_Knee", "L_Ankle", "L_Foot")),
    ("right_shank", ("R_Knee", "R_Ankle", "R_Foot")),
    ("left_thigh", ("L_Hip",)),
    ("right_thigh", ("R_Hip",)),
    ("trunk", ("Pelvis", "Spine1", "Spine2", "Spine3", "Neck", "Head", "L_Collar", "R_Collar")),
)


def _part_of_capsule() -> np.ndarray:
    names = [JOINT_NAMES[j] for j in body.CAPSULE_BODY]
    part = np.full(len(names), -1)
    for p, (_, joints) in enumerate(MASK_PARTS):
        for k, n in enumerate(names):
            if n in joints:
                part[k] = p
    assert (part >= 0).all(), "every capsule belongs to a mask part"
    return part


_CAPSULE_PART = _part_of_capsule()


class Detection(NamedTuple):
    """flags [T] bool (final, dilated and merged), segments [(start, end)] end-exclusive, the
    signals oks [T] / mask_share [T] (NaN where there is no evidence), each signal's raw flags [T]
    (before dilation), keypoint_error [T] and mask_error [T] (metres; NaN without evidence)."""

    flags: np.ndarray
    segments: list
    oks: np.ndarray
    mask_share: np.ndarray
    oks_flags: np.ndarray
    mask_flags: np.ndarray
    keypoint_error: np.ndarray | None = None
    mask_error: np.ndarray | None = None


# --- jitted kernels -------------------------------------------------------------------------------


def _window_median(x, valid, window: int, shift: bool = True):
    """`running_median_jax` with NaN where a window holds no value; shift=False truncates the
    window at the ends instead of shifting it inwards."""
    T = x.shape[0]
    n = jnp.sum(valid.astype(jnp.int32))
    start = jnp.arange(T) - window // 2
    lo = jnp.clip(start, 0, jnp.maximum(n - window, 0)) if shift else start
    idx = lo[:, None] + jnp.arange(window)[None, :]  # [T, window]
    inside = (idx >= 0) & (idx < n)
    vals = jnp.where(inside[..., None], x[jnp.clip(idx, 0, T - 1)], jnp.nan)
    return jnp.nanmedian(vals, axis=1)


def _window_trend_at_ends(x, valid, window: int):
    """[T, D]: where the centred `window` is cut by an end of the valid frames, the value at the
    frame of a least-squares line through the window's non-NaN values (one-sided windows then
    follow a trend instead of lagging half a window behind it); NaN elsewhere and where fewer than
    three values or a degenerate spread remain."""
    T = x.shape[0]
    n = jnp.sum(valid.astype(jnp.int32))
    offs = jnp.arange(window) - window // 2
    idx = jnp.arange(T)[:, None] + offs[None, :]  # [T, window]
    inside = (idx >= 0) & (idx < n)
    vals = x[jnp.clip(idx, 0, T - 1)]  # [T, window, D]
    w = (inside[..., None] & ~jnp.isnan(vals)).astype(x.dtype)
    y = jnp.where(w > 0, vals, 0.0)
    d = offs.astype(x.dtype)[None, :, None]
    s0, s1, s2 = jnp.sum(w, 1), jnp.sum(w * d, 1), jnp.sum(w * d * d, 1)
    sy, sdy = jnp.sum(w * y, 1), jnp.sum(w * d * y, 1)
    det = s0 * s2 - s1 * s1
    value = (s2 * sy - s1 * sdy) / jnp.where(det > 1e-6, det, 1.0)
    cut = ~jnp.all(inside, axis=1)[:, None]
    return jnp.where(cut & (s0 >= 3) & (det > 1e-6), value, jnp.nan)


def running_median_jax(x, valid, window: int):
    """Running median [T, D] of x [T, D] over `window` frames, ignoring NaN entries and the frames
    where valid [T] is False (bucket padding, a suffix); 0 where a window holds no value. The
    window is centred and shifted inwards at the ends of the valid frames so that it stays full:
    bursts shorter than window / 2 do not move it."""
    med = _window_median(x, valid, window)
    return jnp.where(jnp.isnan(med), 0.0, med)


_running_median = jax.jit(running_median_jax, static_argnames=("window",))


def running_median(x, window: int) -> np.ndarray:
    """Host wrapper of `running_median_jax` for x [T, D] (numpy in and out; NaN rows ignored)."""
    x = np.asarray(x, np.float32)
    valid = np.ones(x.shape[0], bool)
    return np.asarray(_running_median(x, valid, window=max(int(window), 1)))


def _pixels_per_metre(pelvis, K, Rc, t):
    """[T]: image size (pixels) of one metre at the pelvis depth, f / z."""
    z = jnp.einsum("tj,tj->t", Rc[:, 2], pelvis) + t[:, 2]
    return K[0, 0] / jnp.maximum(z, 0.1)


def _moments(points, weight):
    """Weighted centroid [T, 2] and RMS radius [T] of points [T, N, 2] (weights [T, N])."""
    n = jnp.maximum(jnp.sum(weight, -1), 1e-9)
    c = jnp.sum(points * weight[..., None], 1) / n[:, None]
    r2 = jnp.sum(jnp.sum((points - c[:, None]) ** 2, -1) * weight, -1) / n
    return c, jnp.sqrt(r2)


def _similarity_measure(c_pred, r_pred, c_obs, r_obs, ppm):
    """Per-frame similarity from a projection onto the evidence [T, 3]: the centroid offset in
    metres at the person's depth (comparable when the depth changes) and the log ratio of the RMS
    radii."""
    return jnp.concatenate([(c_obs - c_pred) / ppm[:, None],
                            jnp.log(jnp.maximum(r_obs, 1e-6) / jnp.maximum(r_pred, 1e-6))[:, None]],
                           -1)


def _smooth_similarity(meas, ok, valid, window: int, fallback=None):
    """Running median [T, 3] of the measurements where ok [T]; where a window has none, the
    fallback (or the identity). With a fallback (the second pass, bursts already left out) the
    window is half as long and truncated at the ends, so that it follows faster drift and does not
    lag at the clip ends (there, where the short window is cut, a line through it instead of its
    median: drift that speeds up at a clip end is followed, not trailed by half a window); where
    that short window has no frame left, the full one is used."""
    m = jnp.where((ok & valid)[:, None], meas, jnp.nan)
    full = _window_median(m, valid, window)
    if fallback is None:
        return jnp.nan_to_num(full, nan=0.0)
    half = max(window // 2, 1) | 1
    trend = _window_trend_at_ends(m, valid, half)
    short = jnp.where(jnp.isnan(trend), _window_median(m, valid, half, shift=False), trend)
    return jnp.where(jnp.isnan(short), jnp.where(jnp.isnan(full), fallback, full), short)


def _apply_similarity(uv, centre, smooth, ppm):
    """(uv [T, N, 2] moved by the similarity smooth [T, 3] about centre [T, 2], pixels per metre
    [T] of the moved projection)."""
    scale = jnp.exp(smooth[:, 2])
    offset = smooth[:, :2] * ppm[:, None]
    return scale[:, None, None] * (uv - centre[:, None]) + centre[:, None] + offset[:, None], \
        ppm * scale


@functools.partial(jax.jit, static_argnames=("window", "side_invariant"))
def keypoint_scores(root_pos, local_rot, keypoints, K, Rc, t, valid, vis_threshold, tolerance,
                    oks_threshold, window: int, side_invariant: bool = False):
    """Per-frame keypoint evidence of a (padded) clip.

    Args:
      root_pos [T, 3], local_rot [T, 24, 4]: the clip; keypoints [T, 17, 3] (u, v, confidence);
      K [3, 3], Rc [T, 3, 3], t [T, 3]: the camera; valid [T] bool (False on padding frames);
      vis_threshold: confidence above which a detection counts; tolerance (m), oks_threshold: the
      first pass's test of which frames the second alignment pass may use; window: `align_window`.
    Returns:
      (keypoint_error [T] metres, oks [T]), NaN where no keypoint is visible.
    """
    pos, rot = forward_kinematics(root_pos, local_rot)
    uv, depth = KP.project_coco(pos, rot, K, Rc, t)
    ppm = _pixels_per_metre(pos[:, 0], K, Rc, t)
    obs = keypoints[..., :2]
    seen = (keypoints[..., 2] > vis_threshold) & valid[:, None]
    front = depth > 0
    has = jnp.any(seen, -1)
    w = (seen & front).astype(uv.dtype)
    c_p, r_p = _moments(uv, w)
    c_d, r_d = _moments(obs, w)
    meas = _similarity_measure(c_p, r_p, c_d, r_d, ppm)
    ok = jnp.sum(w, -1) >= MIN_ALIGN_KEYPOINTS
    target = jnp.where(seen[..., None], keypoints, 0.0)

    def one_sided(moved, ppm_moved, flip):
        o, sn, tg = (obs, seen, target) if flip is None else (obs[:, flip], seen[:, flip],
                                                               target[:, flip])
        err = jnp.where(front, jnp.linalg.norm(o - moved, axis=-1) / ppm_moved[:, None], BEHIND)
        worst = jnp.max(jnp.where(sn, err, -1.0), -1)
        # A keypoint behind the camera cannot match anything: push it far away.
        oks, _ = KP.oks_per_frame(jnp.where(front[..., None], moved, 1e6), tg, vis_threshold)
        return worst, oks

    def scores(smooth):
        # (The similarity is the same for flipped detections: the same points, permuted.)
        moved, ppm_moved = _apply_similarity(uv, c_p, smooth, ppm)
        worst, oks = one_sided(moved, ppm_moved, None)
        if side_invariant:  # detections with left and right exchanged as a whole also match
            worst_f, oks_f = one_sided(moved, ppm_moved, KP.COCO17_FLIP)
            flip = worst_f < worst
            worst, oks = jnp.where(flip, worst_f, worst), jnp.where(flip, oks_f, oks)
        return jnp.where(has, worst, jnp.nan), jnp.where(has, oks, jnp.nan)

    if window <= 0:
        return scores(jnp.zeros_like(meas))
    smooth = _smooth_similarity(meas, ok, valid, window)
    worst, oks = scores(smooth)
    # Second pass: the similarity again from the frames the first pass found consistent, so that
    # bursts filling half a window (two close bursts) do not shift the frames around them, and
    # with a shorter window that does not lag behind fast drift.
    bad = (worst > tolerance) | (oks < oks_threshold)
    return scores(_smooth_similarity(meas, ok & ~bad, valid, window, smooth))


def _image_moments(masks):
    """Centroid [T, 2] (u, v pixels), RMS radius [T] and pixel count [T] of masks [T, H, W] (pixel
    (i, j) centred at u = j, v = i), from their row and column sums."""
    m = masks.astype(jnp.float32)
    cols, rows = jnp.sum(m, 1), jnp.sum(m, 2)  # [T, W], [T, H]
    u = jnp.arange(m.shape[2], dtype=jnp.float32)
    v = jnp.arange(m.shape[1], dtype=jnp.float32)
    n = jnp.sum(cols, -1)
    nn = jnp.maximum(n, 1.0)
    cu, cv = jnp.sum(cols * u, -1) / nn, jnp.sum(rows * v, -1) / nn
    r2 = (jnp.sum(cols * (u - cu[:, None]) ** 2, -1) + jnp.sum(rows * (v - cv[:, None]) ** 2, -1))
    return jnp.stack([cu, cv], -1), jnp.sqrt(r2 / nn), n


def outside_distance(mask, uv, radius: int):
    """Distance (pixels, capped at `radius`) from points uv [N, 2] to the nearest pixel of mask
    [H, W] bool (0 inside), plus how far a point lies beyond the image border.

    Exact within the cap: per column the row distance to the nearest mask pixel (running max/min
    of mask row indices), then per point the minimum of dj^2 + g^2 over columns |dj| <= radius.
    """
    H, W = mask.shape
    rows = jnp.arange(H, dtype=jnp.int32)[:, None]
    far = H + W + radius + 1
    above = jax.lax.cummax(jnp.where(mask, rows, -far), axis=0)
    below = jax.lax.cummin(jnp.where(mask, rows, H + far), axis=0, reverse=True)
    g = jnp.minimum(rows - above, below - rows).astype(jnp.float32)  # [H, W]
    u = jnp.clip(uv[:, 0], 0.0, W - 1.0)
    v = jnp.clip(uv[:, 1], 0.0, H - 1.0)
    beyond = jnp.hypot(uv[:, 0] - u, uv[:, 1] - v)
    j0 = jnp.round(u).astype(jnp.int32)
    i0 = jnp.round(v).astype(jnp.int32)
    dj = jnp.arange(-radius, radius + 1, dtype=jnp.int32)
    jj = j0[:, None] + dj[None, :]
    gj = g[i0[:, None], jnp.clip(jj, 0, W - 1)]
    d2 = jnp.where((jj >= 0) & (jj < W), dj.astype(jnp.float32) ** 2 + gj ** 2, jnp.inf)
    return jnp.minimum(jnp.sqrt(jnp.min(d2, -1)), float(radius)) + beyond


def silhouette_moments(joint_pos, joint_rot, K, Rc, t, size: int, height: int, width: int):
    """Centroid [T, 2], RMS radius [T] (video pixels) and pixel count [T] of the clip's capsule
    silhouette inside the height x width image, rendered into a size x size square around it
    (`masks.render_crops`' crop): the moments a mask of this pose would have, at a cost that does
    not grow with the video's resolution. Surface points would not do: their density differs from
    the silhouette's area."""
    caps = body.capsules(joint_pos, joint_rot)
    radius = jnp.asarray(caps.radius, caps.a.dtype)
    grid = jnp.arange(size, dtype=jnp.float32)

    def frame(x):
        a, b, R1, t1 = x
        Kc = crop_intrinsics(K, silhouette_box(a, b, radius, K, R1, t1), size, 0.05)
        sil = capsule_mask(a, b, radius, Kc, R1, t1, size, size,
                           cover_px=COVER_PX * Kc[0, 0] / K[0, 0])
        # Crop pixels back to video pixels: u' = s u + o (no shear, fx = fy); like the mask, the
        # silhouette ends at the image border.
        A = Kc @ jnp.linalg.inv(K)
        u = (grid - A[0, 2]) / A[0, 0]
        v = (grid - A[1, 2]) / A[1, 1]
        seen = (((v >= -0.5) & (v < height - 0.5))[:, None]
                & ((u >= -0.5) & (u < width - 0.5))[None, :])
        c, r, n = _image_moments((sil & seen)[None])
        return (c[0] - A[:2, 2]) / A[0, 0], r[0] / A[0, 0], n[0]

    return jax.lax.map(frame, (caps.a, caps.b, Rc, t), batch_size=64)


@functools.partial(jax.jit, static_argnames=("window", "n_along", "n_around", "radius"))
def mask_scores(root_pos, local_rot, masks, K, Rc, t, valid, cap, tolerance, share_threshold,
                window: int, n_along: int, n_around: int, radius: int):
    """Per-frame mask evidence of a (padded) clip.

    Args:
      root_pos [T, 3], local_rot [T, 24, 4]: the clip; masks [T, H, W] bool; K [3, 3],
      Rc [T, 3, 3], t [T, 3]: the camera; valid [T] bool; cap: metres at which a point's outside
      distance is capped; tolerance (m), share_threshold: the first pass's test of which frames
      the second alignment pass may use; window: `align_window`; n_along, n_around: surface
      sampling; radius: pixel search radius (at least cap in pixels).
    Returns:
      (mask_error [T] metres: the worst part's mean capped outside distance, share [T] of points
      inside), NaN where the mask is empty.
    """
    pos, rot = forward_kinematics(root_pos, local_rot)
    pts = body.surface_points(pos, rot, n_along, n_around)  # [T, N, 3]
    uv, z = M_camera.project(pts, K, Rc, t)
    ppm = _pixels_per_metre(pos[:, 0], K, Rc, t)
    c_m, r_m, count = _image_moments(masks)
    if window > 0:
        c_p, r_p, n_p = silhouette_moments(pos, rot, K, Rc, t, RENDER_SIZE, *masks.shape[1:])
    else:
        c_p, r_p, n_p = c_m, r_m, count
    meas = _similarity_measure(c_p, r_p, c_m, r_m, ppm)
    ok = (count > 0) & (n_p > 0)
    has = (count > 0) & valid
    per_point = np.repeat(_CAPSULE_PART, n_along * n_around + 2)
    onehot = jnp.asarray(per_point[:, None] == np.arange(len(MASK_PARTS))[None, :], jnp.float32)

    H, W = masks.shape[1:]

    def scores(smooth):
        moved, ppm_moved = _apply_similarity(uv, c_p, smooth, ppm)
        dist = jax.lax.map(lambda x: outside_distance(x[0], x[1], radius), (masks, moved),
                           batch_size=16)
        dist_m = jnp.where(z > 0, jnp.minimum(dist / ppm_moved[:, None], cap), cap)  # [T, N]
        # Points beyond the image border say nothing (the mask ends there); a part is judged on
        # the points in the image when they are a quarter of its points at least.
        seen = (((moved[..., 0] >= -0.5) & (moved[..., 0] < W - 0.5) & (moved[..., 1] >= -0.5)
                 & (moved[..., 1] < H - 0.5)) | (z <= 0)).astype(jnp.float32)
        count_in = seen @ onehot  # [T, parts]
        part = ((dist_m * seen) @ onehot) / jnp.maximum(count_in, 1.0)
        part = jnp.where(count_in >= 0.25 * jnp.sum(onehot, 0), part, -1.0)
        worst = jnp.max(part, -1)
        share = jnp.mean(((dist == 0) & (z > 0)).astype(jnp.float32), -1)
        return (jnp.where(has & (worst >= 0), worst, jnp.nan), jnp.where(has, share, jnp.nan))

    if window <= 0:
        return scores(jnp.zeros_like(meas))
    smooth = _smooth_similarity(meas, ok, valid, window)
    error, share = scores(smooth)
    bad = (error > tolerance) | (share < share_threshold)  # second pass, as for keypoints
    return scores(_smooth_similarity(meas, ok & ~bad, valid, window, smooth))


# --- host side ------------------------------------------------------------------------------------


def bucket(num_frames: int) -> int:
    """Padded length: the next multiple of PAD up to 8 PAD frames, then the next multiple of an
    eighth of the power of two below the length (at most 12.5 % padding), so that long clips of
    many lengths share a few compiles (8 per doubling) instead of one per 64 frames."""
    n = max(int(num_frames), 1)
    step = PAD if n <= 8 * PAD else max(PAD, (1 << (n.bit_length() - 1)) // 8)
    return max(PAD, -(-n // step) * step)


def _pad(x, n: int) -> np.ndarray:
    """x [T, ...] edge-padded along time to n frames (float32 unless bool)."""
    x = np.asarray(x)
    x = x if x.dtype == bool else x.astype(np.float32)
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)], 0) if n > len(x) else x


def _camera_arrays(camera: Camera, T: int, n: int):
    K = np.asarray(camera.K, np.float32)
    Rc = np.asarray(camera.R, np.float32)
    t = np.asarray(camera.t, np.float32)
    Rc = np.broadcast_to(Rc, (T, 3, 3)) if Rc.ndim == 2 else Rc
    t = np.broadcast_to(t, (T, 3)) if t.ndim == 1 else t
    return K, _pad(Rc, n), _pad(t, n)


def _search_radius(root_pos, K, Rc, t, cap: float) -> int:
    """Pixel search radius of `outside_distance`: cap metres at the nearest pelvis depth of the
    clip, rounded up to a power of two (few compiles)."""
    z = np.einsum("tj,tj->t", Rc[:, 2], root_pos) + t[:, 2]
    px = cap * float(K[0, 0]) / max(float(np.min(z)), 0.1) if len(z) else 1.0
    return int(2 ** np.ceil(np.log2(max(px + 1.0, 4.0))))


def majority_vote(flags, has, size: int) -> np.ndarray:
    """[T] bool: a majority of the frames with evidence (has [T]) among the `size` (odd) frames
    centred on each frame is flagged (flags [T]), and the frame itself has evidence. Detector
    noise flags single frames; a burst lasts two frames at least."""
    flags, has = np.asarray(flags, bool), np.asarray(has, bool)
    if size <= 1:
        return flags & has
    k = np.ones(size)
    n_flag = np.convolve((flags & has).astype(float), k, mode="same")
    n_has = np.convolve(has.astype(float), k, mode="same")
    return has & (2.0 * n_flag > n_has)


def signal_flags(keypoint_error, oks, mask_error, mask_share, cfg: CorrectConfig):
    """(keypoint flags [T], mask flags [T]) of the per-frame scores [T] (NaN: no evidence, never
    flagged): each signal's tests, then the `vote_frames` majority vote."""
    keypoint_error, oks = np.asarray(keypoint_error), np.asarray(oks)
    mask_error, mask_share = np.asarray(mask_error), np.asarray(mask_share)
    with np.errstate(invalid="ignore"):
        kp = (keypoint_error > cfg.keypoint_tolerance) | (oks < cfg.oks_threshold)
        mk = (mask_error > cfg.mask_tolerance) | (mask_share < cfg.mask_threshold)
    kp_has = ~np.isnan(keypoint_error) | ~np.isnan(oks)
    mk_has = ~np.isnan(mask_error) | ~np.isnan(mask_share)
    return (majority_vote(kp, kp_has, cfg.vote_frames),
            majority_vote(mk, mk_has, cfg.vote_frames))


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
      config: tolerances, thresholds, alignment, dilation, merging (`CorrectConfig`).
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
    kp_err = oks = mask_err = share = nan
    if masks is not None or keypoints is not None:
        n = bucket(T)
        valid = np.arange(n) < T
        root, local = _pad(clip.root_pos, n), _pad(clip.local_rot, n)
        K, Rc, t = _camera_arrays(camera, T, n)
        if keypoints is not None:
            out = keypoint_scores(root, local, _pad(keypoints, n), K, Rc, t, valid,
                                  np.float32(cfg.vis_threshold), np.float32(cfg.keypoint_tolerance),
                                  np.float32(cfg.oks_threshold), window=cfg.align_window,
                                  side_invariant=cfg.side_invariant)
            kp_err, oks = (np.asarray(a, np.float64)[:T] for a in out)
        if masks is not None:
            masks = np.asarray(masks, bool)
            cap = 2.0 * cfg.mask_tolerance
            radius = _search_radius(np.asarray(clip.root_pos, np.float64), K, Rc[:T], t[:T], cap)
            out = mask_scores(root, local, _pad(masks, n), K, Rc, t, valid, np.float32(cap),
                              np.float32(cfg.mask_tolerance), np.float32(cfg.mask_threshold),
                              window=cfg.align_window, n_along=cfg.surface_n_along,
                              n_around=cfg.surface_n_around, radius=radius)
            mask_err, share = (np.asarray(a, np.float64)[:T] for a in out)
    oks_flags, mask_flags = signal_flags(kp_err, oks, mask_err, share, cfg)
    segs = segments_from_flags(dilate(oks_flags | mask_flags, cfg.dilate), cfg.merge_gap,
                               cfg.min_segment)
    return Detection(flags_from_segments(segs, T), segs, oks, share, oks_flags, mask_flags,
                     kp_err, mask_err)
