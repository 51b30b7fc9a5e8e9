"""Observations of the imitation env, all in the humanoid's heading frame.

The heading frame sits at the pelvis's ground projection, rotated about z by the pelvis's yaw, so
observations do not change when the whole scene (humanoid and reference) is turned about the vertical
or moved horizontally.

Blocks (24 bodies, SMPL order; sizes for one env):
  self  [358]: root height 1 | body positions relative to the pelvis 23x3 = 69 | body rotations 6D
               24x6 = 144 | body linear velocities 24x3 = 72 | body angular velocities 24x3 = 72
  goal  [576 per future frame]: reference minus humanoid body positions 72 | rotation differences
               ref * sim^-1 as 6D 144 | velocity differences 72 + 72 | reference body positions
               relative to the humanoid's pelvis 72 | reference body rotations 6D 144
  amp   [AMP_DIM = 1 + 6 + 3 + 3 + 69 + 69 + 5x3 = 166]: root height, root tilt 6D, root linear
               and angular velocity, hinge angles, hinge rates, key bodies (head, wrists, ankles)
               relative to the pelvis; the same function of (qpos, qvel) for reference frames.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjxrestore.humanoid.skeleton import JOINT_INDEX, NUM_JOINTS
from mjxrestore.motion import rotations as R
from mjxrestore.motion.kinematics import body_velocities

SELF_DIM = 1 + 3 * (NUM_JOINTS - 1) + 6 * NUM_JOINTS + 3 * NUM_JOINTS + 3 * NUM_JOINTS
GOAL_DIM_PER_FRAME = NUM_JOINTS * (3 + 6 + 3 + 3 + 3 + 6)
KEY_BODIES = tuple(JOINT_INDEX[n] for n in ("Head", "L_Wrist", "R_Wrist", "L_Ankle", "R_Ankle"))
AMP_DIM = 1 + 6 + 3 + 3 + 69 + 69 + 3 * len(KEY_BODIES)


class BodyState(NamedTuple):
    """World-frame state of the 24 bodies: pos [.., 24, 3], rot [.., 24, 4], lin/ang [.., 24, 3]."""

    pos: jax.Array
    rot: jax.Array
    lin: jax.Array
    ang: jax.Array


def body_state(qpos, qvel) -> BodyState:
    """Body states of the humanoid from its generalised coordinates (exact, MuJoCo-consistent)."""
    return BodyState(*body_velocities(qpos, qvel))


def obs_size(future_frames: int) -> int:
    return SELF_DIM + GOAL_DIM_PER_FRAME * future_frames


def _heading_inv(root_rot):
    return R.heading_quat_inv(root_rot)


def _rotate(q, v):
    """Rotate vectors v [..., N, 3] by one quaternion per leading index q [..., 4]."""
    return R.quat_rotate(jnp.broadcast_to(q[..., None, :], v.shape[:-1] + (4,)), v)


def _mul(q, r):
    return R.quat_mul(jnp.broadcast_to(q[..., None, :], r.shape), r)


def self_observation(sim: BodyState) -> jax.Array:
    """[.., SELF_DIM] humanoid state in its heading frame."""
    h = _heading_inv(sim.rot[..., 0, :])
    root = sim.pos[..., 0, :]
    rel = _rotate(h, sim.pos[..., 1:, :] - root[..., None, :])
    rot = R.quat_to_6d(_mul(h, sim.rot))
    lin = _rotate(h, sim.lin)
    ang = _rotate(h, sim.ang)
    lead = sim.pos.shape[:-2]
    return jnp.concatenate([root[..., 2:3], rel.reshape(lead + (-1,)), rot.reshape(lead + (-1,)),
                            lin.reshape(lead + (-1,)), ang.reshape(lead + (-1,))], axis=-1)


def goal_observation(sim: BodyState, ref: BodyState) -> jax.Array:
    """[.., GOAL_DIM_PER_FRAME] differences to one reference frame, and the frame itself, in the
    humanoid's heading frame."""
    h = _heading_inv(sim.rot[..., 0, :])
    h_inv = R.quat_conj(h)
    root = sim.pos[..., 0, :]
    d_pos = _rotate(h, ref.pos - sim.pos)
    d_rot = R.quat_mul(_mul(h, R.quat_mul(ref.rot, R.quat_conj(sim.rot))),
                       jnp.broadcast_to(h_inv[..., None, :], ref.rot.shape))
    d_lin = _rotate(h, ref.lin - sim.lin)
    d_ang = _rotate(h, ref.ang - sim.ang)
    ref_pos = _rotate(h, ref.pos - root[..., None, :])
    ref_rot = _mul(h, ref.rot)
    lead = sim.pos.shape[:-2]
    parts = [d_pos, R.quat_to_6d(d_rot), d_lin, d_ang, ref_pos, R.quat_to_6d(ref_rot)]
    return jnp.concatenate([p.reshape(lead + (-1,)) for p in parts], axis=-1)


def observation(sim: BodyState, refs: BodyState) -> jax.Array:
    """Self block then one goal block per future frame; `refs` has a frame axis before the body
    axis: pos [.., K, 24, 3]."""
    K = refs.pos.shape[-3]
    goals = [goal_observation(sim, BodyState(*(x[..., k, :, :] for x in refs))) for k in range(K)]
    return jnp.concatenate([self_observation(sim)] + goals, axis=-1)


def amp_features(qpos, qvel, bodies: BodyState | None = None) -> jax.Array:
    """[.., AMP_DIM] features of one humanoid state for the AMP discriminator. `bodies`: the
    state's body_state when the caller has it already (the env step), so its forward kinematics
    is not traced and compiled a second time."""
    pos, rot = (bodies.pos, bodies.rot) if bodies is not None else body_velocities(qpos, qvel)[:2]
    root_rot = rot[..., 0, :]
    h = _heading_inv(root_rot)
    tilt = R.quat_to_6d(R.quat_mul(h, root_rot))
    lin = R.quat_rotate(h, qvel[..., 0:3])
    ang = R.quat_rotate(h, R.quat_rotate(root_rot, qvel[..., 3:6]))
    keys = _rotate(h, pos[..., KEY_BODIES, :] - pos[..., :1, :])
    lead = qpos.shape[:-1]
    return jnp.concatenate([qpos[..., 2:3], tilt, lin, ang, qpos[..., 7:], qvel[..., 6:],
                            keys.reshape(lead + (-1,))], axis=-1)
