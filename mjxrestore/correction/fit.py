"""Keypoint fit: the repaired frames of a clip refined against the video's 2D keypoints.

Interpolation and the in-betweener fill a flawed segment from its context alone (plus, for the
in-betweener, a learnt condition); the video's 2D keypoints still see the person in those frames.
The fit moves the filled frames (a rotation offset per joint, an offset of the root) so that their
projected COCO-17 keypoints take the shape of the detections, while staying near the fill and
moving smoothly. Minimised by Adam over `fit_steps` steps:

  L = mean over fitted frames of [ shape(uv, obs)
                                   + fit_prior * (sum_j |aa_j|^2 + |d_root|^2)
                                   + fit_smooth * mean_j |a_j|^2 ]

  shape: the visible keypoints (confidence > vis_threshold, at least `MIN_VISIBLE` in the frame)
    of the projection and of the detections, each centred on its confidence-weighted centroid and
    divided by its RMS radius; the confidence-weighted mean squared difference (unitless). It
    ignores where the person is in the image and how large, so the slow depth and translation drift
    of monocular capture, which the clean frames around a segment share, is not pulled against: the
    segment's placement stays with the fill and its context; what the keypoints correct is the pose
    (a limb bent the other way, a collapsed posture). With `side_invariant` (default) the
    smaller of the errors against the detections and against them with left and right exchanged:
    2D detectors confuse the sides, and the fill, made from the clean context, has them right.
  aa_j (radians), d_root (m): the offsets, applied as local_rot_j * exp(aa_j), root_pos + d_root.
  a_j (m/s^2): joint accelerations at and next to the fitted frames; the clean frames around a
    segment are fixed, so this term also joins the fit to them continuously.

With masks (`fit_mask_weight` > 0), each fitted frame with a mask also pays a silhouette
chamfer, so that masks alone (no keypoints) still correct a pose:

  mask = cover + inside, over the projected capsules (ends and pixel radius, as a video mask
    draws them), placed by a similarity (scale, offset) taken from the clean frames next to the
    segment and interpolated across it (the drift of the capture, as for the keypoint shape);
  cover: `fit_mask_samples` mask pixels, spread over the mask (one per cell of a grid:
    `spread_samples`), each pay its squared distance (beyond the radius) to the nearest
    capsule; inside: points along the capsule axes each pay their squared distance to
    the nearest sampled mask pixel beyond the samples' spacing (points beyond the image border
    are left out); both divided by the mask's squared RMS radius (unitless, like the shape term).

Frames without enough visible keypoints (or mask pixels) are moved by the smoothness term only.
Only the fitted frames and the two on each side of them (what their accelerations involve) enter
the kernel, padded to the detection's bucketed lengths (`detect.bucket`), so a long clip with a
few short segments costs what those segments cost, and clips with similar flagged counts share
one compile.
`fit_keypoints_many` fits many clips in one batched kernel (the way to use a GPU here).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjxrestore.correction.config import CorrectConfig
from mjxrestore.correction.detect import bucket
from mjxrestore.correction.inputs import Camera, load_masks
from mjxrestore.correction.masks import COVER_PX
from mjxrestore.metrics import body, camera
from mjxrestore.metrics import keypoints as KP
from mjxrestore.motion import rotations as R
from mjxrestore.motion.kinematics import forward_kinematics

MIN_VISIBLE = 4  # visible keypoints a frame needs for its shape term
MIN_MASK_PIXELS = 20  # mask pixels a frame needs for its silhouette term
AXIS_STATIONS = 4  # points along each capsule axis for the silhouette term's inside part


def _normalised_shape(points, w):
    """points [T, 17, 2] centred on their w-weighted centroid and divided by their RMS radius."""
    n = jnp.maximum(jnp.sum(w, -1), 1e-6)
    centre = jnp.sum(points * w[..., None], -2) / n[:, None]
    d = points - centre[:, None]
    radius = jnp.sqrt(jnp.sum(jnp.sum(d ** 2, -1) * w, -1) / n + 1e-8)
    return d / radius[:, None, None]


class DetectionShape(NamedTuple):
    """The detections' side of the shape term, fixed during a fit: normalised 2D shape
    [T, 17, 2], keypoint weights (confidence where visible) [T, 17], frames with enough visible
    keypoints [T]."""

    shape: jnp.ndarray
    w: jnp.ndarray
    has: jnp.ndarray


def detection_shape(keypoints, vis_threshold: float) -> DetectionShape:
    seen = keypoints[..., 2] > vis_threshold
    w = jnp.where(seen, keypoints[..., 2], 0.0)
    return DetectionShape(_normalised_shape(keypoints[..., :2], w), w,
                          jnp.sum(seen, -1) >= MIN_VISIBLE)


def _error_to(uv, det: DetectionShape):
    e = jnp.sum((_normalised_shape(uv, det.w) - det.shape) ** 2, -1)
    return jnp.where(det.has, jnp.sum(e * det.w, -1) / jnp.maximum(jnp.sum(det.w, -1), 1e-6), 0.0)


def _targets(keypoints, vis_threshold: float, side_invariant: bool):
    """The detection shapes a projection is scored against: the detections, and (side_invariant)
    the detections with left and right exchanged."""
    dets = [detection_shape(keypoints, vis_threshold)]
    if side_invariant:
        dets.append(detection_shape(keypoints[..., KP.COCO17_FLIP, :], vis_threshold))
    return dets


def _shape_error(uv, dets):
    return functools.reduce(jnp.minimum, [_error_to(uv, d) for d in dets])


def shape_error(uv, keypoints, vis_threshold: float, side_invariant: bool = False):
    """Per-frame 2D shape error [T] of projected keypoints uv [T, 17, 2] against detections
    keypoints [T, 17, 3] (u, v, confidence), and which frames have enough visible keypoints [T].
    side_invariant: the smaller of the errors against the detections and against them with left
    and right exchanged, so that a detector's side confusion does not pull a pose around."""
    dets = _targets(keypoints, vis_threshold, side_invariant)
    return _shape_error(uv, dets), dets[0].has


