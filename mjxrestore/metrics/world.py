"""World-frame errors as GVHMR and WHAM evaluate them: WA-MPJPE100, W-MPJPE100 and RTE.

The sequence is cut into consecutive segments of `segment` frames (100; the last one may be
shorter). WA-MPJPE aligns each whole segment with one similarity transform fitted to all of its
frames' joints; W-MPJPE fits it to the joints of the segment's first two frames only, so drift over
the segment is counted. RTE aligns the whole root trajectory rigidly (no scale) and divides the
per-frame root error by the length of the ground-truth root path, in percent.
Inputs: joints [T, J, 3] (metres), optional validity mask [T]; outputs in mm or %.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxrestore.metrics._util import MM, apply_similarity, frame_mask, masked_mean, umeyama


def _segments(x, segment):
    """[T, ...] -> [S, segment, ...] zero-padded, with validity [S, segment]."""
    T = x.shape[0]
    S = -(-T // segment)
    pad = S * segment - T
    xp = jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)], axis=0)
    valid = jnp.concatenate([jnp.ones((T,), x.dtype), jnp.zeros((pad,), x.dtype)])
    return xp.reshape((S, segment) + x.shape[1:]), valid.reshape(S, segment)


def _segment_aligned_errors(pred, target, mask, segment, first_two, scale):
    pred, target = jnp.asarray(pred), jnp.asarray(target)
    T, J = pred.shape[:2]
    w = frame_mask(mask, T, pred.dtype)
    ps, _ = _segments(pred, segment)
    gs, _ = _segments(target, segment)
    ws, _ = _segments(w, segment)  # padding frames get weight 0
    fit_w = ws
    if first_two:  # only the first two valid frames of each segment
        rank = jnp.cumsum(ws, axis=1) - ws
        fit_w = ws * (rank < 2)
    S = ps.shape[0]
    src = ps.reshape(S, segment * J, 3)
    dst = gs.reshape(S, segment * J, 3)
    pw = jnp.repeat(fit_w, J, axis=1)
    s, rot, t = umeyama(src, dst, pw, scale=scale)
    aligned = apply_similarity(s, rot, t, src).reshape(ps.shape)
    err = jnp.mean(jnp.linalg.norm(aligned - gs, axis=-1), axis=-1)  # [S, segment]
    return err.reshape(-1)[:T], w


def wa_mpjpe(pred, target, mask=None, segment: int = 100, scale: bool = True):
    """WA-MPJPE (mm): per-segment alignment over all frames of the segment."""
    e, w = _segment_aligned_errors(pred, target, mask, segment, first_two=False, scale=scale)
    return MM * masked_mean(e, w)


def w_mpjpe(pred, target, mask=None, segment: int = 100, scale: bool = True):
    """W-MPJPE (mm): per-segment alignment fitted on the segment's first two frames."""
    e, w = _segment_aligned_errors(pred, target, mask, segment, first_two=True, scale=scale)
    return MM * masked_mean(e, w)


def rte(pred_root, target_root, mask=None):
    """Root translation error (%): mean_t |R p_t + c - g_t| / L * 100 after the rigid (R, c) that
    best aligns the whole predicted trajectory [T, 3] to the target, L the target's path length
    sum_t |g_{t+1} - g_t| over valid frames. NaN when the target does not move (L ~ 0)."""
    p, g = jnp.asarray(pred_root), jnp.asarray(target_root)
    w = frame_mask(mask, p.shape[0], p.dtype)
    s, rot, t = umeyama(p, g, w, scale=False)
    aligned = apply_similarity(s, rot, t, p)
    step = jnp.linalg.norm(g[1:] - g[:-1], axis=-1) * w[1:] * w[:-1]
    length = jnp.sum(step)
    err = jnp.linalg.norm(aligned - g, axis=-1)
    return jnp.where(length > 1e-6, 100.0 * masked_mean(err, w) / jnp.maximum(length, 1e-6),
                     jnp.nan)


def world_metrics(pred_joints, target_joints, mask=None, segment: int = 100):
    """WA-MPJPE100, W-MPJPE100 (mm) and RTE (%) of one clip (root = joint 0)."""
    return dict(wa_mpjpe=wa_mpjpe(pred_joints, target_joints, mask, segment),
                w_mpjpe=w_mpjpe(pred_joints, target_joints, mask, segment),
                rte=rte(jnp.asarray(pred_joints)[:, 0], jnp.asarray(target_joints)[:, 0], mask))
