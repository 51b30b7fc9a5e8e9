"""Pinhole camera: projection of world points and look-at extrinsics.

Convention (OpenCV, as GVHMR/WHAM/TRAM output it): a world point X maps to camera coordinates
x_c = R X + t (R, t world-to-camera), camera x right, y down, z forward (depth); pixel
(u, v) = (fx x/z + cx, fy y/z + cy). Pixel (row i, column j) has its centre at (u, v) = (j, i).
These are the `cam_K [3,3]`, `cam_R [T,3,3]`, `cam_t [T,3]` extras of a Clip.
"""

from __future__ import annotations

import jax.numpy as jnp


def intrinsics(width: int, height: int, fov_deg: float):
    """K [3, 3] of a camera with horizontal field of view `fov_deg` and the principal point at the
    image centre (pixel centres at integers, so cx = (width - 1) / 2)."""
    f = 0.5 * width / jnp.tan(0.5 * jnp.deg2rad(fov_deg))
    return jnp.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])


def world_to_camera(points, R, t):
    """Camera coordinates [..., N, 3] of world points [..., N, 3]; R [..., 3, 3], t [..., 3] with
    the same leading axes as the points (e.g. [T]) or none (a static camera)."""
    points, R, t = jnp.asarray(points), jnp.asarray(R), jnp.asarray(t)
    return jnp.einsum("...ij,...nj->...ni", R, points) + t[..., None, :]


def project(points, K, R, t, min_depth: float = 1e-3):
    """Pixel coordinates of world points.

    Args:
      points: [..., N, 3] world points (e.g. [T, N, 3]).
      K: [3, 3] intrinsics; R: [..., 3, 3] or [3, 3]; t: [..., 3] or [3] world-to-camera.
    Returns:
      (uv [..., N, 2] pixels, depth [..., N] metres along the optical axis). Points closer than
      `min_depth` (or behind the camera) are projected as if at `min_depth`; callers test depth.
    """
    xc = world_to_camera(points, R, t)
    K = jnp.asarray(K, xc.dtype)
    z = xc[..., 2]
    zs = jnp.maximum(z, min_depth)
    u = K[0, 0] * xc[..., 0] / zs + K[0, 1] * xc[..., 1] / zs + K[0, 2]
    v = K[1, 1] * xc[..., 1] / zs + K[1, 2]
    return jnp.stack([u, v], axis=-1), z


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World-to-camera (R [..., 3, 3], t [..., 3]) of a camera at `eye` [..., 3] looking at
    `target` [..., 3], image up along world `up` (z)."""
    eye, target = jnp.asarray(eye), jnp.asarray(target)
    up = jnp.broadcast_to(jnp.asarray(up, eye.dtype), eye.shape)
    fwd = target - eye
    fwd = fwd / jnp.maximum(jnp.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)
    right = jnp.cross(fwd, up)
    right = right / jnp.maximum(jnp.linalg.norm(right, axis=-1, keepdims=True), 1e-9)
    down = jnp.cross(fwd, right)
    R = jnp.stack([right, down, fwd], axis=-2)  # rows: camera axes in world coordinates
    t = -jnp.einsum("...ij,...j->...i", R, eye)
    return R, t