class MaskTarget(NamedTuple):
    """The masks' side of the silhouette term for N frames: sampled mask pixels [N, M, 2] (u, v),
    frames scored [N] (float weight), the similarity placing the projection on the mask (scale
    [N], offset [N, 2]: uv' = scale * uv + offset), the mask's RMS radius [N] and its samples'
    spacing [N] (pixels), the image size (height, width) [2]."""

    samples: jnp.ndarray
    w: jnp.ndarray
    scale: jnp.ndarray
    offset: jnp.ndarray
    radius: jnp.ndarray
    spacing: jnp.ndarray
    size: jnp.ndarray


def capsule_image(pos, grot, K, Rc, t):
    """Projected capsules of joint positions [N, 24, 3], rotations [N, 24, 4]: ends (ua, ub)
    [N, C, 2] and radius [N, C] in pixels, widened by `masks.COVER_PX` as a video mask is."""
    c = body.capsules(pos, grot)
    ua, za = camera.project(c.a, K, Rc, t)
    ub, zb = camera.project(c.b, K, Rc, t)
    r = K[0, 0] * jnp.asarray(c.radius, ua.dtype) / jnp.maximum(0.5 * (za + zb), 0.05)
    return ua, ub, r + COVER_PX


def axis_points(ua, ub):
    """`AXIS_STATIONS` points along each projected capsule axis [N, C * S, 2]."""
    s = jnp.linspace(0.0, 1.0, AXIS_STATIONS, dtype=ua.dtype)
    p = ua[..., None, :] + s[:, None] * (ub - ua)[..., None, :]
    return p.reshape(p.shape[:-3] + (-1, 2))


