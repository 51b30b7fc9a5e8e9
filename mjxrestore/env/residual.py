"""Residual forces: the extra action dimensions that push the humanoid from outside (adaptation).

Implicit residual force: a wrench (force, torque) on the pelvis, expressed in the heading frame.
Explicit residual forces: a force on each of the 24 bodies, also in the heading frame. Both are
clipped to [-1, 1] and scaled, then written to MuJoCo's `xfrc_applied` (world frame, at each body's
centre of mass). With residual forces off the action space has no such dimensions and `xfrc_applied`
stays zero, so the dynamics are exactly the plain humanoid's.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxrestore.humanoid.skeleton import NUM_JOINTS
from mjxrestore.motion import rotations as R

ROOT_WRENCH_DIM = 6
BODY_FORCE_DIM = 3 * NUM_JOINTS


def residual_dim(enabled: bool, body_forces: bool) -> int:
    if not enabled:
        return 0
    return ROOT_WRENCH_DIM + (BODY_FORCE_DIM if body_forces else 0)


def residual_xfrc(residual_action, root_rot, body_ids, nbody: int, hp, body_forces: bool):
    """`xfrc_applied` [nbody, 6] for one env from the residual action part.

    Args:
      residual_action: [6] or [6 + 72] actions (clipped here).
      root_rot: [4] pelvis orientation (its heading defines the frame of the actions).
      body_ids: [24] MuJoCo body ids of the SMPL joints.
      hp: holds root_force_scale, root_torque_scale, body_force_scale.
    """
    a = jnp.clip(residual_action, -1.0, 1.0)
    h = R.heading_quat(root_rot)
    force = R.quat_rotate(h, a[0:3] * hp.root_force_scale)
    torque = R.quat_rotate(h, a[3:6] * hp.root_torque_scale)
    xfrc = jnp.zeros((nbody, 6), dtype=residual_action.dtype)
    xfrc = xfrc.at[body_ids[0]].set(jnp.concatenate([force, torque]))
    if body_forces:
        f = a[6:].reshape(NUM_JOINTS, 3) * hp.body_force_scale
        f = R.quat_rotate(jnp.broadcast_to(h, (NUM_JOINTS, 4)), f)
        xfrc = xfrc.at[body_ids, 0:3].add(f)
    return xfrc
