"""Motion features of the in-betweener: a window of a clip in a canonical frame, and back.

The canonical frame of a window is the ground frame of one reference frame `ref` (a known frame):
its pelvis's horizontal position is the origin and its heading (yaw) is +x, so the network sees
the same numbers wherever and whichever way the person moves in the world. Per frame [D]:

  root [0:3]       pelvis position in the canonical frame (x, y offsets from the reference, height)
  root_rot [3:9]   6D pelvis rotation in the canonical frame
  rot [9:147]      6D local rotations of the 23 non-root joints (SMPL order)
  pos [147:219]    optional: the 24 joint positions in the canonical frame (training signal only;
                   decoding uses rotations)
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import NUM_JOINTS
from mjxrestore.motion import rotations as R
from mjxrestore.motion.kinematics import forward_kinematics
from mjxrestore.motion.processing import np_slerp

ROOT = slice(0, 3)
ROOT_ROT = slice(3, 9)
ROT = slice(9, 9 + 6 * (NUM_JOINTS - 1))
POS = slice(ROT.stop, ROT.stop + 3 * NUM_JOINTS)
BASE_DIM = ROT.stop


def feature_dim(use_joint_pos: bool) -> int:
    return POS.stop if use_joint_pos else BASE_DIM


class Frame(NamedTuple):
    """The canonical frame of a window: origin [3] (z = 0) and heading quaternion [4]."""

    origin: jnp.ndarray
    heading: jnp.ndarray


def canonical_frame(root_pos, root_rot, ref) -> Frame:
    """Canonical frame of frame `ref` (traced int ok) of root_pos [W, 3], root_rot [W, 4]."""
    p = jnp.asarray(root_pos)[ref]
    heading = R.heading_quat(jnp.asarray(root_rot)[ref])
    return Frame(p * jnp.array([1.0, 1.0, 0.0], p.dtype), heading)


def encode(root_pos, local_rot, frame: Frame, use_joint_pos: bool = False):
    """Features [W, D] of a window (root_pos [W, 3], local_rot [W, 24, 4]) in `frame`."""
    root_pos, local_rot = jnp.asarray(root_pos), jnp.asarray(local_rot)
    inv = jnp.broadcast_to(R.quat_conj(frame.heading), local_rot[:, 0].shape)
    root = R.quat_rotate(inv, root_pos - frame.origin)
    root_rot = R.quat_mul(inv, local_rot[:, 0])
    W = root_pos.shape[0]
    parts = [root, R.quat_to_6d(root_rot), R.quat_to_6d(local_rot[:, 1:]).reshape(W, -1)]
    if use_joint_pos:
        local_c = local_rot.at[:, 0].set(root_rot)
        pos, _ = forward_kinematics(root, local_c)
        parts.append(pos.reshape(W, -1))
    return jnp.concatenate(parts, axis=-1)


def canonical_joint_positions(feats):
    """The 24 joint positions [..., W, 24, 3] that features [..., W, D] describe, in their own
    canonical frame (forward kinematics of the root and rotation channels; differentiable: the
    in-betweener's joint-position loss, which weighs errors as MPJPE does)."""
    feats = jnp.asarray(feats)
    root_rot = R.sixd_to_quat(feats[..., ROOT_ROT])
    joints = R.sixd_to_quat(feats[..., ROT].reshape(feats.shape[:-1] + (NUM_JOINTS - 1, 6)))
    local = jnp.concatenate([root_rot[..., None, :], joints], axis=-2)
    pos, _ = forward_kinematics(feats[..., ROOT], local)
    return pos


def decode(feats, frame: Frame):
    """(root_pos [W, 3], local_rot [W, 24, 4]) in the world from features [W, D] in `frame`."""
    feats = jnp.asarray(feats)
    W = feats.shape[0]
    h = jnp.broadcast_to(frame.heading, (W, 4))
    root = R.quat_rotate(h, feats[:, ROOT]) + frame.origin
    root_rot = R.quat_mul(h, R.sixd_to_quat(feats[:, ROOT_ROT]))
    joints = R.sixd_to_quat(feats[:, ROT].reshape(W, NUM_JOINTS - 1, 6))
    local = jnp.concatenate([root_rot[:, None], joints], axis=1)
    return root, R.quat_normalize(local)


def interpolation_fill(root_pos, local_rot, known, xp=jnp):
    """The slerp baseline inside a window: every unknown frame filled from the nearest known frames
    on each side (root linearly, joint rotations by slerp), held from the one known side at a
    window end; known frames exactly as given (and every frame when none is known).
    root_pos [W, 3], local_rot [W, 24, 4], known [W] bool. xp: jax.numpy (jit-able, for sampling)
    or numpy (`interpolate_segments` on the host: no compile per clip length)."""
    slerp = np_slerp if xp is np else R.slerp
    root_pos, local_rot, known = xp.asarray(root_pos), xp.asarray(local_rot), xp.asarray(known)
    W = known.shape[0]
    t = xp.arange(W)
    prev = xp.maximum.accumulate(xp.where(known, t, -1))
    nxt = xp.minimum.accumulate(xp.where(known, t, W)[::-1])[::-1]
    p = xp.where(prev >= 0, prev, xp.where(nxt < W, nxt, t))
    n = xp.where(nxt < W, nxt, p)
    a = xp.where(n > p, (t - p) / xp.maximum(n - p, 1), 0.0).astype(root_pos.dtype)
    root = root_pos[p] + a[:, None] * (root_pos[n] - root_pos[p])
    rot = slerp(local_rot[p], local_rot[n], xp.broadcast_to(a[:, None], local_rot.shape[:2]))
    rot = xp.where((n == p)[:, None, None], local_rot[p], rot)  # held frames exactly
    return (xp.where(known[:, None], root_pos, root),
            xp.where(known[:, None, None], local_rot, rot))