def _segment_distance_2d(m, a, b):
    """Distance [N, M, C] from points m [N, M, 2] to the segments a-b [N, C, 2] (gradient-safe)."""
    ab = (b - a)[:, None]
    am = m[:, :, None] - a[:, None]
    s = jnp.clip(jnp.sum(am * ab, -1) / (jnp.sum(ab ** 2, -1) + 1e-6), 0.0, 1.0)
    d = am - s[..., None] * ab
    return jnp.sqrt(jnp.sum(d ** 2, -1) + 1e-6)


def mask_error(ua, ub, r, tgt: MaskTarget):
    """Per-frame silhouette error [N] (module docstring) of projected capsules ua, ub [N, C, 2],
    radius r [N, C] against the masks `tgt` (0 where tgt.w is)."""
    scale = tgt.scale[:, None, None]
    ua, ub = scale * ua + tgt.offset[:, None], scale * ub + tgt.offset[:, None]
    r = tgt.scale[:, None] * r
    gap = jnp.maximum(jnp.min(_segment_distance_2d(tgt.samples, ua, ub) - r[:, None], -1), 0.0)
    cover = jnp.mean(gap ** 2, -1)
    p = axis_points(ua, ub)
    near = jnp.sqrt(jnp.min(jnp.sum((p[:, :, None] - tgt.samples[:, None]) ** 2, -1), -1) + 1e-6)
    seen = ((p[..., 0] >= 0) & (p[..., 0] < tgt.size[1]) & (p[..., 1] >= 0)
            & (p[..., 1] < tgt.size[0])).astype(p.dtype)
    out = jnp.maximum(near - tgt.spacing[:, None], 0.0) ** 2
    inside = jnp.sum(out * seen, -1) / jnp.maximum(jnp.sum(seen, -1), 1.0)
    return tgt.w * (cover + inside) / jnp.maximum(tgt.radius, 1.0) ** 2


def _apply(root, rot, offsets, fitted):
    q = R.quat_normalize(R.quat_mul(rot, R.axis_angle_to_quat(offsets["aa"])))
    return (jnp.where(fitted[:, None], root + offsets["root"], root),
            jnp.where(fitted[:, None, None], q, rot))


def _fit_one(root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps,
             mask: MaskTarget, lr, prior, smooth, vis_threshold, w_mask, steps: int,
             side_invariant: bool, use_masks: bool = True):
    """Fit the frames `fitted` [N] of one sequence of clip frames to their keypoints (module
    docstring).

    Args:
      root_pos [N, 3], local_rot [N, 24, 4]: the frames; fitted, valid [N] bool (valid: not
      padding); adjacent [N] bool: frame i + 1 follows frame i in the clip (the frames may be
      gathered from several spans); keypoints [N, 17, 3] (zeros: no keypoint term); K [3, 3],
      Rc [N, 3, 3], t [N, 3] world-to-camera; mask: the masks' `MaskTarget` (w = 0: no
      silhouette term); w_mask: its weight.
    Returns:
      (root_pos, local_rot, loss [steps]) with the frames outside `fitted` unchanged.
    """
    fitted = fitted & valid
    n = jnp.maximum(jnp.sum(fitted), 1).astype(root_pos.dtype)
    # Accelerations over three consecutive clip frames that involve a fitted frame.
    near = fitted[2:] | fitted[1:-1] | fitted[:-2]
    acc_w = (near & valid[2:] & valid[1:-1] & valid[:-2] & adjacent[:-2]
             & adjacent[1:-1]).astype(root_pos.dtype)
    # Only fitted frames are scored; the detections' shapes are constant: normalised once.
    dets = _targets(jnp.where(fitted[:, None, None], keypoints, 0.0), vis_threshold,
                    side_invariant)

    def loss_fn(off):
        root, rot = _apply(root_pos, local_rot, off, fitted)
        pos, grot = forward_kinematics(root, rot)
        uv, _ = KP.project_coco(pos, grot, K, Rc, t)
        shape = _shape_error(uv, dets)
        if use_masks:
            sil = mask_error(*capsule_image(pos, grot, K, Rc, t), mask)
            shape = shape + w_mask * jnp.where(fitted, sil, 0.0)
        size = jnp.sum(off["aa"] ** 2, (-1, -2)) + jnp.sum(off["root"] ** 2, -1)
        acc = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) * fps ** 2
        acc2 = jnp.mean(jnp.sum(acc ** 2, -1), -1)
        return (jnp.sum(shape) + prior * jnp.sum(size) + smooth * jnp.sum(acc2 * acc_w)) / n

    offsets = dict(aa=jnp.zeros(local_rot.shape[:2] + (3,), root_pos.dtype),
                   root=jnp.zeros_like(root_pos))
    opt = optax.adam(lr)

    def step(carry, _):
        off, state = carry
        loss, grad = jax.value_and_grad(loss_fn)(off)
        update, state = opt.update(grad, state)
        return (optax.apply_updates(off, update), state), loss

    (offsets, _), losses = jax.lax.scan(step, (offsets, opt.init(offsets)), None, length=steps)
    root, rot = _apply(root_pos, local_rot, offsets, fitted)
    return root, rot, losses


