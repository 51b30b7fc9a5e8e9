"""Shared pieces of the metrics: masked means and the similarity (Umeyama) alignment."""

from __future__ import annotations

import jax.numpy as jnp

MM = 1000.0  # metres -> millimetres


def frame_mask(mask, n: int, dtype=jnp.float32):
    """Validity weights [n] from an optional bool/float mask [n] (all ones when None)."""
    if mask is None:
        return jnp.ones((n,), dtype)
    return jnp.asarray(mask).astype(dtype)


def masked_mean(x, weights):
    """sum(x * w) / sum(w) over all axes; 0 when no weight (e.g. no frame qualifies)."""
    w = jnp.broadcast_to(weights, x.shape).astype(x.dtype)
    return jnp.sum(x * w) / jnp.maximum(jnp.sum(w), 1e-12)


def umeyama(src, dst, weights=None, scale: bool = True):
    """Similarity (or rigid) transform taking point set src onto dst in least squares.

    Args:
      src, dst: [..., N, 3] corresponding points.
      weights: optional [..., N] non-negative point weights.
      scale: fit a scale factor (similarity) or keep 1 (rigid).
    Returns:
      (s [...], rot [..., 3, 3], t [..., 3]) with dst ~= s * rot @ src + t. Reflections are
      excluded (det rot = +1), following Umeyama (1991).
    """
    src, dst = jnp.asarray(src), jnp.asarray(dst)
    if weights is None:
        weights = jnp.ones(src.shape[:-1], src.dtype)
    w = jnp.asarray(weights, src.dtype)
    w = w / jnp.maximum(jnp.sum(w, axis=-1, keepdims=True), 1e-12)
    mu_s = jnp.sum(w[..., None] * src, axis=-2)
    mu_d = jnp.sum(w[..., None] * dst, axis=-2)
    xs, xd = src - mu_s[..., None, :], dst - mu_d[..., None, :]
    var_s = jnp.sum(w * jnp.sum(xs * xs, axis=-1), axis=-1)
    cov = jnp.einsum("...n,...ni,...nj->...ij", w, xd, xs)
    u, sig, vt = jnp.linalg.svd(cov)
    d = jnp.sign(jnp.linalg.det(u) * jnp.linalg.det(vt))
    d = jnp.where(d == 0, 1.0, d)
    diag = jnp.stack([jnp.ones_like(d), jnp.ones_like(d), d], axis=-1)
    rot = jnp.einsum("...ij,...j,...jk->...ik", u, diag, vt)
    if scale:
        s = jnp.sum(sig * diag, axis=-1) / jnp.maximum(var_s, 1e-12)
    else:
        s = jnp.ones_like(var_s)
    t = mu_d - s[..., None] * jnp.einsum("...ij,...j->...i", rot, mu_s)
    return s, rot, t


def apply_similarity(s, rot, t, x):
    """s * rot @ x + t for points x [..., N, 3] and a transform with leading axes [...]."""
    return s[..., None, None] * jnp.einsum("...ij,...nj->...ni", rot, x) + t[..., None, :]
