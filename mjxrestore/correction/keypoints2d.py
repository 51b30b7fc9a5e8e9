"""The in-betweener's keypoint condition: COCO-17 detections normalised to the person's own box.

A frame's 17 (u, v, confidence) detections become 51 numbers: each visible keypoint's offset from
the centre of the visible keypoints' bounding box divided by the box's longer side, then the 17
visibilities (confidence above a threshold). Dividing out the person's place and size in the
image makes keypoints projected through random training cameras look like a video's detections;
what is left is the 2D pose, which is what the frames to regenerate need (their root path comes
from the keyframes). A frame with fewer than MIN_VISIBLE keypoints has no feature: the model uses
its learned null keypoint feature there.

With `kp_fill` the model also gets the same 34 numbers for the slerp fill of the frames
(`pose_seen_along` the camera's viewing direction, over the same visible keypoints), so
that where the detections disagree with the fill is a difference it can read, not a projection
it has to learn.

`keypoint_features` runs on numpy (the host path of `regenerate`, no per-length compile) or on
jax.numpy inside the jitted training step (`xp`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

NUM_KEYPOINTS = 17
FEATURE_DIM = 3 * NUM_KEYPOINTS
MIN_VISIBLE = 4
FILL_DIM = 2 * NUM_KEYPOINTS  # the fill's 2D pose (`pose_seen_along`) appended with kp_fill
NOMINAL_DISTANCE_M = 3.5  # camera-to-pelvis distance assumed for the fill's 2D pose


def input_dim(kp_fill: bool) -> int:
    """Width of the keypoint encoder's per-frame input."""
    return FEATURE_DIM + (FILL_DIM if kp_fill else 0)


def keypoint_features(keypoints, vis_threshold: float = 0.3, xp=jnp):
    """Features [..., 51] and valid [...] bool of COCO-17 detections [..., 17, 3] (u, v, conf).

    A keypoint is visible when its confidence exceeds `vis_threshold`; invisible keypoints, and
    every number of a frame with fewer than MIN_VISIBLE visible ones, are 0.
    """
    kp = xp.asarray(keypoints, dtype=xp.float32)
    if kp.shape[-2:] != (NUM_KEYPOINTS, 3):
        raise ValueError(f"keypoint_features: expected [..., {NUM_KEYPOINTS}, 3] (u, v, "
                         f"confidence), got {list(kp.shape)}")
    uv, vis = kp[..., :2], kp[..., 2] > vis_threshold
    rel, keep, valid = _box_normalise(uv, vis, xp)
    feats = xp.concatenate([rel.reshape(rel.shape[:-2] + (2 * NUM_KEYPOINTS,)),
                            keep.astype(xp.float32)], axis=-1)
    return feats.astype(xp.float32), valid


def pose_seen_along(points, target, view, visible, distance: float = NOMINAL_DISTANCE_M):
    """The 2D pose [..., 34] of 3D keypoints points [..., 17, 3] seen by a pinhole camera without
    roll (image right = view x up, down = view x right, as `metrics.camera.look_at`) placed
    `distance` metres before target [..., 3] (the pelvis) along the viewing direction view
    [..., 3], normalised like `keypoint_features` over the `visible` [..., 17] keypoints (0
    elsewhere). Box normalisation removes the focal length and the person's place in the
    image, so only the viewing direction and a nominal distance are needed: what the
    in-betweener has for each frame. Exact when the real camera looks at the pelvis from that
    distance; a camera nearer or farther changes the perspective a little."""
    fwd = view / jnp.maximum(jnp.linalg.norm(view, axis=-1, keepdims=True), 1e-9)
    right = jnp.cross(fwd, jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], fwd.dtype), fwd.shape))
    right = right / jnp.maximum(jnp.linalg.norm(right, axis=-1, keepdims=True), 1e-9)
    down = jnp.cross(fwd, right)
    rel = points - (target - distance * fwd)[..., None, :]
    depth = jnp.maximum(jnp.einsum("...kc,...c->...k", rel, fwd), 0.1)
    uv = jnp.stack([jnp.einsum("...kc,...c->...k", rel, right),
                    jnp.einsum("...kc,...c->...k", rel, down)], axis=-1) / depth[..., None]
    rel, _, _ = _box_normalise(uv, visible, jnp, min_side=1e-4)
    return rel.reshape(rel.shape[:-2] + (2 * NUM_KEYPOINTS,)).astype(jnp.float32)


def _box_normalise(uv, vis, xp, min_side: float = 1.0):
    """Offsets of the visible points uv [..., 17, 2] from their bounding box's centre over its
    longer side (at least `min_side`), 0 where not kept; (rel, keep [..., 17], valid [...])."""
    far = np.float32(1e9)
    lo = xp.min(xp.where(vis[..., None], uv, far), axis=-2)
    hi = xp.max(xp.where(vis[..., None], uv, -far), axis=-2)
    valid = xp.sum(vis, axis=-1) >= MIN_VISIBLE
    centre = 0.5 * (lo + hi)
    side = xp.maximum(xp.max(hi - lo, axis=-1), min_side)  # >= one pixel (1 with none visible)
    rel = (uv - centre[..., None, :]) / side[..., None, None]
    keep = vis & valid[..., None]
    return xp.where(keep[..., None], rel, 0.0), keep, valid
