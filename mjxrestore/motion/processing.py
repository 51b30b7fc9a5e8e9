"""Clip processing that every importer and the motion library share: resampling to a fixed rate,
putting the soles on the floor, left/right mirroring, and temporal smoothing.

Camera extras follow the project's convention (also used by the SMPL-family importers): `cam_K [3, 3]`
intrinsics, and world-to-camera extrinsics `cam_R [T, 3, 3]`, `cam_t [T, 3]` with
x_cam = cam_R @ x_world + cam_t (camera frame x right, y down, z forward). Operations that move or
reflect the world update the extrinsics so that the camera keeps seeing the same image.

Everything here runs on the host in numpy (float64 inside, float32 out) when given host arrays: it
runs once per clip on clips of every length, where JAX would compile each op for each new length.
`lowest_sole_height` and `mirror_quat` stay JAX-traceable for JAX inputs (the env uses them in jit).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip

# Half height of the toe box: the toe joint (L/R_Foot) sits this far above the toe box's bottom,
# which in the rest pose is level with the sole (ankle z - SOLE_BELOW_ANKLE, offsets' Foot z -0.055).
TOE_HALF_HEIGHT = 0.025

# Reflection of the world through the x-z plane (y -> -y): the left/right mirror.
_MIRROR_WORLD = np.diag([1.0, -1.0, 1.0])
# The matching camera-frame reflection (x right -> x left): the image flipped horizontally about
# the principal point.
_MIRROR_CAMERA = np.diag([-1.0, 1.0, 1.0])

_TIME_TOL = 1e-4  # seconds: an output time this close past the last source time is still kept


# --- host quaternion algebra ----------------------------------------------------------------------
# Numpy twins of `rotations` (same conventions, (w, x, y, z)) for code that runs once per clip on the
# host: this module and `retarget`.


def np_quat_mul(a, b):
    """Hamilton product a * b [..., 4] (apply b first), as `rotations.quat_mul`."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def np_quat_rotate(q, v):
    """Vectors v [..., 3] rotated by unit quaternions q [..., 4], as `rotations.quat_rotate`."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def np_quat_normalize(q):
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-9)


def np_quat_conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def np_quat_between_vectors(u, v):
    """Minimal rotation [..., 4] taking direction u [..., 3] onto v [..., 3], as
    `rotations.quat_between_vectors` (opposite vectors: a half turn about an axis normal to u)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
    dot = np.sum(u * v, axis=-1, keepdims=True)
    alt = np.cross(u, np.broadcast_to([1.0, 0.0, 0.0], u.shape))
    alt = np.where(np.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6,
                   np.cross(u, np.broadcast_to([0.0, 1.0, 0.0], u.shape)), alt)
    q = np.where(dot < -1.0 + 1e-6, np.concatenate([np.zeros_like(dot), alt], axis=-1),
                 np.concatenate([1.0 + dot, np.cross(u, v)], axis=-1))
    return np_quat_normalize(q)


def np_slerp(q0, q1, t):
    """Shortest-arc slerp [..., 4] with t [...] in [0, 1], as `rotations.slerp`."""
    t = np.asarray(t)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6  # (nearly) the same rotation: lerp, renormalised below
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return np_quat_normalize(w0 * q0 + w1 * q1)


