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
