"""The body-surface proxy that every geometric metric uses: capsules built from joint positions.

The humanoid's geometry is approximated from the skeleton alone (no MJCF needed): every bone from a
joint to each of its children is a capsule with the radius of the body that starts at that joint
(`skeleton.RADII`); the head and hands, which have no child joint, extend along their parent bone by
`LEAF_LENGTH`; the toes are spheres of the toe radius at the toe joint. A foot (ankle body) is a box
in the humanoid; here it is the capsule of radius `FOOT_RADIUS` that rests on the box's sole points:
the heel point `SOLE_BELOW_ANKLE` below the ankle joint and the toe point `TOE_SOLE_DEPTH` below the
L/R_Foot joint ("below" along the joint's own down axis when rotations are given, else world -z).

So "the lowest body point", "self-penetration" and "body-surface points" in `mjxrestore.metrics` all
mean this capsule proxy, not a SMPL mesh.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import (JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS, RADII,
                                          REST_OFFSETS, SOLE_BELOW_ANKLE, children)
from mjxrestore.motion import rotations as R

# Length (m) by which the leaf bodies extend beyond their joint, along the parent -> joint bone.
LEAF_LENGTH: dict[str, float] = {"Head": 0.10, "L_Hand": 0.06, "R_Hand": 0.06,
                                 "L_Foot": 0.0, "R_Foot": 0.0}
FOOT_RADIUS = 0.5 * SOLE_BELOW_ANKLE
# Depth of the sole below each toe joint: the toe box's bottom is level with the sole at rest.
TOE_SOLE_DEPTH = float(SOLE_BELOW_ANKLE + REST_OFFSETS[JOINT_INDEX["L_Foot"], 2])

_ANKLES = (JOINT_INDEX["L_Ankle"], JOINT_INDEX["R_Ankle"])
_TOES = (JOINT_INDEX["L_Foot"], JOINT_INDEX["R_Foot"])
# Sole points, in this order: the one map from foot contact points to joints.
SOLE_POINTS: tuple[str, ...] = ("L_heel", "L_toe", "R_heel", "R_toe")
SOLE_JOINTS = np.array([_ANKLES[0], _TOES[0], _ANKLES[1], _TOES[1]])  # the joint of each point
_SOLE_DEPTH = np.array([SOLE_BELOW_ANKLE, TOE_SOLE_DEPTH, SOLE_BELOW_ANKLE, TOE_SOLE_DEPTH])


def _capsule_table():
    """Static description of every capsule: (body joint, start joint, end kind, end index, radius).

    end kind 0: end at joint `end`; 1: leaf extension of length LEAF_LENGTH; 2: foot sole capsule.
    """
    kids = children(PARENTS)
    rows = []
    for j in range(NUM_JOINTS):
        name = JOINT_NAMES[j]
        if j in _ANKLES:
            toe = kids[j][0]
            rows.append((j, j, 2, toe, FOOT_RADIUS))
        elif kids[j]:
            rows.extend((j, j, 0, c, float(RADII[j])) for c in kids[j])
        else:
            rows.append((j, j, 1, j, float(RADII[j])))
            assert name in LEAF_LENGTH, name
    return rows


_TABLE = _capsule_table()
CAPSULE_BODY = np.array([r[0] for r in _TABLE])  # [K] SMPL joint (body) that owns each capsule
CAPSULE_RADIUS = np.array([r[4] for r in _TABLE])  # [K] metres
NUM_CAPSULES = len(_TABLE)
_START = np.array([r[1] for r in _TABLE])
_KIND = np.array([r[2] for r in _TABLE])
_END = np.array([r[3] for r in _TABLE])
_LEAF_LEN = np.array([LEAF_LENGTH.get(JOINT_NAMES[r[0]], 0.0) for r in _TABLE])


class Capsules(NamedTuple):
    """Capsule proxy of the body. a, b: [..., K, 3] segment end points (world, metres);
    radius: [K] metres; body: [K] SMPL joint owning each capsule (numpy, static)."""

    a: jnp.ndarray
    b: jnp.ndarray
    radius: np.ndarray
    body: np.ndarray


def _down(joint_rot, joints, shape):
    """World down axis of the given joints' frames [..., n, 3] (world -z without rotations)."""
    down = jnp.array([0.0, 0.0, -1.0])
    if joint_rot is None:
        return jnp.broadcast_to(down, shape)
    return R.quat_rotate(jnp.asarray(joint_rot)[..., joints, :], jnp.broadcast_to(down, shape))


def sole_points(joint_pos, joint_rot=None):
    """Foot contact points [..., 4, 3] in `SOLE_POINTS` order (heel and toe sole of each foot).

    Args:
      joint_pos: [..., 24, 3] world joint positions.
      joint_rot: optional [..., 24, 4] global joint rotations; without them "below" is world -z.
    """
    joint_pos = jnp.asarray(joint_pos)
    base = joint_pos[..., SOLE_JOINTS, :]
    down = _down(joint_rot, SOLE_JOINTS, base.shape)
    return base + jnp.asarray(_SOLE_DEPTH, base.dtype)[:, None] * down