def np_quat_to_matrix(q):
    """Rotation matrices [..., 3, 3] of unit quaternions [..., 4]."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def np_matrix_to_quat(m):
    """Unit quaternions [..., 4] with w >= 0 of rotation matrices [..., 3, 3], as
    `rotations.matrix_to_quat`. Each is built from the largest of 4 w^2, 4 x^2, 4 y^2, 4 z^2 (read
    off the trace and diagonal), so no division is ill-conditioned."""
    m = np.asarray(m, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Each candidate row is a positive multiple (4 q_k) of the quaternion.
    cand = np.stack([
        np.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0],
                  m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22,
                  m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                  m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], axis=-2)  # [..., 4 candidates, 4]
    k = np.argmax(np.stack([cand[..., i, i] for i in range(4)], -1), axis=-1)
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q = np_quat_normalize(q)
    return np.where(q[..., :1] < 0.0, -q, q)


def np_forward_kinematics(root_pos, local_rot, offsets, parents=S.PARENTS):
    """World joint positions [T, J, 3] and global rotations [T, J, 4] (float64), as
    `kinematics.forward_kinematics`; the host twin used where a clip is processed once."""
    root_pos = np.asarray(root_pos, dtype=np.float64)
    local_rot = np.asarray(local_rot, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.float64)
    pos, rot = [root_pos], [local_rot[:, 0]]
    for j in range(1, len(parents)):
        p = parents[j]
        pos.append(pos[p] + np_quat_rotate(rot[p], np.broadcast_to(offsets[j], pos[p].shape)))
        rot.append(np_quat_mul(rot[p], local_rot[:, j]))
    return np.stack(pos, axis=-2), np.stack(rot, axis=-2)


def np_joint_positions(root_pos, local_rot, offsets, parents=S.PARENTS):
    """World joint positions [T, J, 3] (float64), `np_forward_kinematics`'s first output."""
    return np_forward_kinematics(root_pos, local_rot, offsets, parents)[0]


# --- resampling ----------------------------------------------------------------------------------


def _segments(src_times, fps):
    """Output times (from the first source time) and, for each, the source segment and weight.

    Returns (times [T'], i0 [T'], i1 [T'], alpha [T']) with sample = (1 - alpha) x[i0] + alpha x[i1].
    """
    s = np.asarray(src_times, dtype=np.float64)
    if s.ndim != 1 or s.shape[0] < 1:
        raise ValueError(f"src_times: expected shape [T] with T >= 1, got {list(s.shape)}")
    if not np.all(np.isfinite(s)):
        raise ValueError("src_times: contains NaN/inf")
    if s.shape[0] > 1 and np.any(np.diff(s) <= 0.0):
        k = int(np.argmax(np.diff(s) <= 0.0))
        raise ValueError(f"src_times: expected strictly increasing times, got {s[k]} then "
                         f"{s[k + 1]} at frames {k}, {k + 1}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps: expected a positive number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0.0:
        raise ValueError(f"fps: expected a positive number, got {fps!r}")
    s = s - s[0]
    n = int(np.floor(s[-1] * fps + _TIME_TOL * fps)) + 1
    times = np.arange(n, dtype=np.float64) / fps
    if s.shape[0] == 1:
        zeros = np.zeros(n, dtype=np.int64)
        return times, zeros, zeros, np.zeros(n)
    i0 = np.clip(np.searchsorted(s, times, side="right") - 1, 0, s.shape[0] - 2)
    i1 = i0 + 1
    alpha = np.clip((times - s[i0]) / (s[i1] - s[i0]), 0.0, 1.0)
    return times, i0, i1, alpha


def _lerp(x, i0, i1, alpha, xp):
    a = xp.asarray(alpha, dtype=x.dtype).reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - a) * x[i0] + a * x[i1]


