"""Every metric of the paper's tables: physical, 2D, camera-frame, world-frame and imitation.

Geometric metrics use the capsule body proxy of `body` as the body surface; the physical ones can
measure a SMPL model's skinned mesh instead (`physical.smpl_surface`, `mesh_physical_metrics`, or
`physical_metrics(..., vertices=, surface=)`). Each function takes one clip ([T, ...] arrays,
optional validity mask [T]) and is jit-able and vmappable over clips.
"""

from mjxrestore.metrics import body, camera, imitation, keypoints, physical, pose, world  # noqa
from mjxrestore.metrics.body import capsules, lowest_point_height, sole_points, surface_points
from mjxrestore.metrics.camera import intrinsics, look_at, project
from mjxrestore.metrics.host import to_host
from mjxrestore.metrics.imitation import imitation_metrics
from mjxrestore.metrics.keypoints import (COCO17_NAMES, COCO17_SIGMAS, SMPL_TO_COCO17,
                                          coco_keypoints_3d, mask_pose_similarity,
                                          mask_share_per_frame, oks, oks_per_frame, project_coco)
from mjxrestore.metrics.physical import (MeshSurface, clip_physical_metrics, floating,
                                         foot_skate, ground_penetration, mesh_physical_metrics,
                                         physical_metrics, self_penetration, smpl_surface,
                                         surface_name)
from mjxrestore.metrics.pose import accel_error, camera_metrics, mpjpe, pa_mpjpe, pve
from mjxrestore.metrics.world import rte, w_mpjpe, wa_mpjpe, world_metrics

__all__ = [
    "COCO17_NAMES", "COCO17_SIGMAS", "SMPL_TO_COCO17", "MeshSurface", "accel_error",
    "camera_metrics", "capsules", "clip_physical_metrics", "coco_keypoints_3d", "floating",
    "foot_skate", "ground_penetration", "imitation_metrics", "intrinsics", "look_at",
    "lowest_point_height", "mask_pose_similarity", "mask_share_per_frame", "mesh_physical_metrics",
    "mpjpe", "oks", "oks_per_frame", "pa_mpjpe", "physical_metrics", "project", "project_coco",
    "pve", "rte", "self_penetration", "smpl_surface", "sole_points", "surface_name",
    "surface_points", "to_host", "w_mpjpe", "wa_mpjpe", "world_metrics",
]
