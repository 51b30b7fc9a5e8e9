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

Frames without enough visible keypoints are moved by the smoothness term only. Only the fitted
frames and the two on each side of them (what their accelerations involve) enter the kernel,
padded to the detection's bucketed lengths (`detect.bucket`), so a long clip with a few short
segments costs what those segments cost, and clips with similar flagged counts share one compile.
`fit_keypoints_many` fits many clips in one batched kernel (the way to use a GPU here).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjxrestore.correct.config import CorrectConfig
from mjxrestore.correct.detect import bucket
from mjxrestore.correct.inputs import Camera
from mjxrestore.metrics import keypoints as KP
from mjxrestore.motion import rotations as R
from mjxrestore.motion.kinematics import forward_kinematics

MIN_VISIBLE = 4  # visible keypoints a frame needs for its shape term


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


def _apply(root, rot, offsets, fitted):
    q = R.quat_normalize(R.quat_mul(rot, R.axis_angle_to_quat(offsets["aa"])))
    return (jnp.where(fitted[:, None], root + offsets["root"], root),
            jnp.where(fitted[:, None, None], q, rot))


def _fit_one(root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps, lr, prior,
             smooth, vis_threshold, steps: int, side_invariant: bool):
    """Fit the frames `fitted` [N] of one sequence of clip frames to their keypoints (module
    docstring).

    Args:
      root_pos [N, 3], local_rot [N, 24, 4]: the frames; fitted, valid [N] bool (valid: not
      padding); adjacent [N] bool: frame i + 1 follows frame i in the clip (the frames may be
      gathered from several spans); keypoints [N, 17, 3]; K [3, 3], Rc [N, 3, 3], t [N, 3]
      world-to-camera.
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


@functools.partial(jax.jit, static_argnames=("steps", "side_invariant"))
def fit_kernel(root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps, lr, prior,
               smooth, vis_threshold, steps: int, side_invariant: bool = True):
    """`_fit_one` over a leading batch axis [B] of independent sequences (their own K [B, 3, 3]
    and fps [B]; the weights lr, prior, smooth, vis_threshold shared): one kernel fits many clips'
    repaired frames at once, which is what a GPU needs (one clip's 500 sequential Adam steps over
    ~100 frames are kernel-launch bound there). Returns (root_pos, local_rot, loss [B, steps])."""
    one = functools.partial(_fit_one, steps=steps, side_invariant=side_invariant)
    return jax.vmap(one, in_axes=(0,) * 10 + (None,) * 4)(
        root_pos, local_rot, fitted, valid, adjacent, keypoints, K, Rc, t, fps, lr, prior, smooth,
        vis_threshold)


class _Problem(NamedTuple):
    """One clip's fit, gathered on the host: the clip frames `idx` [m] that enter the kernel (the
    fitted frames and the two on each side of each), which of them are fitted [m], adjacency."""

    idx: np.ndarray
    fitted: np.ndarray
    adjacent: np.ndarray


def _check_and_gather(clip, frames, keypoints):
    """Validate one clip's inputs; (frame mask [T], keypoints [T, 17, 3] float32, _Problem or
    None when nothing is fitted)."""
    T = clip.num_frames
    if not isinstance(frames, np.ndarray):
        mask = np.zeros(T, bool)
        for s, e in frames:
            mask[s:e] = True
        frames = mask
    frames = np.asarray(frames, bool)
    kp = np.asarray(keypoints, np.float32)
    if frames.shape != (T,):
        raise ValueError(f"{clip.name}: fit_keypoints: expected a [{T}] frame mask, got "
                         f"{list(frames.shape)}")
    if kp.shape != (T, 17, 3):
        raise ValueError(f"{clip.name}: field 'keypoints': expected [{T}, 17, 3] (one COCO-17 "
                         f"detection per frame), got {list(kp.shape)}")
    if not np.all(np.isfinite(kp)):
        raise ValueError(f"{clip.name}: field 'keypoints': contains NaN/inf (a missed keypoint is "
                         "u = v = confidence = 0)")
    if not frames.any():
        return frames, kp, None
    idx = np.flatnonzero(np.convolve(frames, np.ones(5), "same") > 0)
    adjacent = np.append(np.diff(idx) == 1, False)
    return frames, kp, _Problem(idx, frames[idx], adjacent)


def fit_keypoints_many(clips, frames, keypoints, cameras, config: CorrectConfig | None = None):
    """`fit_keypoints` for many clips in one kernel call (`fit_kernel`): clips[i]'s `frames[i]`
    ([T_i] bool, or segments) fitted to `keypoints[i]` [T_i, 17, 3] seen by `cameras[i]`. The
    gathered frames are padded to a shared bucketed length and the batch to a power of two, so
    that batches of similar clips share a compile. Returns [(clip, info)] in input order, as
    `fit_keypoints` would for each."""
    cfg = config or CorrectConfig()
    if not len(clips) == len(frames) == len(keypoints) == len(cameras):
        raise ValueError(f"fit_keypoints_many: expected as many frame masks, keypoint arrays and "
                         f"cameras as clips ({len(clips)}), got {len(frames)}, {len(keypoints)}, "
                         f"{len(cameras)}")
    gathered = [_check_and_gather(c, f, k) for c, f, k in zip(clips, frames, keypoints)]
    results = [(c, dict(frames=0, loss_first=0.0, loss_last=0.0)) for c in clips]
    todo = [i for i, g in enumerate(gathered) if g[2] is not None]
    if not todo or cfg.fit_steps == 0:
        return results
    n = bucket(max(len(gathered[i][2].idx) for i in todo))
    B = 1 << (len(todo) - 1).bit_length()
    arrays = {k: [] for k in ("root", "rot", "fitted", "valid", "adjacent", "kp", "K", "R", "t",
                              "fps")}
    for b, i in enumerate(todo + [todo[0]] * (B - len(todo))):  # padding: the first, unfitted
        clip, (mask, kp, prob), cam = clips[i], gathered[i], cameras[i]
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
    stacked = [jnp.asarray(np.stack(arrays[k])) for k in arrays]
    root, rot, losses = jax.device_get(fit_kernel(
        *stacked, cfg.fit_lr, cfg.fit_prior, cfg.fit_smooth, cfg.vis_threshold,
        steps=cfg.fit_steps, side_invariant=cfg.side_invariant))
    for b, i in enumerate(todo):
        clip, (mask, _, prob) = clips[i], gathered[i]
        m = len(prob.idx)
        root_pos = np.array(clip.root_pos, np.float32)
        local_rot = np.array(clip.local_rot, np.float32)
        root_pos[prob.idx], local_rot[prob.idx] = root[b, :m], rot[b, :m]
        results[i] = (clip.replace(root_pos=root_pos, local_rot=local_rot),
                      dict(frames=int(mask.sum()), loss_first=float(losses[b, 0]),
                           loss_last=float(losses[b, -1])))
    return results


def fit_keypoints(clip, frames, keypoints, camera: Camera, config: CorrectConfig | None = None):
    """The clip with `frames` ([T] bool, or segments [(start, end)]) fitted to the 2D keypoints
    [T, 17, 3] seen by `camera` (module docstring); every other frame unchanged. Returns
    (clip, info) with info: frames fitted, the loss at the first and at the last step (the clip
    itself when nothing is fitted). Many clips: `fit_keypoints_many`."""
    return fit_keypoints_many([clip], [frames], [keypoints], [camera], config)[0]