def resample_times(root_pos, local_rot, src_times, fps):
    """Resample a motion sampled at arbitrary increasing times onto a uniform grid.

    The output frames are at 0, 1/fps, 2/fps, ... (relative to `src_times[0]`) up to and including
    the last source time. Positions are interpolated linearly, rotations by slerp (shortest arc).

    Args:
      root_pos: [T, 3] pelvis positions (numpy or JAX).
      local_rot: [T, J, 4] unit quaternions (w, x, y, z).
      src_times: [T] strictly increasing sample times, seconds (host array).
      fps: output frame rate.
    Returns:
      (root_pos [T', 3], local_rot [T', J, 4]); JAX arrays (computed in JAX, so traceable) if
      `local_rot` is one, else numpy float32 (computed in float64 on the host: no compilation per
      clip length).
    """
    as_jax = isinstance(local_rot, jax.Array)
    xp = jnp if as_jax else np
    rp, lr = xp.asarray(root_pos), xp.asarray(local_rot)
    if rp.ndim != 2 or rp.shape[1] != 3:
        raise ValueError(f"root_pos: expected shape [T, 3], got {list(rp.shape)}")
    if lr.ndim != 3 or lr.shape[2] != 4:
        raise ValueError(f"local_rot: expected shape [T, J, 4], got {list(lr.shape)}")
    T = np.shape(src_times)[0] if np.ndim(src_times) == 1 else -1
    if rp.shape[0] != lr.shape[0] or rp.shape[0] != T:
        raise ValueError(f"root_pos, local_rot and src_times must have the same number of frames, "
                         f"got {rp.shape[0]}, {lr.shape[0]} and {np.shape(src_times)}")
    _, i0, i1, alpha = _segments(src_times, fps)
    if as_jax:
        out_pos = _lerp(rp, i0, i1, alpha, jnp)
        out_rot = R.slerp(lr[i0], lr[i1], jnp.asarray(alpha, dtype=lr.dtype)[:, None])
        return out_pos, out_rot
    rp, lr = rp.astype(np.float64), lr.astype(np.float64)
    out_pos = _lerp(rp, i0, i1, alpha, np)
    out_rot = np_slerp(lr[i0], lr[i1], alpha[:, None])
    return out_pos.astype(np.float32), out_rot.astype(np.float32)


def _is_rotation_stack(a) -> bool:
    if a.ndim < 3 or a.shape[-2:] != (3, 3) or a.dtype.kind != "f":
        return False
    eye = np.einsum("...ij,...kj->...ik", a, a)
    return bool(np.allclose(eye, np.eye(3), atol=1e-3)
                and np.allclose(np.linalg.det(a), 1.0, atol=1e-3))


def _resample_extra(v, i0, i1, alpha):
    """One per-frame extra [T, ...]: rotation matrices by slerp, floats linearly, anything else
    (integer flags, indices, strings) from the nearer source frame."""
    a = np.asarray(v)
    if _is_rotation_stack(a):
        q = np_matrix_to_quat(a)
        w = alpha.reshape((-1,) + (1,) * (q.ndim - 2))
        return np_quat_to_matrix(np_slerp(q[i0], q[i1], w)).astype(a.dtype)
    if a.dtype.kind in "fc":
        return np.asarray(_lerp(a, i0, i1, alpha, np), dtype=a.dtype)
    return a[np.where(alpha < 0.5 - 1e-6, i0, i1)]  # a halfway tie takes the later frame


