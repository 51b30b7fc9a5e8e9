"""Camera-frame pose errors: MPJPE, PA-MPJPE, PVE and acceleration error (all in millimetres).

Inputs are one clip, `[T, N, 3]` point sets in metres (joints, or any vertex set such as
`body.surface_points`) and an optional validity mask `[T]`; `jax.vmap` batches over clips. As in the
camera-frame protocol of WHAM and GVHMR, errors are root-relative by default: each frame's point set
is translated so that point `root` (the pelvis, 0) is at the origin; `root=None` compares raw
positions (MPJPE_g, the global error).
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxrestore.metrics._util import MM, apply_similarity, frame_mask, masked_mean, umeyama


def _relative(x, root):
    x = jnp.asarray(x)
    return x if root is None else x - x[..., root:root + 1, :]


def per_frame_error(pred, target, root=0):
    """Mean point distance of each frame [T] (metres)."""
    pred, target = _relative(pred, root), _relative(target, root)
    return jnp.mean(jnp.linalg.norm(pred - target, axis=-1), axis=-1)


def mpjpe(pred, target, mask=None, root=0):
    """MPJPE = mean_t mean_j |p_tj - g_tj| (mm), after root alignment unless `root=None`."""
    e = per_frame_error(pred, target, root)
    return MM * masked_mean(e, frame_mask(mask, e.shape[0], e.dtype))


def procrustes_align(pred, target):
    """Each frame of pred [T, N, 3] mapped onto target by its best similarity transform
    (rotation, uniform scale and translation; Umeyama), [T, N, 3]."""
    s, rot, t = umeyama(pred, target, scale=True)
    return apply_similarity(s, rot, t, pred)


def pa_mpjpe(pred, target, mask=None):
    """PA-MPJPE (mm): MPJPE after per-frame Procrustes alignment with scale."""
    aligned = procrustes_align(jnp.asarray(pred), jnp.asarray(target))
    return mpjpe(aligned, target, mask, root=None)


def pve(pred_verts, target_verts, mask=None, pred_root=None, target_root=None):
    """Per-vertex error PVE (mm) = mean_t mean_v |p_tv - g_tv| on any corresponding vertex sets
    [T, V, 3]; `pred_root`/`target_root` [T, 3] (e.g. pelvis joints) are subtracted when given."""
    p, g = jnp.asarray(pred_verts), jnp.asarray(target_verts)
    if pred_root is not None:
        p = p - jnp.asarray(pred_root)[..., None, :]
    if target_root is not None:
        g = g - jnp.asarray(target_root)[..., None, :]
    return mpjpe(p, g, mask, root=None)


def accel(x):
    """Second differences x[t+1] - 2 x[t] + x[t-1] over the time axis, [T-2, ...] (per frame^2)."""
    x = jnp.asarray(x)
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


def accel_error(pred, target, mask=None, root=0):
    """Acceleration error (mm/frame^2) = mean over interior frames t and points j of
    |accel(p)_tj - accel(g)_tj|; a frame counts when t-1, t and t+1 are all valid."""
    pred, target = _relative(pred, root), _relative(target, root)
    e = jnp.mean(jnp.linalg.norm(accel(pred) - accel(target), axis=-1), axis=-1)  # [T-2]
    w = frame_mask(mask, pred.shape[0], e.dtype)
    return MM * masked_mean(e, w[2:] * w[1:-1] * w[:-2])


def camera_metrics(pred_joints, target_joints, mask=None, pred_verts=None, target_verts=None):
    """MPJPE, PA-MPJPE, acceleration error (and PVE when vertex sets are given), one dict (mm)."""
    out = dict(mpjpe=mpjpe(pred_joints, target_joints, mask),
               pa_mpjpe=pa_mpjpe(pred_joints, target_joints, mask),
               accel=accel_error(pred_joints, target_joints, mask))
    if pred_verts is not None and target_verts is not None:
        out["pve"] = pve(pred_verts, target_verts, mask, jnp.asarray(pred_joints)[:, 0],
                         jnp.asarray(target_joints)[:, 0])
    return out
