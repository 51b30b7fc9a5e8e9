"""Physical plausibility metrics of a motion, from its joint positions and the capsule body proxy.

All of them measure the humanoid geometry of `mjxrestore.metrics.body` (capsules built from the
skeleton), not a SMPL mesh, against a flat floor at height `floor` (world z up, metres). Inputs are
one clip, `joint_pos [T, 24, 3]` (optionally `joint_rot [T, 24, 4]` global rotations, which orient
the feet) and an optional validity mask `[T]` for padded clips; `jax.vmap` batches them over clips.
Outputs are dicts of scalars in millimetres (depths, heights, displacements) or shares in [0, 1].
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import PARENTS, Skeleton
from mjxrestore.metrics import body
from mjxrestore.metrics._util import MM, frame_mask, masked_mean


def ground_penetration(joint_pos, joint_rot=None, mask=None, floor: float = 0.0):
    """Ground penetration GP of the lowest body point.

    depth_t = max(0, floor - z_low(t)) with z_low the lowest point of the capsule body.
    Returns:
      gp: mean depth over the valid frames where the body is below the floor (mm; 0 if none);
      gp_all: mean depth over all valid frames (mm);
      gp_rate: share of valid frames below the floor.
    """
    h = body.lowest_point_height(joint_pos, joint_rot, floor)
    w = frame_mask(mask, h.shape[0], h.dtype)
    depth = jnp.maximum(-h, 0.0)
    below = (h < 0.0).astype(h.dtype) * w
    return dict(gp=MM * masked_mean(depth, below), gp_all=MM * masked_mean(depth, w),
                gp_rate=masked_mean(below, w))


def floating(joint_pos, joint_rot=None, mask=None, floor: float = 0.0, threshold: float = 0.03):
    """Floating: height of the lowest body point above the floor where it exceeds `threshold` (m).

    Returns:
      float: mean height z_low over the valid frames with z_low > threshold (mm; 0 if none);
      float_rate: share of valid frames with z_low > threshold.
    Frames of real flight (jumps) count as floating too: the metric cannot tell them apart.
    """
    h = body.lowest_point_height(joint_pos, joint_rot, floor)
    w = frame_mask(mask, h.shape[0], h.dtype)
    up = (h > threshold).astype(h.dtype) * w
    return {"float": MM * masked_mean(h, up), "float_rate": masked_mean(up, w)}


def foot_skate(joint_pos, joint_rot=None, mask=None, floor: float = 0.0,
               threshold: float = 0.03):
    """Foot skating FS: horizontal sliding of sole points that touch the ground.

    Each of the four sole points (`body.SOLE_POINTS`: heel and toe of both feet) is in contact at
    frame t when its height is below `threshold` (m). For every pair of adjacent valid frames in
    which a point is in contact at both, its horizontal displacement |xy(t+1) - xy(t)| is a sample.
    Returns:
      fs: mean displacement over those samples (mm/frame; 0 if no contact);
      fs_contact: share of (point, frame-pair) samples in contact.
    """
    soles = body.sole_points(joint_pos, joint_rot)  # [T, 4, 3]
    w = frame_mask(mask, soles.shape[0], soles.dtype)
    contact = (soles[..., 2] - floor < threshold).astype(soles.dtype)  # [T, 4]
    both = contact[1:] * contact[:-1] * (w[1:] * w[:-1])[:, None]  # [T-1, 4]
    disp = jnp.linalg.norm(soles[1:, :, :2] - soles[:-1, :, :2], axis=-1)
    pair_w = jnp.broadcast_to((w[1:] * w[:-1])[:, None], both.shape)
    return dict(fs=MM * masked_mean(disp, both), fs_contact=masked_mean(both, pair_w))


# --- self-penetration -------------------------------------------------------------------------


def segment_distance(p1, q1, p2, q2):
    """Shortest distance between segments p1-q1 and p2-q2 ([..., 3] each), degenerate ones included.

    Closest points by clamping the line-line solution to the segments (Ericson, Real-Time
    Collision Detection, 5.1.9).
    """
    eps = 1e-12
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = jnp.sum(d1 * d1, -1)
    e = jnp.sum(d2 * d2, -1)
    f = jnp.sum(d2 * r, -1)
    c = jnp.sum(d1 * r, -1)
    b = jnp.sum(d1 * d2, -1)
    a_ok, e_ok = a > eps, e > eps
    a_s, e_s = jnp.where(a_ok, a, 1.0), jnp.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s_gen = jnp.where(denom > eps, jnp.clip((b * f - c * e) / jnp.where(denom > eps, denom, 1.0),
                                            0.0, 1.0), 0.0)
    t_gen = (b * s_gen + f) / e_s
    s_gen = jnp.where(t_gen < 0.0, jnp.clip(-c / a_s, 0.0, 1.0),
                      jnp.where(t_gen > 1.0, jnp.clip((b - c) / a_s, 0.0, 1.0), s_gen))
    t_gen = jnp.clip(t_gen, 0.0, 1.0)
    s = jnp.where(a_ok, jnp.where(e_ok, s_gen, jnp.clip(-c / a_s, 0.0, 1.0)), 0.0)
    t = jnp.where(e_ok, jnp.where(a_ok, t_gen, jnp.clip(f / e_s, 0.0, 1.0)), 0.0)
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    return jnp.linalg.norm(c1 - c2, axis=-1)


def tree_distance(parents=PARENTS) -> np.ndarray:
    """Number of bones [J, J] on the kinematic-tree path between every two joints."""
    n = len(parents)
    dist = np.full((n, n), n, dtype=np.int64)
    for j in range(n):
        dist[j, j] = 0
    for j in range(1, n):  # parents precede children in SMPL order
        p = parents[j]
        for i in range(j):
            dist[j, i] = dist[i, j] = dist[p, i] + 1
    return dist


def _rest_overlapping(pairs):
    rest = Skeleton().rest_positions()
    c = body.capsules(rest)
    d = np.asarray(segment_distance(c.a[pairs[:, 0]], c.b[pairs[:, 0]],
                                    c.a[pairs[:, 1]], c.b[pairs[:, 1]]))
    return d < body.CAPSULE_RADIUS[pairs[:, 0]] + body.CAPSULE_RADIUS[pairs[:, 1]]


def collision_pairs(min_bones: int = 3) -> np.ndarray:
    """Capsule index pairs [P, 2] checked for self-penetration: capsules of bodies at least
    `min_bones` bones apart in the kinematic tree ("non-adjacent"), minus pairs that already
    overlap in the rest pose (those are one rigid block of the proxy, e.g. pelvis and chest)."""
    dist = tree_distance()
    b = body.CAPSULE_BODY
    n = body.NUM_CAPSULES
    pairs = np.array([(i, k) for i in range(n) for k in range(i + 1, n)
                      if dist[b[i], b[k]] >= min_bones], dtype=np.int64)
    return pairs[~_rest_overlapping(pairs)]


SELF_PAIRS = collision_pairs()


def penetration_depths(joint_pos, joint_rot=None, pairs=SELF_PAIRS):
    """Penetration depth max(0, r_i + r_k - dist(axis_i, axis_k)) of each pair, [..., P] metres."""
    c = body.capsules(joint_pos, joint_rot)
    i, k = pairs[:, 0], pairs[:, 1]
    dist = segment_distance(c.a[..., i, :], c.b[..., i, :], c.a[..., k, :], c.b[..., k, :])
    return jnp.maximum(jnp.asarray(c.radius[i] + c.radius[k], dist.dtype) - dist, 0.0)


def self_penetration(joint_pos, joint_rot=None, mask=None, pairs=SELF_PAIRS):
    """Self-penetration SP between non-adjacent capsules (`collision_pairs`).

    Per frame the deepest pair penetration d_t = max_pairs max(0, r_i + r_k - dist_ik).
    Returns:
      sp: mean of d_t over valid frames (mm);
      sp_rate: share of valid frames with any penetration (d_t > 0).
    """
    d = jnp.max(penetration_depths(joint_pos, joint_rot, pairs), axis=-1)  # [T]
    w = frame_mask(mask, d.shape[0], d.dtype)
    return dict(sp=MM * masked_mean(d, w), sp_rate=masked_mean((d > 0).astype(d.dtype), w))


def physical_metrics(joint_pos, joint_rot=None, mask=None, floor: float = 0.0,
                     float_threshold: float = 0.03, contact_threshold: float = 0.03):
    """GP, Float, FS and SP of one clip in one dict (see each function for formulas and units)."""
    out = {}
    out.update(ground_penetration(joint_pos, joint_rot, mask, floor))
    out.update(floating(joint_pos, joint_rot, mask, floor, float_threshold))
    out.update(foot_skate(joint_pos, joint_rot, mask, floor, contact_threshold))
    out.update(self_penetration(joint_pos, joint_rot, mask))
    return out