def capsules(joint_pos, joint_rot=None) -> Capsules:
    """The body's capsules from joint positions [..., 24, 3] (optional rotations [..., 24, 4])."""
    joint_pos = jnp.asarray(joint_pos)
    a = joint_pos[..., _START, :]
    end_joint = joint_pos[..., _END, :]
    parent = joint_pos[..., np.maximum(np.asarray(PARENTS)[_START], 0), :]
    bone = a - parent
    # A zero-length bone (the pelvis' own) has no direction; the double where keeps the norm's
    # gradient finite there, so the capsules can be differentiated (the keypoint/mask fits).
    n2 = jnp.sum(bone ** 2, axis=-1, keepdims=True)
    long = n2 > 1e-18
    bone_dir = jnp.where(long, bone / jnp.sqrt(jnp.where(long, n2, 1.0)), 0.0)
    leaf_end = a + jnp.asarray(_LEAF_LEN, a.dtype)[:, None] * bone_dir
    b = jnp.where((_KIND == 1)[:, None], leaf_end, end_joint)
    # Feet: capsule axis raised by the radius above the heel and toe sole points.
    soles = sole_points(joint_pos, joint_rot)  # [..., 4, 3]
    up = -_down(joint_rot, SOLE_JOINTS, soles.shape)
    raised = soles + FOOT_RADIUS * up  # [..., 4, 3]: heel/toe axis points of both feet
    for side, ankle in enumerate(_ANKLES):
        k = int(np.nonzero((_KIND == 2) & (CAPSULE_BODY == ankle))[0][0])
        a = a.at[..., k, :].set(raised[..., 2 * side, :])
        b = b.at[..., k, :].set(raised[..., 2 * side + 1, :])
    return Capsules(a=a, b=b, radius=CAPSULE_RADIUS, body=CAPSULE_BODY)


def lowest_point_height(joint_pos, joint_rot=None, floor: float = 0.0):
    """Height above the floor (m) of the lowest point of the capsule body, [...] (one per frame).

    A capsule's lowest point is min(a_z, b_z) - r exactly, so this is exact for the proxy.
    """
    c = capsules(joint_pos, joint_rot)
    low = jnp.minimum(c.a[..., 2], c.b[..., 2]) - jnp.asarray(c.radius, c.a.dtype)
    return jnp.min(low, axis=-1) - floor


def _perpendicular_frame(u):
    """Two unit vectors orthogonal to the unit axes u [..., 3] (any fixed choice)."""
    helper = jnp.where(jnp.abs(u[..., 2:3]) < 0.9, jnp.array([0.0, 0.0, 1.0]),
                       jnp.array([1.0, 0.0, 0.0]))
    e1 = jnp.cross(u, helper)
    e1 = e1 / jnp.maximum(jnp.linalg.norm(e1, axis=-1, keepdims=True), 1e-9)
    return e1, jnp.cross(u, e1)


def surface_points(joint_pos, joint_rot=None, n_along: int = 4, n_around: int = 6):
    """Points on the capsule body's surface [..., K * (n_along * n_around + 2), 3].

    Rings of `n_around` points at `n_along` stations along each capsule axis, plus the two end-cap
    poles. The points are a deterministic function of the pose, so the same index is the same body
    location in two poses (usable as a vertex set for PVE) and all of them project inside the
    body's silhouette (usable for the mask share MPS).
    """
    c = capsules(joint_pos, joint_rot)
    axis = c.b - c.a
    length = jnp.linalg.norm(axis, axis=-1, keepdims=True)
    # Zero-length capsules (spheres): any axis will do.
    u = jnp.where(length > 1e-9, axis / jnp.maximum(length, 1e-9), jnp.array([0.0, 0.0, 1.0]))
    e1, e2 = _perpendicular_frame(u)
    r = jnp.asarray(c.radius, c.a.dtype)[:, None]
    s = (jnp.arange(n_along) + 0.5) / n_along  # stations [S]
    phi = 2.0 * jnp.pi * jnp.arange(n_around) / n_around  # [A]
    centre = c.a[..., :, None, :] + s[:, None] * axis[..., :, None, :]  # [..., K, S, 3]
    ring = (jnp.cos(phi)[:, None] * e1[..., :, None, :]
            + jnp.sin(phi)[:, None] * e2[..., :, None, :])  # [..., K, A, 3]
    pts = centre[..., :, :, None, :] + r[:, :, None, None] * ring[..., :, None, :, :]
    lead = pts.shape[:-4]
    pts = pts.reshape(lead + (NUM_CAPSULES, n_along * n_around, 3))
    poles = jnp.stack([c.a - r * u, c.b + r * u], axis=-2)  # [..., K, 2, 3]
    pts = jnp.concatenate([pts, poles], axis=-2)
    return pts.reshape(lead + (-1, 3))