def resample_extras(extras, src_times, fps):
    """Per-frame extras [T, ...] (leading axis = len(src_times)) on the grid of `resample_times`;
    other entries are returned unchanged. Same rules as `resample`."""
    T = int(np.shape(src_times)[0])
    _, i0, i1, alpha = _segments(src_times, fps)
    return {k: (_resample_extra(v, i0, i1, alpha) if np.ndim(v) > 0 and np.shape(v)[0] == T
                else v) for k, v in dict(extras).items()}


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at a new frame rate (same duration, rounded down to whole output frames).

    Per-frame extras (leading axis of length T) are resampled too: rotation-matrix stacks such as
    `cam_R` by slerp, other float arrays linearly, non-float arrays from the nearest frame.
    Static extras (e.g. `cam_K`) are kept. `meta["resampled_from_fps"]` records the source rate.
    """
    fps = float(fps)
    if abs(fps - clip.fps) < 1e-9:
        return clip
    T = clip.num_frames
    src = np.arange(T, dtype=np.float64) / clip.fps
    times = _segments(src, fps)[0]
    if times.shape[0] < 2:
        raise ValueError(f"{clip.name}: resampling {T} frames at {clip.fps:g} fps to {fps:g} fps "
                         f"leaves {times.shape[0]} frame; a clip needs at least 2")
    root_pos, local_rot = resample_times(clip.root_pos, clip.local_rot, src, fps)
    extras = resample_extras(clip.extras, src, fps)
    meta = {"resampled_from_fps": float(clip.meta.get("resampled_from_fps", clip.fps))}
    return clip.replace(fps=fps, root_pos=root_pos, local_rot=local_rot, extras=extras, meta=meta,
                        source=str(clip.meta.get("source", clip.name)))


# --- rigid changes of the world frame ------------------------------------------------------------


def transform_world(clip: Clip, rot, trans) -> Clip:
    """The clip seen in another world frame, x' = rot @ x + trans (rot: [3, 3] or per frame
    [T, 3, 3], proper rotations; trans: [3] or [T, 3]). Moves the root and turns its orientation;
    camera extrinsics follow (cam_R' = cam_R rot^T, cam_t' = cam_t - cam_R' trans), so projections
    are unchanged. Used to bring a camera-frame capture into a world frame given the camera."""
    T = clip.num_frames
    rot = np.broadcast_to(np.asarray(rot, dtype=np.float64), (T, 3, 3))
    trans = np.broadcast_to(np.asarray(trans, dtype=np.float64), (T, 3))
    if not np.allclose(np.einsum("tij,tkj->tik", rot, rot), np.eye(3), atol=1e-4) or \
            not np.allclose(np.linalg.det(rot), 1.0, atol=1e-4):
        raise ValueError("rot: expected proper rotation matrices (orthonormal, det +1)")
    root_pos = np.einsum("tij,tj->ti", rot, np.asarray(clip.root_pos, np.float64)) + trans
    local_rot = np.asarray(clip.local_rot).copy()
    local_rot[:, 0] = np_quat_mul(np_matrix_to_quat(rot), local_rot[:, 0].astype(np.float64))
    extras = dict(clip.extras)
    if "cam_R" in extras and "cam_t" in extras:
        cam_R = np.einsum("tij,tkj->tik", np.broadcast_to(
            np.asarray(extras["cam_R"], np.float64), (T, 3, 3)), rot)
        cam_t = np.asarray(extras["cam_t"], np.float64) - np.einsum("tij,tj->ti", cam_R, trans)
        extras["cam_R"] = cam_R.astype(np.asarray(extras["cam_R"]).dtype)
        extras["cam_t"] = cam_t.astype(np.asarray(extras["cam_t"]).dtype)
    return clip.replace(root_pos=root_pos.astype(np.float32), local_rot=local_rot, extras=extras,
                        source=str(clip.meta.get("source", clip.name)))


# --- ground -------------------------------------------------------------------------------------


def lowest_sole_height(joint_pos):
    """Per-frame height [T] of the lowest sole point, from joint positions [T, 24, 3]: the ankles'
    soles lie SOLE_BELOW_ANKLE below the ankle joints, the toe boxes' bottoms TOE_HALF_HEIGHT below
    the toe joints (foot pitch/roll is ignored: it is a floor estimate, not a contact model).
    Numpy in, numpy out; anything else (JAX arrays, tracers) goes through jnp."""
    xp = np if isinstance(joint_pos, np.ndarray) else jnp
    z = xp.asarray(joint_pos)[..., 2]
    ankles = [S.JOINT_INDEX["L_Ankle"], S.JOINT_INDEX["R_Ankle"]]
    toes = [S.JOINT_INDEX["L_Foot"], S.JOINT_INDEX["R_Foot"]]
    return xp.minimum(xp.min(z[..., ankles], axis=-1) - S.SOLE_BELOW_ANKLE,
                      xp.min(z[..., toes], axis=-1) - TOE_HALF_HEIGHT)


def shift_world(extras, shift):
    """Extrinsics after the world moved by `shift` [3] (or per frame [T, 3]; x' = x + shift):
    t' = t - R shift."""
    if "cam_R" not in extras or "cam_t" not in extras:
        return dict(extras)
    cam_R = np.asarray(extras["cam_R"])
    cam_t = np.asarray(extras["cam_t"])
    out = dict(extras)
    out["cam_t"] = (cam_t - np.einsum("...ij,...j->...i", cam_R, shift)).astype(cam_t.dtype)
    return out


def ground_align(clip: Clip, offsets=S.REST_OFFSETS, percentile: float = 2.0) -> Clip:
    """Shift the clip vertically so that the floor (z = 0) is where the soles are.

    The floor height is the `percentile`-th percentile over frames of the lowest sole point per
    frame (see `lowest_sole_height`): a low percentile ignores a few frames of noisy capture that
    dip below the floor; `percentile=0` uses the minimum (no sole ever below the floor). Jumps and
    flips are fine as long as the feet touch the ground in more than `percentile` % of the frames.

    Args:
      clip: the motion.
      offsets: [24, 3] skeleton rest offsets used for forward kinematics.
      percentile: in [0, 100).
    Returns:
      The clip with root_pos z shifted (camera extrinsics follow); `meta["ground_shift"]` is the
      applied shift in metres.
    """
    if not 0.0 <= float(percentile) < 100.0:
        raise ValueError(f"percentile: expected a number in [0, 100), got {percentile!r}")
    pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot), offsets)
    floor = float(np.percentile(lowest_sole_height(pos), float(percentile)))
    shift = np.array([0.0, 0.0, -floor])
    root_pos = np.asarray(clip.root_pos, dtype=np.float32) + shift.astype(np.float32)
    meta = {"ground_shift": float(clip.meta.get("ground_shift", 0.0)) - floor}
    return clip.replace(root_pos=root_pos, extras=shift_world(clip.extras, shift), meta=meta,
                        source=str(clip.meta.get("source", clip.name)))


