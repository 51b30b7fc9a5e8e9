"""Physical plausibility metrics of a motion: ground penetration GP, floating, foot skate FS and
self-penetration SP, against a flat floor at height `floor` (world z up, metres).

Two body surfaces, one set of formulas:
- "capsules" (the default): the humanoid geometry of `mjxrestore.metrics.body`, capsules built from
  the skeleton. Inputs are one clip's `joint_pos [T, 24, 3]` (optionally `joint_rot [T, 24, 4]`
  global rotations, which orient the feet).
- "smpl_mesh": the skinned mesh of a user's SMPL / SMPL-H model file
  (`mjxrestore.humanoid.smpl_model`), `vertices [T, V, 3]` in our world frame, with the static
  description of its parts from `smpl_surface(model, betas)` (see "SMPL mesh surface" below).
Both take an optional validity mask `[T]` for padded clips and batch over clips with `jax.vmap`.
Outputs are dicts of scalars in millimetres (depths, heights, displacements) or shares in [0, 1];
`surface_name` gives the surface used, and the host-side `clip_physical_metrics` reports it in a
`surface` field.
"""

from __future__ import annotations

import functools
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import (JOINT_INDEX, NUM_JOINTS, PARENTS, SMPL_TO_WORLD,
                                          Skeleton, children)
from mjxrestore.humanoid.smpl_model import SMPLModel, SMPLModelError
from mjxrestore.metrics import body
from mjxrestore.metrics._util import MM, frame_mask, masked_mean
from mjxrestore.metrics.host import to_host
from mjxrestore.motion.kinematics import forward_kinematics

SURFACE_CAPSULES = "capsules"
SURFACE_MESH = "smpl_mesh"


# --- shared formulas (heights of the lowest point, sliding contact points) ---------------------


def _gp_from_heights(h, mask):
    """GP from the lowest point's height above the floor h [T] (m)."""
    w = frame_mask(mask, h.shape[0], h.dtype)
    depth = jnp.maximum(-h, 0.0)
    below = (h < 0.0).astype(h.dtype) * w
    return dict(gp=MM * masked_mean(depth, below), gp_all=MM * masked_mean(depth, w),
                gp_rate=masked_mean(below, w))


def _float_from_heights(h, mask, threshold):
    """Floating from the lowest point's height above the floor h [T] (m)."""
    w = frame_mask(mask, h.shape[0], h.dtype)
    up = (h > threshold).astype(h.dtype) * w
    return {"float": MM * masked_mean(h, up), "float_rate": masked_mean(up, w)}


def _skate_from_points(points, mask, floor, threshold):
    """FS from contact points [T, P, 3]: horizontal step of the points low at both frames."""
    w = frame_mask(mask, points.shape[0], points.dtype)
    contact = (points[..., 2] - floor < threshold).astype(points.dtype)  # [T, P]
    pair = w[1:] * w[:-1]
    both = contact[1:] * contact[:-1] * pair[:, None]  # [T-1, P]
    disp = jnp.linalg.norm(points[1:, :, :2] - points[:-1, :, :2], axis=-1)
    pair_w = jnp.broadcast_to(pair[:, None], both.shape)
    return dict(fs=MM * masked_mean(disp, both), fs_contact=masked_mean(both, pair_w))


# --- capsule proxy ------------------------------------------------------------------------------


def ground_penetration(joint_pos, joint_rot=None, mask=None, floor: float = 0.0):
    """Ground penetration GP of the lowest body point.

    depth_t = max(0, floor - z_low(t)) with z_low the lowest point of the capsule body.
    Returns:
      gp: mean depth over the valid frames where the body is below the floor (mm; 0 if none);
      gp_all: mean depth over all valid frames (mm);
      gp_rate: share of valid frames below the floor.
    """
    return _gp_from_heights(body.lowest_point_height(joint_pos, joint_rot, floor), mask)


def floating(joint_pos, joint_rot=None, mask=None, floor: float = 0.0, threshold: float = 0.03):
    """Floating: height of the lowest body point above the floor where it exceeds `threshold` (m).

    Returns:
      float: mean height z_low over the valid frames with z_low > threshold (mm; 0 if none);
      float_rate: share of valid frames with z_low > threshold.
    Frames of real flight (jumps) count as floating too: the metric cannot tell them apart.
    """
    return _float_from_heights(body.lowest_point_height(joint_pos, joint_rot, floor), mask,
                               threshold)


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
    return _skate_from_points(body.sole_points(joint_pos, joint_rot), mask, floor, threshold)