@functools.partial(jax.jit, static_argnames=("steps", "side_invariant", "sequential",
                                             "use_masks"))
def fit_kernel(root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps,
               mask: MaskTarget, lr, prior, smooth, vis_threshold, w_mask, steps: int,
               side_invariant: bool = True, sequential: bool = False, use_masks: bool = True):
    """`_fit_one` over a leading batch axis [B] of independent sequences (their own K [B, 3, 3],
    fps [B] and masks; the weights lr, prior, smooth, vis_threshold, w_mask shared): one kernel
    fits many clips' repaired frames at once, which is what a GPU needs (one clip's 500
    sequential Adam steps over ~100 frames are kernel-launch bound there). `sequential` maps
    over the batch instead of vmapping it: the same results, and what a CPU wants (XLA's CPU
    code for the vmapped silhouette distances ran ~8x slower than one sequence at a time).
    use_masks=False leaves the silhouette term out of the program (no clip has masks).
    Returns (root_pos, local_rot, loss [B, steps])."""
    one = functools.partial(_fit_one, steps=steps, side_invariant=side_invariant,
                            use_masks=use_masks)
    per_seq = (root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps, mask)
    if sequential:
        return jax.lax.map(lambda a: one(*a, lr, prior, smooth, vis_threshold, w_mask), per_seq)
    return jax.vmap(one, in_axes=(0,) * 11 + (None,) * 5)(*per_seq, lr, prior, smooth,
                                                          vis_threshold, w_mask)


@jax.jit
def _projected_axis_moments(root_pos, local_rot, K, Rc, t):
    """Centroid [B, N, 2] and RMS radius [B, N] of the projected capsule axis points of B
    gathered sequences (the moments the mask similarity matches)."""
    def one(root, rot, K1, R1, t1):
        pos, grot = forward_kinematics(root, rot)
        p = axis_points(*capsule_image(pos, grot, K1, R1, t1)[:2])
        c = jnp.mean(p, -2)
        return c, jnp.sqrt(jnp.mean(jnp.sum((p - c[..., None, :]) ** 2, -1), -1))
    return jax.vmap(one)(root_pos, local_rot, K, Rc, t)


class _Problem(NamedTuple):
    """One clip's fit, gathered on the host: the clip frames `idx` [m] that enter the kernel (the
    fitted frames and the two on each side of each), which of them are fitted [m], adjacency."""

    idx: np.ndarray
    fitted: np.ndarray
    adjacent: np.ndarray


