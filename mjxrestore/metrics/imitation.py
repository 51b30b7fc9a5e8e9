"""Imitation metrics between simulated and reference joint positions (PHC/ProtoMotions protocol).

A rollout fails when at any valid frame the mean joint distance to the reference exceeds
`threshold` (0.5 m). Errors in mm: MPJPE_g global, MPJPE root-relative (pelvis), PA-MPJPE.
Inputs: sim and ref [T, J, 3] metres, optional mask [T]; vmap over clips and average `success`
for the success rate.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxrestore.metrics import pose
from mjxrestore.metrics._util import frame_mask


def imitation_metrics(sim_joints, ref_joints, mask=None, threshold: float = 0.5):
    """Returns dict(success (1.0 or 0.0), mpjpe_g, mpjpe, pa_mpjpe (mm),
    fail_frame (first failing valid frame, or T when none))."""
    e = pose.per_frame_error(sim_joints, ref_joints, root=None)  # [T] metres
    w = frame_mask(mask, e.shape[0], e.dtype)
    bad = (e > threshold) & (w > 0)
    T = e.shape[0]
    fail_frame = jnp.where(jnp.any(bad), jnp.argmax(bad), T)
    return dict(success=1.0 - jnp.any(bad).astype(e.dtype),
                mpjpe_g=pose.mpjpe(sim_joints, ref_joints, mask, root=None),
                mpjpe=pose.mpjpe(sim_joints, ref_joints, mask, root=0),
                pa_mpjpe=pose.pa_mpjpe(sim_joints, ref_joints, mask),
                fail_frame=fail_frame)


def tracked_share(fail_frame: int, num_frames: int) -> float:
    """Share of a clip's simulated frames (1 .. T-1: frame 0 is the reference state a rollout
    starts from) tracked before the first failing frame `fail_frame` (as `imitation_metrics`
    gives it); 1.0 when no frame of the clip fails, below 1 whenever one does."""
    if fail_frame >= num_frames:
        return 1.0
    return max(int(fail_frame) - 1, 0) / max(num_frames - 1, 1)
