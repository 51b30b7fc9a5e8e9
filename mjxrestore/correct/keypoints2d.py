"""The in-betweener's keypoint condition: COCO-17 detections normalised to the person's own box.

A frame's 17 (u, v, confidence) detections become 51 numbers: each visible keypoint's offset from
the centre of the visible keypoints' bounding box divided by the box's longer side, then the 17
visibilities (confidence above a threshold). Dividing out the person's place and size in the
image makes keypoints projected through random training cameras look like a video's detections;
what is left is the 2D pose, which is what the frames to regenerate need (their root path comes
from the keyframes). A frame with fewer than MIN_VISIBLE keypoints has no feature: the model uses
its learned null keypoint feature there.

`keypoint_features` runs on numpy (the host path of `regenerate`, no per-length compile) or on
jax.numpy inside the jitted training step (`xp`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

NUM_KEYPOINTS = 17
FEATURE_DIM = 3 * NUM_KEYPOINTS
MIN_VISIBLE = 4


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
    far = np.float32(1e9)
    lo = xp.min(xp.where(vis[..., None], uv, far), axis=-2)
    hi = xp.max(xp.where(vis[..., None], uv, -far), axis=-2)
    valid = xp.sum(vis, axis=-1) >= MIN_VISIBLE
    centre = 0.5 * (lo + hi)
    side = xp.maximum(xp.max(hi - lo, axis=-1), 1.0)  # >= one pixel (and 1 with none visible)
    rel = (uv - centre[..., None, :]) / side[..., None, None]
    keep = vis & valid[..., None]
    rel = xp.where(keep[..., None], rel, 0.0)
    feats = xp.concatenate([rel.reshape(rel.shape[:-2] + (2 * NUM_KEYPOINTS,)),
                            keep.astype(xp.float32)], axis=-1)
    return feats.astype(xp.float32), valid