# --- capsule self-penetration---------------------------------------------------------------------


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


@functools.cache
def self_pairs() -> np.ndarray:
    """`collision_pairs()`, computed on first use: it runs eager JAX ops (about 60 small XLA
    compiles, 2-3 s), which importing this module for anything else (`mjxrestore info` reaches it
    through the config) should not pay. Eager even when first asked for inside a jit trace."""
    with jax.ensure_compile_time_eval():
        return collision_pairs()


def __getattr__(name):  # SELF_PAIRS, as before, without computing it at import
    if name == "SELF_PAIRS":
        return self_pairs()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def penetration_depths(joint_pos, joint_rot=None, pairs=None):
    """Penetration depth max(0, r_i + r_k - dist(axis_i, axis_k)) of each pair, [..., P] metres
    (`pairs` default: `self_pairs()`)."""
    pairs = self_pairs() if pairs is None else pairs
    c = body.capsules(joint_pos, joint_rot)
    i, k = pairs[:, 0], pairs[:, 1]
    dist = segment_distance(c.a[..., i, :], c.b[..., i, :], c.a[..., k, :], c.b[..., k, :])
    return jnp.maximum(jnp.asarray(c.radius[i] + c.radius[k], dist.dtype) - dist, 0.0)


def self_penetration(joint_pos, joint_rot=None, mask=None, pairs=None):
    """Self-penetration SP between non-adjacent capsules (`collision_pairs`).

    Per frame the deepest pair penetration d_t = max_pairs max(0, r_i + r_k - dist_ik).
    Returns:
      sp: mean of d_t over valid frames (mm);
      sp_rate: share of valid frames with any penetration (d_t > 0).
    """
    d = jnp.max(penetration_depths(joint_pos, joint_rot, pairs), axis=-1)  # [T]
    w = frame_mask(mask, d.shape[0], d.dtype)
    return dict(sp=MM * masked_mean(d, w), sp_rate=masked_mean((d > 0).astype(d.dtype), w))


# --- SMPL mesh surface ---------------------------------------------------------------------------
#
# A SMPL mesh is split into 24 parts by its skinning weights (each vertex belongs to the joint with
# the largest weight). Each part gets "inscribed" capsules fit to its own rest-pose vertices: one
# per bone from its joint to each child joint, or, for the leaves (head, hands, toes), one from its
# joint to the centroid of its vertices; the radius is the distance from that axis to the part's
# nearest own vertex, so the capsule lies inside the part's own surface at rest. Every capsule end
# point is a fixed linear combination of the vertices (a row of SMPL's joint regressor, or the
# part's vertex mean), so a posed mesh [T, V, 3] alone carries its capsules. A vertex penetrates
# when it lies inside the capsule of a part at least `min_bones` bones away; its depth is
# r - dist(vertex, axis). This costs O(V K) per frame (K = 28 capsules) and needs no closed mesh,
# where a winding-number test against the other parts' triangles would cost O(V F) and need each
# part's open surface patched shut.

SOLE_BAND = 0.02  # m: sole vertices lie within this height of their foot's lowest rest vertex
REST_MARGIN = 1e-4  # m: vertex-capsule pairs closer than this to touching at rest are not tested


class MeshSurface(NamedTuple):
    """A SMPL mesh as the body surface of the physical metrics, from `smpl_surface`.

    Arrays only (a pytree: jit traces it, vmap can batch surfaces of different betas):
      part: [V] int, the vertex's body part (SMPL joint of its largest skinning weight);
      sole: [S] int, sole vertex indices, left foot first (see `smpl_surface`);
      ends: [K, 2, V] float, capsule end points as vertex weights: ends @ vertices -> [K, 2, 3];
      radius: [K] float, capsule radii (m);
      capsule_part: [K] int, the part each capsule was fit to;
      tested: [V, K] float, 1 where vertex v is checked against capsule k (parts at least
        `min_bones` apart in the kinematic tree, not already inside it at rest).
    """

    part: np.ndarray
    sole: np.ndarray
    ends: np.ndarray
    radius: np.ndarray
    capsule_part: np.ndarray
    tested: np.ndarray