def _check_and_gather(clip, frames, keypoints, masks):
    """Validate one clip's inputs (keypoints, masks or both); (frame mask [T], keypoints
    [T, 17, 3] float32 (zeros when none are given), masks [T, H, W] bool or None, _Problem or
    None when nothing is fitted)."""
    T = clip.num_frames
    if not isinstance(frames, np.ndarray):
        mask = np.zeros(T, bool)
        for s, e in frames:
            mask[s:e] = True
        frames = mask
    frames = np.asarray(frames, bool)
    if frames.shape != (T,):
        raise ValueError(f"{clip.name}: fit: expected a [{T}] frame mask, got "
                         f"{list(frames.shape)}")
    kp = np.zeros((T, 17, 3), np.float32) if keypoints is None else np.asarray(keypoints,
                                                                                np.float32)
    if kp.shape != (T, 17, 3):
        raise ValueError(f"{clip.name}: field 'keypoints': expected [{T}, 17, 3] (one COCO-17 "
                         f"detection per frame), got {list(kp.shape)}")
    if not np.all(np.isfinite(kp)):
        raise ValueError(f"{clip.name}: field 'keypoints': contains NaN/inf (a missed keypoint is "
                         "u = v = confidence = 0)")
    if masks is not None:
        masks = np.asarray(masks)
        if masks.ndim != 3 or masks.shape[0] != T:
            raise ValueError(f"{clip.name}: field 'masks': expected [{T}, H, W] (one mask per "
                             f"frame), got {list(masks.shape)}")
        masks = load_masks(masks, T, source=clip.name)  # bool; NaN and bad dtypes refused
    if not frames.any():
        return frames, kp, masks, None
    idx = np.flatnonzero(np.convolve(frames, np.ones(5), "same") > 0)
    adjacent = np.append(np.diff(idx) == 1, False)
    return frames, kp, masks, _Problem(idx, frames[idx], adjacent)


def spread_samples(px, count: int, rng: np.random.Generator):
    """`count` rows of the mask pixels px [P, 2] spread over the silhouette: one pixel from each
    cell of a square grid sized so that about `count` cells are occupied (stratified sampling),
    topped up or thinned at random to exactly `count`. Independent draws leave parts of a limb
    unsampled by chance, and the silhouette term then cannot see them."""
    P = len(px)
    if P <= count:  # every pixel, the rest repeated at random
        return px[np.concatenate([np.arange(P), rng.choice(P, count - P)])]
    side, origin = np.sqrt(P / count), rng.uniform(0.0, 1.0, 2)
    for _ in range(4):  # boundary cells are partly empty: grow the cells until ~count are occupied
        cell = np.floor(px / side + origin).astype(np.int64)
        ids = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]
        occupied = len(np.unique(ids))
        if occupied <= 1.1 * count:
            break
        side *= np.sqrt(occupied / count)
    perm = rng.permutation(P)
    _, first = np.unique(ids[perm], return_index=True)
    pick = perm[first]  # one random pixel per occupied cell
    if len(pick) > count:
        pick = rng.choice(pick, count, replace=False)
    elif len(pick) < count:
        rest = np.setdiff1d(np.arange(P), pick)
        pick = np.concatenate([pick, rng.choice(rest, count - len(pick), replace=False)])
    return px[pick]