# --- mirroring ----------------------------------------------------------------------------------


def mirror_quat(q):
    """Rotation conjugated by the y -> -y reflection, M R M: (w, x, y, z) -> (w, -x, y, -z).
    Numpy in, numpy out; anything else goes through jnp."""
    xp = np if isinstance(q, np.ndarray) else jnp
    q = xp.asarray(q)
    return q * xp.array([1.0, -1.0, 1.0, -1.0], dtype=q.dtype)


def mirror_offsets(offsets=S.REST_OFFSETS):
    """The skeleton that mirroring maps a skeleton onto: offsets'[j] = M offsets[MIRROR[j]], [24, 3].
    FK(mirror(clip), mirror_offsets(off)) = M FK(clip, off)[MIRROR]; for a left/right symmetric
    skeleton it equals `offsets`."""
    off = np.asarray(offsets, dtype=np.float64)
    return off[list(S.MIRROR)] @ _MIRROR_WORLD.T


# --- smoothing ----------------------------------------------------------------------------------


def _gaussian_taps(sigma_frames: float, num_frames: int) -> np.ndarray:
    """Gaussian weights [2h+1] summing to 1, h = 3 sigma (at most num_frames - 1)."""
    h = min(int(np.ceil(3.0 * sigma_frames)), num_frames - 1)
    taps = np.exp(-0.5 * (np.arange(-h, h + 1) / sigma_frames) ** 2)
    return taps / taps.sum()


def _convolved(padded, taps, num_frames: int):
    """sum_j taps[j] padded[j + t] for t < num_frames: the padded signal [T + 2h, ...] filtered."""
    return sum(w * padded[j: j + num_frames] for j, w in enumerate(taps))