def as_smpl_model(model):
    """An `SMPLModel` from a model object or a model file path (.npz / .pkl)."""
    if isinstance(model, SMPLModel):
        return model
    if isinstance(model, (str, os.PathLike)):
        return SMPLModel.load(model)
    raise ValueError(f"smpl_model: expected a SMPL model file path or an SMPLModel, got "
                     f"{type(model).__name__}")


def point_segment_distance(p, a, b, xp=jnp):
    """Distance from points p to segments a-b ([..., 3] each, broadcast); a = b is a point.
    `xp=np` computes on the host in float64 (the rest-pose fit)."""
    d = b - a
    dd = xp.sum(d * d, axis=-1)
    t = xp.clip(xp.sum((p - a) * d, axis=-1) / xp.maximum(dd, 1e-12), 0.0, 1.0)
    return xp.linalg.norm(p - a - t[..., None] * d, axis=-1)


def smpl_surface(model, betas=None, min_bones: int = 3, sole_band: float = SOLE_BAND,
                 rest_margin: float = REST_MARGIN) -> MeshSurface:
    """The parts, soles and inscribed part capsules of a SMPL model's mesh at `betas`.

    Args:
      model: an `SMPLModel` or a model file path.
      betas: shape coefficients of the clip (None = mean shape); radii and rest exclusions use them.
      min_bones: a vertex is checked against the capsules of parts at least this many bones away
        (as the capsule path's `collision_pairs`: nearer parts meet at bending joints).
      sole_band: the sole of each foot is its foot vertices (summed skinning weight of the ankle
        and toe joints >= 0.5) within `sole_band` m of that foot's lowest vertex in the rest pose
        (feet flat, z up).
      rest_margin: a (vertex, capsule) pair that is inside or within this distance of the capsule
        at rest is not tested (the inscribed proxy overlaps flesh there; the rest pose has SP 0).
    """
    model = as_smpl_model(model)
    X = model.shaped_vertices_model(betas) @ SMPL_TO_WORLD.T  # [V, 3] rest pose, our frame
    Jr, W = model.J_regressor, model.weights
    part = np.argmax(W, axis=1)
    kids = children(PARENTS)
    rows, cap_part = [], []
    for j in range(NUM_JOINTS):
        own = part == j
        if kids[j]:
            rows.extend((Jr[j], Jr[c]) for c in kids[j])
            cap_part.extend([j] * len(kids[j]))
        else:  # leaf: joint -> centroid of its vertices (a sphere at the joint if it has none)
            rows.append((Jr[j], own / own.sum() if own.any() else Jr[j]))
            cap_part.append(j)
    ends = np.array(rows)  # [K, 2, V]
    cap_part = np.array(cap_part)
    A, B = ends[:, 0] @ X, ends[:, 1] @ X  # [K, 3]
    dist = point_segment_distance(X[:, None], A[None], B[None], xp=np)  # [V, K]
    own = part[:, None] == cap_part[None]
    radius = np.min(np.where(own, dist, np.inf), axis=0)
    radius = np.where(np.isfinite(radius), radius, 0.0)
    far = tree_distance()[part][:, cap_part] >= min_bones
    tested = far & (dist >= radius + rest_margin)
    soles = []
    for side in ("L", "R"):
        foot = W[:, JOINT_INDEX[f"{side}_Ankle"]] + W[:, JOINT_INDEX[f"{side}_Foot"]] >= 0.5
        if not foot.any():
            raise SMPLModelError(f"{model.source}: key 'weights': no vertex is skinned mostly to "
                                 f"{side}_Ankle/{side}_Foot, so the model has no {side} foot sole")
        z = X[:, 2]
        soles.append(np.nonzero(foot & (z <= z[foot].min() + sole_band))[0])
    return MeshSurface(part=part.astype(np.int32), sole=np.concatenate(soles).astype(np.int32),
                       ends=ends.astype(np.float32), radius=radius.astype(np.float32),
                       capsule_part=cap_part.astype(np.int32),
                       tested=tested.astype(np.float32))


