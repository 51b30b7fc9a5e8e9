"""Reward terms of the imitation env: a dict of named one-line terms, each logged.

`hp` is the pytree of numeric hyperparameters (see `env.imitation.RewardHP`), so weights can be swept
in one vmapped program. Shapes are for one env: bodies [24, 3]; vmap over envs outside.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxrestore.env.observation import BodyState
from mjxrestore.metrics import body
from mjxrestore.motion import rotations as R

# m: a sole point counts as on the floor with weight 1 at the floor and 0 from this height up
# (linear in between), so the slip penalty fades out as a foot lifts.
SOLE_CONTACT_BAND = 0.02


def rela(pos, root_pos):
    """Positions relative to the pelvis's height: p - (0, 0, root_z) (the paper's rela()).

    Horizontal position and orientation stay global; only the gravity-axis component of the root
    is removed, which makes the reward blind to a vertical offset of the whole reference.
    """
    return pos - jnp.stack([jnp.zeros_like(root_pos[..., 2]), jnp.zeros_like(root_pos[..., 2]),
                            root_pos[..., 2]], axis=-1)[..., None, :]


def tracking_errors(sim: BodyState, ref: BodyState, relative: bool) -> dict:
    """Mean squared body errors: position (m^2), rotation angle (rad^2), velocities."""
    if relative:
        sp, rp = rela(sim.pos, sim.pos[..., 0, :]), rela(ref.pos, ref.pos[..., 0, :])
    else:
        sp, rp = sim.pos, ref.pos
    return {
        "pos": jnp.mean(jnp.sum((sp - rp) ** 2, axis=-1), axis=-1),
        "rot": jnp.mean(R.quat_angle_between(sim.rot, ref.rot) ** 2, axis=-1),
        "linvel": jnp.mean(jnp.sum((sim.lin - ref.lin) ** 2, axis=-1), axis=-1),
        "angvel": jnp.mean(jnp.sum((sim.ang - ref.ang) ** 2, axis=-1), axis=-1),
    }


def foot_contact(sim: BodyState) -> dict:
    """How the feet meet the floor (z = 0), from the sole points of the metrics' body proxy
    (`metrics.body.sole_points`: heel and toe of each foot, the points foot skate FS and ground
    penetration GP are measured at), so that what training penalises is what the metrics report.

    Returns:
      slip: sum over sole points of w(z) |v_xy| (m/s), w(z) = clip(1 - z / SOLE_CONTACT_BAND,
        0, 1): horizontal speed of the points on (or nearly on) the floor;
      depth: sum over sole points of max(0, -z) (m): how far they are below the floor.
    """
    pts = body.sole_points(sim.pos, sim.rot)  # [4, 3]
    joints = jnp.asarray(body.SOLE_JOINTS)
    vel = sim.lin[..., joints, :] + jnp.cross(sim.ang[..., joints, :], pts - sim.pos[..., joints, :])
    z = pts[..., 2]
    w = jnp.clip(1.0 - z / SOLE_CONTACT_BAND, 0.0, 1.0)
    return {"slip": jnp.sum(w * jnp.linalg.norm(vel[..., :2], axis=-1), axis=-1),
            "depth": jnp.sum(jnp.maximum(-z, 0.0), axis=-1)}


def reward_terms(hp, errors: dict, power, residual_action, action, prev_action,
                 feet: dict | None = None) -> dict:
    """Named reward terms, already multiplied by their weights; their sum is the env reward.

    Args:
      hp: RewardHP (weights/coefficients, arrays).
      errors: from `tracking_errors`.
      power: Σ|τ q̇| of the actuators, W (mean over the substeps).
      residual_action: the residual-force part of the action (zeros when off), any shape.
      action, prev_action: the PD-target part of this and the previous action.
      feet: from `foot_contact` (None: no foot terms' input, they are 0).
    """
    feet = feet or {"slip": jnp.zeros(()), "depth": jnp.zeros(())}
    r_pos = hp.w_pos * jnp.exp(-hp.k_pos * errors["pos"])
    r_rot = hp.w_rot * jnp.exp(-hp.k_rot * errors["rot"])
    r_lin = hp.w_linvel * jnp.exp(-hp.k_linvel * errors["linvel"])
    r_ang = hp.w_angvel * jnp.exp(-hp.k_angvel * errors["angvel"])
    return {
        "pos": hp.w_task * r_pos,
        "rot": hp.w_task * r_rot,
        "linvel": hp.w_task * r_lin,
        "angvel": hp.w_task * r_ang,
        "energy": -hp.w_energy * hp.energy_coef * power,
        "residual": -hp.w_energy * hp.residual_coef * jnp.sum(residual_action ** 2),
        "action_rate": -hp.w_energy * hp.action_rate_coef * jnp.sum((action - prev_action) ** 2),
        "foot_slip": -hp.w_energy * hp.slip_coef * feet["slip"],
        "foot_depth": -hp.w_energy * hp.depth_coef * feet["depth"],
    }