def _mask_side(masks, prob: _Problem, n: int, samples: int, c_proj, r_proj):
    """The `MaskTarget` arrays (numpy) of one clip's n gathered (padded) frames. The similarity
    is measured at the gathered clean frames with a mask (projected axis-point moments c_proj
    [n, 2], r_proj [n] against the mask's) and interpolated over the clip's frame index; with
    no such frame, each frame's own (the repaired pose's placement is kept)."""
    m = len(prob.idx)
    out = dict(samples=np.zeros((n, samples, 2), np.float32), w=np.zeros(n, np.float32),
               scale=np.ones(n, np.float32), offset=np.zeros((n, 2), np.float32),
               radius=np.ones(n, np.float32), spacing=np.zeros(n, np.float32),
               size=np.zeros(2, np.float32))
    if masks is None:
        return out
    out["size"] = np.asarray(masks.shape[1:], np.float32)
    rng = np.random.default_rng(0)  # fixed: a clip's fit does not depend on its batch
    has = np.zeros(n, bool)
    centre = np.zeros((n, 2))
    for k, f in enumerate(prob.idx):
        v, u = np.nonzero(masks[f])
        if len(u) < MIN_MASK_PIXELS:
            continue
        px = np.stack([u, v], -1).astype(np.float32)
        has[k] = True
        centre[k] = px.mean(0)
        out["radius"][k] = np.sqrt(np.mean(np.sum((px - centre[k]) ** 2, -1)))
        out["spacing"][k] = np.sqrt(len(u) / samples)
        out["samples"][k] = spread_samples(px, samples, rng)
    scale = out["radius"][:m] / np.maximum(r_proj[:m], 1e-6)
    offset = centre[:m] - scale[:, None] * c_proj[:m]
    ref = has[:m] & ~prob.fitted
    if ref.any():
        f = prob.idx
        scale = np.exp(np.interp(f, f[ref], np.log(scale[ref])))
        offset = np.stack([np.interp(f, f[ref], offset[ref, i]) for i in range(2)], -1)
    out["scale"][:m], out["offset"][:m] = scale, offset
    out["w"][:m] = (has[:m] & prob.fitted).astype(np.float32)
    return out