def _check_vertices(vertices, surface):
    vertices = jnp.asarray(vertices)
    V = surface.part.shape[-1]
    if vertices.ndim < 2 or vertices.shape[-2:] != (V, 3):
        raise ValueError(f"mesh metrics: vertices must be [..., {V}, 3] (the surface's mesh), got "
                         f"{list(vertices.shape)}")
    return vertices


def mesh_lowest_height(vertices, floor: float = 0.0):
    """Height above the floor (m) of the lowest vertex, [...] (one per frame of [..., V, 3])."""
    return jnp.min(jnp.asarray(vertices)[..., 2], axis=-1) - floor


def mesh_ground_penetration(vertices, mask=None, floor: float = 0.0):
    """GP of the mesh [T, V, 3]: `ground_penetration`'s formula with z_low the lowest vertex."""
    return _gp_from_heights(mesh_lowest_height(vertices, floor), mask)


def mesh_floating(vertices, mask=None, floor: float = 0.0, threshold: float = 0.03):
    """Floating of the mesh [T, V, 3]: `floating`'s formula with z_low the lowest vertex."""
    return _float_from_heights(mesh_lowest_height(vertices, floor), mask, threshold)


def mesh_foot_skate(vertices, surface: MeshSurface, mask=None, floor: float = 0.0,
                    threshold: float = 0.03):
    """FS of the mesh [T, V, 3]: `foot_skate`'s formula with the sole vertices (`surface.sole`) as
    the contact points: samples are (sole vertex, adjacent frame pair) with the vertex below
    `threshold` at both frames; fs is their mean horizontal step (mm/frame), fs_contact their
    share of all (sole vertex, valid pair) samples."""
    vertices = _check_vertices(vertices, surface)
    return _skate_from_points(vertices[..., surface.sole, :], mask, floor, threshold)


def _frame_depths(v, surface):
    ends = jnp.einsum("kev,vc->kec", jnp.asarray(surface.ends, v.dtype), v)  # [K, 2, 3]
    dist = point_segment_distance(v[:, None, :], ends[None, :, 0], ends[None, :, 1])  # [V, K]
    pen = jnp.maximum(jnp.asarray(surface.radius, v.dtype) - dist, 0.0)
    return jnp.max(pen * jnp.asarray(surface.tested, v.dtype), axis=-1)


@functools.partial(jax.jit, static_argnames="batch_size")
def _depths_of_frames(flat, surface, batch_size):
    return jax.lax.map(lambda v: _frame_depths(v, surface), flat, batch_size=batch_size)


def mesh_penetration_depths(vertices, surface: MeshSurface, batch_size: int = 16):
    """Depth (m) of each vertex inside the capsules of the body's distant parts, [..., V].

    depth_v = max_k tested_vk * max(0, r_k - dist(v, axis_k)), axes posed from the vertices.
    Frames run `batch_size` at a time (memory [batch, V, K]).
    """
    vertices = _check_vertices(vertices, surface)
    lead, V = vertices.shape[:-2], vertices.shape[-2]
    flat = vertices.reshape((-1, V, 3))
    out = _depths_of_frames(flat, surface, max(1, min(batch_size, flat.shape[0])))
    return out.reshape(lead + (V,))


def mesh_self_penetration(vertices, surface: MeshSurface, mask=None):
    """Self-penetration SP of the mesh [T, V, 3]: vertices inside the inscribed capsules of parts
    at least `min_bones` away (see `smpl_surface`).

    Per frame d_t = max over vertices of `mesh_penetration_depths`.
    Returns:
      sp: mean of d_t over valid frames (mm), as the capsule path's deepest-pair depth;
      sp_rate: share of valid frames with any penetration (d_t > 0);
      sp_share: mean over valid frames of the share of all vertices that penetrate.
    Limits: depth is measured into the inscribed capsule, not the part's true surface, so it
    under-estimates (a vertex inside another part's flesh but outside its capsule counts 0; thin
    or flat parts, e.g. hands, get thin capsules); parts fewer than `min_bones` apart are never
    checked (creases at bent joints are not penetrations here, nor are real ones between them);
    radii are fixed at rest, so pose-dependent bulging is ignored; a vertex pair that already
    overlaps at rest is skipped.
    """
    depth = mesh_penetration_depths(vertices, surface)  # [T, V]
    d = jnp.max(depth, axis=-1)
    w = frame_mask(mask, d.shape[0], d.dtype)
    share = jnp.mean((depth > 0.0).astype(d.dtype), axis=-1)
    return dict(sp=MM * masked_mean(d, w), sp_rate=masked_mean((d > 0).astype(d.dtype), w),
                sp_share=masked_mean(share, w))