def smoothed(clip: Clip, sigma_s: float) -> Clip:
    """The clip with its root path and every joint rotation Gaussian-smoothed over time (sigma
    `sigma_s` seconds; 0: the clip itself). A video estimate jitters from frame to frame; a
    simulated body tracking that jitter drives its planted feet with it, and they slide.

    The ends are point-reflected (x[-k] = 2 x[0] - x[k]; for rotations q0 q_k^-1 q0), so a
    straight-line or constant-rate motion is unchanged up to its first and last frames.
    Rotations are smoothed as quaternions made sign-continuous along time and renormalised: at
    the few frames of sigma this is for, that chordal mean is the rotational one to well under a
    degree. A peak is lowered, so keep sigma below the motion's own time scale (at 30 fps, one
    or two frames)."""
    if not np.isfinite(sigma_s) or sigma_s < 0:
        raise ValueError(f"smoothing sigma must be a finite number of seconds >= 0, got {sigma_s!r}")
    T = clip.num_frames
    sigma_frames = float(sigma_s) * clip.fps
    if sigma_frames <= 0 or T < 2:
        return clip
    taps = _gaussian_taps(sigma_frames, T)
    h = len(taps) // 2
    root = np.asarray(clip.root_pos, np.float64)
    root = _convolved(np.concatenate([2.0 * root[:1] - root[1: h + 1][::-1], root,
                                      2.0 * root[-1:] - root[-h - 1: -1][::-1]]), taps, T)
    q = np.asarray(clip.local_rot, np.float64)
    flips = np.sum(q[1:] * q[:-1], axis=-1) < 0  # [T-1, J]: a sign change between neighbours
    parity = np.concatenate([np.zeros_like(flips[:1]), np.cumsum(flips, axis=0) % 2])
    q = q * np.where(parity, -1.0, 1.0)[..., None]
    head = np_quat_mul(np_quat_mul(q[:1], np_quat_conj(q[1: h + 1][::-1])), q[:1])
    tail = np_quat_mul(np_quat_mul(q[-1:], np_quat_conj(q[-h - 1: -1][::-1])), q[-1:])
    q = np_quat_normalize(_convolved(np.concatenate([head, q, tail]), taps, T))
    return clip.replace(root_pos=root.astype(np.float32), local_rot=q.astype(np.float32),
                        meta={"smoothed_sigma_s": float(sigma_s)},
                        source=str(clip.meta.get("source", clip.name)))


def mirror(clip: Clip) -> Clip:
    """Left/right mirror image of a clip (data augmentation): the world reflected through the x-z
    plane (y -> -y) and left and right joints swapped, so the result is again a valid SMPL-24 motion
    with proper rotations. Mirroring twice gives back the clip.

    Camera extrinsics become those of the same camera seeing the reflected world through a
    horizontally flipped image (cam_R' = Mc cam_R M, cam_t' = Mc cam_t). Other per-frame extras
    (e.g. 2D keypoints in the original image) do not mirror meaningfully and are dropped, listed in
    `meta["mirror_dropped_extras"]`.
    """
    idx = list(S.MIRROR)
    root_pos = np.asarray(clip.root_pos, dtype=np.float32) * np.array([1.0, -1.0, 1.0],
                                                                      dtype=np.float32)
    local_rot = np.asarray(mirror_quat(np.asarray(clip.local_rot)[:, idx]), dtype=np.float32)
    T = clip.num_frames
    extras, dropped = {}, []
    for k, v in clip.extras.items():
        if k == "cam_R":
            extras[k] = (_MIRROR_CAMERA @ np.asarray(v) @ _MIRROR_WORLD).astype(np.asarray(v).dtype)
        elif k == "cam_t":
            extras[k] = (np.asarray(v) @ _MIRROR_CAMERA.T).astype(np.asarray(v).dtype)
        elif k == "cam_K" or not (np.ndim(v) > 0 and np.shape(v)[0] == T):
            extras[k] = v
        else:
            dropped.append(k)
    meta = {"mirrored": 1 - int(clip.meta.get("mirrored", 0))}
    if dropped:
        meta["mirror_dropped_extras"] = ",".join(sorted(dropped))
    return clip.replace(root_pos=root_pos, local_rot=local_rot, extras=extras, meta=meta,
                        source=str(clip.meta.get("source", clip.name)))