def fit_to_video_many(clips, frames, keypoints, masks, cameras,
                      config: CorrectConfig | None = None):
    """Fit clips[i]'s `frames[i]` ([T_i] bool, or segments) to its 2D keypoints [T_i, 17, 3]
    and/or masks [T_i, H, W] (entries may be None; masks are used when `fit_mask_weight` > 0)
    seen by `cameras[i]`, all clips in one kernel call (`fit_kernel`). The gathered frames are
    padded to a shared bucketed length and the batch to a power of two, so that batches of
    similar clips share a compile. Returns [(clip, info)] in input order, info: frames fitted,
    the loss at the first and last step, the signals used."""
    cfg = config or CorrectConfig()
    if not len(clips) == len(frames) == len(keypoints) == len(masks) == len(cameras):
        raise ValueError(f"fit: expected as many frame masks, keypoint arrays, masks and "
                         f"cameras as clips ({len(clips)}), got {len(frames)}, {len(keypoints)}, "
                         f"{len(masks)}, {len(cameras)}")
    use_masks = cfg.fit_mask_weight > 0
    masks = [m if use_masks else None for m in masks]
    gathered = [_check_and_gather(c, f, k, m) if (k is not None or m is not None) else None
                for c, f, k, m in zip(clips, frames, keypoints, masks)]
    results = [(c, dict(frames=0, loss_first=0.0, loss_last=0.0, signals="")) for c in clips]
    todo = [i for i, g in enumerate(gathered) if g is not None and g[3] is not None]
    if not todo or cfg.fit_steps == 0:
        return results
    n = bucket(max(len(gathered[i][3].idx) for i in todo))
    B = 1 << (len(todo) - 1).bit_length()
    keys = ("root", "rot", "fitted", "valid", "adjacent", "kp", "K", "R", "t", "fps")
    arrays = {k: [] for k in keys}
    order = todo + [todo[0]] * (B - len(todo))  # padding: the first clip again, unfitted
    for b, i in enumerate(order):
        clip, (_, kp, _, prob), cam = clips[i], gathered[i], cameras[i]
        m, T = len(prob.idx), clip.num_frames
        idx = np.concatenate([prob.idx, np.full(n - m, prob.idx[-1])])  # repeat the last frame
        valid = (np.arange(n) < m) & (b < len(todo))
        arrays["root"].append(np.asarray(clip.root_pos, np.float32)[idx])
        arrays["rot"].append(np.asarray(clip.local_rot, np.float32)[idx])
        arrays["fitted"].append(np.concatenate([prob.fitted, np.zeros(n - m, bool)]) & valid)
        arrays["valid"].append(valid)
        arrays["adjacent"].append(np.concatenate([prob.adjacent, np.zeros(n - m, bool)]) & valid)
        arrays["kp"].append(kp[idx])
        arrays["K"].append(np.asarray(cam.K, np.float32))
        arrays["R"].append(np.broadcast_to(np.asarray(cam.R, np.float32), (T, 3, 3))[idx])
        arrays["t"].append(np.broadcast_to(np.asarray(cam.t, np.float32), (T, 3))[idx])
        arrays["fps"].append(np.float32(clip.fps))
    stacked = {k: jnp.asarray(np.stack(arrays[k])) for k in keys}
    # Padding rows score nothing: they get no masks.
    masks_of = [gathered[i][2] if b < len(todo) else None for b, i in enumerate(order)]
    with_masks = any(m is not None for m in masks_of)
    c_proj = r_proj = [None] * B
    if with_masks:
        c_proj, r_proj = jax.device_get(_projected_axis_moments(
            stacked["root"], stacked["rot"], stacked["K"], stacked["R"], stacked["t"]))
    sides = [_mask_side(masks_of[b], gathered[i][3], n, cfg.fit_mask_samples, c_proj[b],
                        r_proj[b]) for b, i in enumerate(order)]
    mask = MaskTarget(*(jnp.asarray(np.stack([sd[f] for sd in sides]))
                        for f in MaskTarget._fields))
    root, rot, losses = jax.device_get(fit_kernel(
        *(stacked[k] for k in keys), mask, cfg.fit_lr, cfg.fit_prior, cfg.fit_smooth,
        cfg.vis_threshold, cfg.fit_mask_weight, steps=cfg.fit_steps,
        side_invariant=cfg.side_invariant, sequential=jax.default_backend() == "cpu",
        use_masks=bool(with_masks)))
    for b, i in enumerate(todo):
        clip, (frame_mask, _, m_arr, prob) = clips[i], gathered[i]
        m = len(prob.idx)
        root_pos = np.array(clip.root_pos, np.float32)
        local_rot = np.array(clip.local_rot, np.float32)
        root_pos[prob.idx], local_rot[prob.idx] = root[b, :m], rot[b, :m]
        signals = "+".join(name for name, on in (("keypoints", keypoints[i] is not None),
                                                 ("masks", m_arr is not None)) if on)
        results[i] = (clip.replace(root_pos=root_pos, local_rot=local_rot),
                      dict(frames=int(frame_mask.sum()), loss_first=float(losses[b, 0]),
                           loss_last=float(losses[b, -1]), signals=signals))
    return results


def fit_keypoints_many(clips, frames, keypoints, cameras, config: CorrectConfig | None = None):
    """`fit_to_video_many` with keypoints only (no masks)."""
    return fit_to_video_many(clips, frames, keypoints, [None] * len(clips), cameras, config)


def fit_keypoints(clip, frames, keypoints, camera: Camera, config: CorrectConfig | None = None):
    """The clip with `frames` ([T] bool, or segments [(start, end)]) fitted to the 2D keypoints
    [T, 17, 3] seen by `camera` (module docstring); every other frame unchanged. Returns
    (clip, info) with info: frames fitted, the loss at the first and at the last step (the clip
    itself when nothing is fitted). Many clips, and masks: `fit_to_video_many`."""
    return fit_keypoints_many([clip], [frames], [keypoints], [camera], config)[0]


def fit_to_video(clip, frames, keypoints, masks, camera: Camera,
                 config: CorrectConfig | None = None):
    """`fit_keypoints` with masks [T, H, W] too (either may be None): `fit_to_video_many`."""
    return fit_to_video_many([clip], [frames], [keypoints], [masks], [camera], config)[0]
