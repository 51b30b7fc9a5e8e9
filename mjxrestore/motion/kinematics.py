"""Forward kinematics of the SMPL-24 skeleton and the humanoid's generalised coordinates, in JAX.

This is the one place where derived quantities come from: global joint positions and rotations,
their velocities, and the MuJoCo humanoid's qpos/qvel. It matches MuJoCo's kinematics of the
generated model exactly: body k of the model is SMPL joint `MJCF_ORDER[k]`, placed at its rest
offset from the parent and rotated by three hinges x, y, z (see `rotations.quat_to_hinge_xyz`).

Layouts:
  qpos [..., 76] = pelvis position (3), pelvis quaternion (4), then 3 hinge angles for each non-root
                   body in MuJoCo body order (23 x 3).
  qvel [..., 75] = pelvis linear velocity in the world frame (3), pelvis angular velocity in the
                   pelvis frame (3) -- MuJoCo's free-joint convention -- then the 69 hinge rates.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import MJCF_ORDER, NUM_JOINTS, PARENTS, REST_OFFSETS
from mjxrestore.motion import rotations as R

NQ = 7 + 3 * (NUM_JOINTS - 1)
NV = 6 + 3 * (NUM_JOINTS - 1)
_HINGE_JOINTS = np.asarray(MJCF_ORDER[1:])  # SMPL joint of each hinge triple, in qpos order
_HINGE_OF_JOINT = np.argsort(_HINGE_JOINTS)  # hinge triple of each SMPL joint 1..J-1


@functools.lru_cache(maxsize=16)
def tree_levels(parents: tuple[int, ...]):
    """The skeleton's joints by depth, for kinematics one tree level at a time: a tuple of
    (joints of the level, positions of their parents in the concatenation of the levels before)
    and the permutation from that concatenation (root first, then level by level) back to joint
    order. One batched step per level (8 for SMPL-24) instead of one per joint (23) gives XLA a
    program a third the size: it compiles faster and runs as fewer kernels."""
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        if not 0 <= parents[j] < j:
            raise ValueError(f"kinematics: joint {j}'s parent {parents[j]} must come before it")
        depth[j] = depth[parents[j]] + 1
    order, levels = [0], []
    for d in range(1, max(depth) + 1):
        joints = [j for j in range(len(parents)) if depth[j] == d]
        slot = {j: k for k, j in enumerate(order)}
        levels.append((np.asarray(joints), np.asarray([slot[parents[j]] for j in joints])))
        order += joints
    return tuple(levels), np.argsort(order)


def _levels(parents):
    return tree_levels(tuple(int(p) for p in parents))


def forward_kinematics(root_pos, local_rot, offsets=REST_OFFSETS, parents=PARENTS):
    """Global joint positions and rotations.

    Args:
      root_pos: [..., 3] pelvis world position.
      local_rot: [..., J, 4] local rotations (joint 0 global).
      offsets: [J, 3] rest offsets from each joint's parent.
    Returns:
      (positions [..., J, 3], rotations [..., J, 4]) in the world frame.
    """
    local_rot = jnp.asarray(local_rot)
    offsets = jnp.asarray(offsets, dtype=local_rot.dtype)
    levels, to_joint_order = _levels(parents)
    pos = jnp.asarray(root_pos, dtype=local_rot.dtype)[..., None, :]
    rot = local_rot[..., :1, :]
    for joints, par in levels:  # pos/rot hold the levels so far, root first
        p_rot, p_pos = rot[..., par, :], pos[..., par, :]
        pos = jnp.concatenate(
            [pos, p_pos + R.quat_rotate(p_rot, jnp.broadcast_to(offsets[joints], p_pos.shape))],
            axis=-2)
        rot = jnp.concatenate([rot, R.quat_mul(p_rot, local_rot[..., joints, :])], axis=-2)
    return pos[..., to_joint_order, :], rot[..., to_joint_order, :]


def finite_difference_velocities(positions, rotations, fps):
    """World-frame linear and angular velocities by forward differences over the time axis.

    Args:
      positions: [T, ..., 3]; rotations: [T, ..., 4] (same leading axes).
    Returns:
      (linear [T, ..., 3], angular [T, ..., 3]); the last frame repeats the one before it.
      Angular velocity is log(q[t+1] q[t]^-1) * fps, the world-frame rate that MuJoCo's
      integrator would need to carry q[t] to q[t+1] in one step of 1/fps.
    """
    positions = jnp.asarray(positions)
    rotations = jnp.asarray(rotations)
    lin = (positions[1:] - positions[:-1]) * fps
    dq = R.quat_mul(rotations[1:], R.quat_conj(rotations[:-1]))
    ang = R.quat_to_axis_angle(dq) * fps
    lin = jnp.concatenate([lin, lin[-1:]], axis=0)
    ang = jnp.concatenate([ang, ang[-1:]], axis=0)
    return lin, ang


def to_qpos(root_pos, local_rot):
    """Pose to humanoid qpos [..., 76]."""
    local_rot = jnp.asarray(local_rot)
    hinges = R.quat_to_hinge_xyz(local_rot[..., _HINGE_JOINTS, :])  # [..., 23, 3]
    lead = local_rot.shape[:-2]
    return jnp.concatenate([
        jnp.asarray(root_pos, dtype=local_rot.dtype),
        R.quat_canonical(R.quat_normalize(local_rot[..., 0, :])),
        hinges.reshape(lead + (3 * (NUM_JOINTS - 1),)),
    ], axis=-1)


def from_qpos(qpos):
    """Humanoid qpos [..., 76] to (root_pos [..., 3], local_rot [..., 24, 4]); exact inverse of
    `to_qpos` for hinge angles with |y| < pi/2."""
    qpos = jnp.asarray(qpos)
    lead = qpos.shape[:-1]
    hinges = qpos[..., 7:].reshape(lead + (NUM_JOINTS - 1, 3))
    quats = R.hinge_xyz_to_quat(hinges)  # [..., 23, 4] in MuJoCo order
    inv = np.argsort(_HINGE_JOINTS)  # hinge triple index of SMPL joints 1..23
    local = jnp.concatenate([R.quat_normalize(qpos[..., None, 3:7]), quats[..., inv, :]], axis=-2)
    return qpos[..., :3], local


def qvel_from_qpos(qpos, fps):
    """Forward-difference qvel [T, 75] from a qpos trajectory [T, 76] at `fps` (MuJoCo's
    mj_differentiatePos convention: free-joint angular velocity in the pelvis frame)."""
    qpos = jnp.asarray(qpos)
    lin = (qpos[1:, :3] - qpos[:-1, :3]) * fps
    q0, q1 = qpos[:-1, 3:7], qpos[1:, 3:7]
    ang = R.quat_to_axis_angle(R.quat_mul(R.quat_conj(q0), q1)) * fps
    hinge = R.wrap_angle(qpos[1:, 7:] - qpos[:-1, 7:]) * fps
    qvel = jnp.concatenate([lin, ang, hinge], axis=-1)
    return jnp.concatenate([qvel, qvel[-1:]], axis=0)


def body_velocities(qpos, qvel, offsets=REST_OFFSETS, parents=PARENTS):
    """Instantaneous world-frame velocities of every joint origin from the humanoid state.

    Args:
      qpos: [..., 76], qvel: [..., 75] (layouts above).
    Returns:
      (positions [..., 24, 3], rotations [..., 24, 4], linear [..., 24, 3], angular [..., 24, 3]),
      exactly what MuJoCo reports for each body frame (mj_objectVelocity of the xbody, world frame).
      The relative angular velocity of a joint with hinge rates (da, db, dc) is
      da x + db Rx(a) y + dc Rx(a) Ry(b) z in the parent frame; a child's origin moves with
      v_parent + w_parent x (p - p_parent).
    """
    qpos = jnp.asarray(qpos)
    qvel = jnp.asarray(qvel)
    lead = qpos.shape[:-1]
    root_pos, local = from_qpos(qpos)
    pos, rot = forward_kinematics(root_pos, local, offsets, parents)
    angles = qpos[..., 7:].reshape(lead + (NUM_JOINTS - 1, 3))
    rates = qvel[..., 6:].reshape(lead + (NUM_JOINTS - 1, 3))
    qx = R.quat_from_axis(0, angles[..., 0])
    qxy = R.quat_mul(qx, R.quat_from_axis(1, angles[..., 1]))
    ex = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], qpos.dtype), rates.shape)
    ey = R.quat_rotate(qx, jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0], qpos.dtype), rates.shape))
    ez = R.quat_rotate(qxy, jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], qpos.dtype), rates.shape))
    w_rel = rates[..., 0:1] * ex + rates[..., 1:2] * ey + rates[..., 2:3] * ez  # [..., 23, 3]
    # Each joint's angular velocity relative to its parent, in the world frame (its parent's
    # rotation applied), for joints 1..J-1; the world rates then add up one tree level at a time.
    par = np.asarray([int(p) for p in parents])
    dw = R.quat_rotate(rot[..., par[1:], :], w_rel[..., _HINGE_OF_JOINT, :])  # [..., J-1, 3]
    levels, to_joint_order = _levels(parents)
    ang = R.quat_rotate(rot[..., 0, :], qvel[..., 3:6])[..., None, :]
    lin = qvel[..., None, 0:3]
    for joints, p_slot in levels:  # ang/lin hold the levels so far, root first
        p_ang, p_lin = ang[..., p_slot, :], lin[..., p_slot, :]
        arm = pos[..., joints, :] - pos[..., par[joints], :]
        ang = jnp.concatenate([ang, p_ang + dw[..., joints - 1, :]], axis=-2)
        lin = jnp.concatenate([lin, p_lin + jnp.cross(p_ang, arm)], axis=-2)
    return pos, rot, lin[..., to_joint_order, :], ang[..., to_joint_order, :]


def trajectory_kinematics(root_pos, local_rot, fps, offsets=REST_OFFSETS):
    """Everything derived from a motion, as a dict of arrays with leading axis T:
    joint_pos [T,24,3], joint_rot [T,24,4], joint_linvel, joint_angvel [T,24,3] (world),
    qpos [T,76], qvel [T,75]. Jit-able (fps static)."""
    pos, rot = forward_kinematics(root_pos, local_rot, offsets)
    lin, ang = finite_difference_velocities(pos, rot, fps)
    qpos = to_qpos(root_pos, local_rot)
    qvel = qvel_from_qpos(qpos, fps)
    return dict(joint_pos=pos, joint_rot=rot, joint_linvel=lin, joint_angvel=ang,
                qpos=qpos, qvel=qvel)


_trajectory_kinematics_jit = jax.jit(trajectory_kinematics, static_argnums=(2,))


def clip_kinematics(clip, offsets=REST_OFFSETS, pad_to: int | None = None):
    """`trajectory_kinematics` of a clip, compiled once per padded length.

    The clip is padded to `pad_to` frames (default: the next multiple of 64) by repeating its last
    frame, so clips of similar length share one compiled program; the result is cut back to the
    clip's length, with the last frame's velocities repeating the frame before it.
    """
    T = clip.num_frames
    L = int(pad_to or -(-T // 64) * 64)
    root = np.asarray(clip.root_pos, np.float32)
    rot = np.asarray(clip.local_rot, np.float32)
    if L > T:
        root = np.concatenate([root, np.repeat(root[-1:], L - T, axis=0)])
        rot = np.concatenate([rot, np.repeat(rot[-1:], L - T, axis=0)])
    out = _trajectory_kinematics_jit(jnp.asarray(root), jnp.asarray(rot), float(clip.fps),
                                     jnp.asarray(offsets, jnp.float32))
    out = {k: v[:T] for k, v in out.items()}
    for k in ("joint_linvel", "joint_angvel", "qvel"):
        out[k] = out[k].at[T - 1].set(out[k][T - 2])
    return out


@functools.partial(jax.jit, static_argnums=(4,))
def _chunk_kinematics(root_pos, local_rot, prev, nxt, fps, offsets):
    """`trajectory_kinematics` of C frames from C + 2 rows (one more on either side): the rows'
    poses, velocities of frame i by the forward difference of rows prev[i] -> nxt[i] [C]."""
    pos, rot = forward_kinematics(root_pos, local_rot, offsets)
    qpos = to_qpos(root_pos, local_rot)
    pair = lambda x: jnp.stack([x[prev], x[nxt]], axis=1)  # noqa: E731  [C, 2, ...]

    def velocities(p, r, q):  # of one 2-frame motion: the forward difference
        lin, ang = finite_difference_velocities(p, r, fps)
        return lin[0], ang[0], qvel_from_qpos(q, fps)[0]

    lin, ang, qvel = jax.vmap(velocities)(pair(pos), pair(rot), pair(qpos))
    return dict(joint_pos=pos[1:-1], joint_rot=rot[1:-1], joint_linvel=lin, joint_angvel=ang,
                qpos=qpos[1:-1], qvel=qvel)


def concatenated_kinematics(root_pos, local_rot, lengths, fps: float, offsets=REST_OFFSETS,
                            out=None, chunk: int = 4096) -> dict:
    """`clip_kinematics` of many clips laid end to end, in fixed chunks of frames.

    Why: a motion library of thousands of clips (AMASS: 11 K) would compile `clip_kinematics`
    once per 64-frame length and dispatch it once per clip; every quantity but the velocities is
    per frame, and a velocity is a difference of two frames of the same clip, so the frames go
    through in chunks of `chunk` (one compiled program for any library), each with one frame
    either side for the differences across its edges.

    Args:
      root_pos: [F, 3], local_rot: [F, 24, 4]: the clips' frames concatenated (float32).
      lengths: [N] frames of each clip (sum F; each >= 2).
      out: optional dict of arrays [>= F, ...] (the `trajectory_kinematics` keys) to fill.
    Returns:
      dict of numpy arrays [F, ...] (or `out`, filled in its first F rows): per clip what
      `clip_kinematics` gives, the last frame's velocities repeating the frame before.
    """
    root_pos = np.asarray(root_pos, np.float32)
    local_rot = np.asarray(local_rot, np.float32)
    lengths = np.asarray(lengths, np.int64)
    F = int(lengths.sum())
    if root_pos.shape[0] != F or local_rot.shape[0] != F or np.any(lengths < 2):
        raise ValueError(f"concatenated_kinematics: {root_pos.shape[0]} root and "
                         f"{local_rot.shape[0]} rotation frames for clips of {F} frames in all "
                         f"(each needs >= 2)")
    # Forward difference f -> f + 1, except on a clip's last frame: f - 1 -> f.
    f = np.arange(F)
    last = np.zeros(F, bool)
    last[np.cumsum(lengths) - 1] = True
    prev, nxt = np.where(last, f - 1, f), np.where(last, f, f + 1)
    offsets = jnp.asarray(offsets, jnp.float32)
    if out is None:
        out = {}
    for a in range(0, F, chunk):
        b = min(a + chunk, F)
        rows = np.clip(np.arange(a - 1, a + chunk + 1), 0, F - 1)  # C + 2 rows around [a, b)
        local = lambda g: np.pad(g[a:b] - (a - 1), (0, chunk - (b - a)), constant_values=1)  # noqa
        kin = _chunk_kinematics(root_pos[rows], local_rot[rows], local(prev), local(nxt),
                                float(fps), offsets)
        for k, v in kin.items():
            if k not in out:
                out[k] = np.empty((F,) + v.shape[1:], np.float32)
            out[k][a:b] = np.asarray(v[: b - a])
    return out


def joint_positions(clip, offsets=REST_OFFSETS):
    """Global joint positions [T, 24, 3] of a clip."""
    return forward_kinematics(clip.root_pos, clip.local_rot, offsets)[0]
