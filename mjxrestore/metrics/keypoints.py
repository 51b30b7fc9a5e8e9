"""SMPL-24 -> COCO-17 keypoints and the 2D metrics OKS and MPS (mask-pose similarity).

The face keypoints (nose, eyes, ears) are not SMPL joints: they are fixed offsets in the head
joint's frame (x forward, y left, z up at rest; metres), on the head capsule of `metrics.body`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import JOINT_INDEX
from mjxrestore.metrics._util import frame_mask, masked_mean
from mjxrestore.metrics import camera
from mjxrestore.motion import rotations as R

# The one map SMPL-24 -> COCO-17: (COCO keypoint, SMPL joint, offset in that joint's frame).
SMPL_TO_COCO17: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("nose", "Head", (0.105, 0.0, 0.045)),
    ("left_eye", "Head", (0.085, 0.032, 0.085)),
    ("right_eye", "Head", (0.085, -0.032, 0.085)),
    ("left_ear", "Head", (0.0, 0.075, 0.065)),
    ("right_ear", "Head", (0.0, -0.075, 0.065)),
    ("left_shoulder", "L_Shoulder", (0.0, 0.0, 0.0)),
    ("right_shoulder", "R_Shoulder", (0.0, 0.0, 0.0)),
    ("left_elbow", "L_Elbow", (0.0, 0.0, 0.0)),
    ("right_elbow", "R_Elbow", (0.0, 0.0, 0.0)),
    ("left_wrist", "L_Wrist", (0.0, 0.0, 0.0)),
    ("right_wrist", "R_Wrist", (0.0, 0.0, 0.0)),
    ("left_hip", "L_Hip", (0.0, 0.0, 0.0)),
    ("right_hip", "R_Hip", (0.0, 0.0, 0.0)),
    ("left_knee", "L_Knee", (0.0, 0.0, 0.0)),
    ("right_knee", "R_Knee", (0.0, 0.0, 0.0)),
    ("left_ankle", "L_Ankle", (0.0, 0.0, 0.0)),
    ("right_ankle", "R_Ankle", (0.0, 0.0, 0.0)),
)
COCO17_NAMES: tuple[str, ...] = tuple(r[0] for r in SMPL_TO_COCO17)
# COCO17_FLIP[i]: the keypoint of the other side (nose to itself); detections[..., COCO17_FLIP, :]
# are the detections with left and right exchanged.
COCO17_FLIP = np.array([0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15])
_COCO_JOINT = np.array([JOINT_INDEX[r[1]] for r in SMPL_TO_COCO17])
_COCO_OFFSET = np.array([r[2] for r in SMPL_TO_COCO17])
# COCO's per-keypoint OKS constants sigma_i (cocoeval); the falloff is k_i = 2 sigma_i.
COCO17_SIGMAS = np.array([0.26, 0.25, 0.25, 0.35, 0.35, 0.79, 0.79, 0.72, 0.72, 0.62, 0.62,
                          1.07, 1.07, 0.87, 0.87, 0.89, 0.89]) / 10.0


def coco_keypoints_3d(joint_pos, joint_rot):
    """World positions [..., 17, 3] of the COCO-17 keypoints from global joint positions
    [..., 24, 3] and rotations [..., 24, 4] (`SMPL_TO_COCO17`)."""
    joint_pos, joint_rot = jnp.asarray(joint_pos), jnp.asarray(joint_rot)
    base = joint_pos[..., _COCO_JOINT, :]
    off = jnp.broadcast_to(jnp.asarray(_COCO_OFFSET, base.dtype), base.shape)
    return base + R.quat_rotate(joint_rot[..., _COCO_JOINT, :], off)


def project_coco(joint_pos, joint_rot, K, Rc, t):
    """COCO-17 pixel positions [..., 17, 2] and depths [..., 17] (see `camera.project`)."""
    return camera.project(coco_keypoints_3d(joint_pos, joint_rot), K, Rc, t)


def oks_per_frame(pred_uv, keypoints, vis_threshold: float = 0.0, sigmas=COCO17_SIGMAS):
    """Object keypoint similarity of each frame, as in COCO's evaluation.

    OKS_t = sum_i v_i exp(-d_i^2 / (2 s^2 k_i^2)) / sum_i v_i, with d_i the pixel distance between
    predicted and target keypoint i, k_i = 2 sigma_i, v_i = [confidence_i > vis_threshold] and the
    object scale s^2 the area (pixels^2) of the bounding box of the frame's visible target
    keypoints.

    Args:
      pred_uv: [T, 17, 2] predicted pixel positions (e.g. `project_coco` of a clip).
      keypoints: [T, 17, 3] target (u, v, confidence), e.g. a 2D detector's output.
    Returns:
      (oks [T] in [0, 1], has_visible [T] bool: frames with at least one visible keypoint; OKS is 0
      where there is none).
    """
    pred_uv, keypoints = jnp.asarray(pred_uv), jnp.asarray(keypoints)
    vis = (keypoints[..., 2] > vis_threshold).astype(pred_uv.dtype)  # [T, 17]
    big = 1e9
    uv = keypoints[..., :2]
    lo = jnp.min(jnp.where(vis[..., None] > 0, uv, big), axis=-2)
    hi = jnp.max(jnp.where(vis[..., None] > 0, uv, -big), axis=-2)
    n_vis = jnp.sum(vis, axis=-1)
    area = jnp.where(n_vis > 0, jnp.prod(jnp.maximum(hi - lo, 0.0), axis=-1), 0.0)
    d2 = jnp.sum((pred_uv - uv) ** 2, axis=-1)
    k2 = jnp.asarray((2.0 * sigmas) ** 2, pred_uv.dtype)
    e = d2 / (2.0 * jnp.maximum(area, 1e-6)[..., None] * k2)
    oks = jnp.sum(vis * jnp.exp(-e), axis=-1) / jnp.maximum(n_vis, 1.0)
    return oks, n_vis > 0


def oks(pred_uv, keypoints, mask=None, vis_threshold: float = 0.0):
    """Mean OKS over valid frames that have visible keypoints, in [0, 1] (`oks_per_frame`)."""
    per_frame, has = oks_per_frame(pred_uv, keypoints, vis_threshold)
    w = frame_mask(mask, per_frame.shape[0], per_frame.dtype) * has
    return masked_mean(per_frame, w)


def mask_share_per_frame(points, masks, K, Rc, t):
    """Share of body points whose projection falls inside the frame's binary human mask.

    Args:
      points: [T, N, 3] world body-surface points (`body.surface_points`).
      masks: [T, H, W] bool masks; pixel (i, j) covers |u - j| <= 0.5, |v - i| <= 0.5.
      K, Rc, t: camera (see `camera.project`).
    Returns:
      [T] share in [0, 1]; points behind the camera or outside the image count as outside.
    """
    masks = jnp.asarray(masks)
    H, W = masks.shape[-2:]
    uv, z = camera.project(points, K, Rc, t)
    j = jnp.round(uv[..., 0]).astype(jnp.int32)
    i = jnp.round(uv[..., 1]).astype(jnp.int32)
    inside = (z > 0) & (i >= 0) & (i < H) & (j >= 0) & (j < W)
    hit = jnp.take_along_axis(masks.reshape(masks.shape[:-2] + (H * W,)),
                              jnp.clip(i, 0, H - 1) * W + jnp.clip(j, 0, W - 1), axis=-1)
    return jnp.mean((inside & hit).astype(uv.dtype), axis=-1)


def mask_pose_similarity(points, masks, K, Rc, t, mask=None):
    """MPS: mean over valid frames of `mask_share_per_frame`, in [0, 1]."""
    share = mask_share_per_frame(points, masks, K, Rc, t)
    return masked_mean(share, frame_mask(mask, share.shape[0], share.dtype))