def mesh_physical_metrics(vertices, surface: MeshSurface, mask=None, floor: float = 0.0,
                          float_threshold: float = 0.03, contact_threshold: float = 0.03):
    """GP, Float, FS and SP of one clip's SMPL mesh [T, V, 3] (world, z up, metres).

    The keys of `physical_metrics`' capsule path, same formulas and units, plus sp_share; the
    lowest point is the lowest vertex, the contact points the sole vertices, SP as in
    `mesh_self_penetration`. Batch over clips with jax.vmap (surface in_axes None, or stacked).
    """
    vertices = _check_vertices(vertices, surface)
    out = {}
    out.update(mesh_ground_penetration(vertices, mask, floor))
    out.update(mesh_floating(vertices, mask, floor, float_threshold))
    out.update(mesh_foot_skate(vertices, surface, mask, floor, contact_threshold))
    out.update(mesh_self_penetration(vertices, surface, mask))
    return out


# --- one entry point ----------------------------------------------------------------------------


def surface_name(surface: MeshSurface | None = None) -> str:
    """The body surface `physical_metrics` measures: "capsules" (None) or "smpl_mesh"."""
    return SURFACE_CAPSULES if surface is None else SURFACE_MESH


def physical_metrics(joint_pos, joint_rot=None, mask=None, floor: float = 0.0,
                     float_threshold: float = 0.03, contact_threshold: float = 0.03,
                     vertices=None, surface: MeshSurface | None = None):
    """GP, Float, FS and SP of one clip in one dict (see each function for formulas and units).

    The capsule proxy of `joint_pos [T, 24, 3]` (and `joint_rot`) by default; the SMPL mesh when
    `vertices [T, V, 3]` and its `surface` (`smpl_surface`) are given (then `joint_pos` is not
    used and the dict also has sp_share). `surface_name(surface)` names the surface used.
    """
    if vertices is not None or surface is not None:
        if vertices is None or surface is None:
            raise ValueError("physical_metrics: the SMPL mesh path needs both vertices [T, V, 3] "
                             "and their surface (smpl_surface(model, betas))")
        return mesh_physical_metrics(vertices, surface, mask, floor, float_threshold,
                                     contact_threshold)
    out = {}
    out.update(ground_penetration(joint_pos, joint_rot, mask, floor))
    out.update(floating(joint_pos, joint_rot, mask, floor, float_threshold))
    out.update(foot_skate(joint_pos, joint_rot, mask, floor, contact_threshold))
    out.update(self_penetration(joint_pos, joint_rot, mask))
    return out


_capsule_metrics_jit = jax.jit(physical_metrics)
_mesh_metrics_jit = jax.jit(mesh_physical_metrics)


def clip_physical_metrics(clip, smpl_model=None, floor: float = 0.0,
                          float_threshold: float = 0.03, contact_threshold: float = 0.03) -> dict:
    """`physical_metrics` of a Clip as Python floats, plus `surface` ("capsules" | "smpl_mesh").

    Without `smpl_model` the capsule proxy of the clip's forward kinematics; with one (an
    `SMPLModel` or a model file path) the clip's skinned mesh at its own betas (mean shape when it
    has none): `SMPLModel.vertices(clip.local_rot, clip.root_pos, clip.betas)`.
    """
    kw = dict(floor=floor, float_threshold=float_threshold, contact_threshold=contact_threshold)
    if smpl_model is None:
        pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
        out, surface = to_host(_capsule_metrics_jit(pos, rot, **kw)), None
    else:
        model = as_smpl_model(smpl_model)
        betas = None if clip.betas is None else np.asarray(clip.betas)
        surface = smpl_surface(model, betas)
        verts = model.vertices(clip.local_rot, clip.root_pos, betas)
        out = to_host(_mesh_metrics_jit(verts, surface, **kw))
    out["surface"] = surface_name(surface)
    return out
