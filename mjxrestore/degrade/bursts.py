"""Short bursts of flawed frames, the failures of video pose estimators.

Kinds (`BURST_KINDS`): left/right limb swap (legs or arms exchanged, each mirrored across the
sagittal plane), a knee or elbow bent the wrong way, a collapsed (crumpled) pose, and a root jump.
A burst lasts 2-15 frames with constant parameters; bursts start at a rate per second and never
overlap or touch (a start drawn inside a burst or on the frame after it is ignored).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import JOINT_INDEX, MIRROR
from mjxrestore.motion import rotations as R
from mjxrestore.motion.processing import mirror_quat

BURST_KINDS: tuple[str, ...] = ("swap", "flip_knee", "flip_elbow", "collapse", "root_jump")
NO_BURST = -1

_LEGS = np.array([JOINT_INDEX[n] for n in ("L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle",
                                           "R_Ankle", "L_Foot", "R_Foot")])
_ARMS = np.array([JOINT_INDEX[n] for n in ("L_Collar", "R_Collar", "L_Shoulder", "R_Shoulder",
                                           "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand",
                                           "R_Hand")])
# Flexion axis (local frame) of each knee and elbow, [left, right]: a positive rotation about it
# bends the joint the anatomical way (knee: shank backward; elbow: forearm forward).
_KNEES = np.array([JOINT_INDEX["L_Knee"], JOINT_INDEX["R_Knee"]])
_KNEE_AXIS = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
_ELBOWS = np.array([JOINT_INDEX["L_Elbow"], JOINT_INDEX["R_Elbow"]])
_ELBOW_AXIS = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])

# The crumpled pose a collapsed estimate falls toward: spine folded forward, hips and knees bent,
# arms hanging folded (local axis-angle, radians).
_COLLAPSE_AA = np.zeros((24, 3))
for _n in ("Spine1", "Spine2", "Spine3"):
    _COLLAPSE_AA[JOINT_INDEX[_n]] = (0.0, np.deg2rad(30.0), 0.0)
for _n in ("L_Hip", "R_Hip"):
    _COLLAPSE_AA[JOINT_INDEX[_n]] = (0.0, -np.deg2rad(100.0), 0.0)
for _n in ("L_Knee", "R_Knee"):
    _COLLAPSE_AA[JOINT_INDEX[_n]] = (0.0, np.deg2rad(130.0), 0.0)
_COLLAPSE_AA[JOINT_INDEX["L_Shoulder"]] = (np.deg2rad(80.0), 0.0, 0.0)
_COLLAPSE_AA[JOINT_INDEX["R_Shoulder"]] = (-np.deg2rad(80.0), 0.0, 0.0)
_COLLAPSE_AA[JOINT_INDEX["L_Elbow"]] = (0.0, 0.0, -np.deg2rad(90.0))
_COLLAPSE_AA[JOINT_INDEX["R_Elbow"]] = (0.0, 0.0, np.deg2rad(90.0))


def sample_bursts(rng, num_frames: int, fps: float, cfg):
    """Per-frame burst schedule.

    Returns dict of [T] arrays: kind (int32 index into BURST_KINDS, NO_BURST outside bursts),
    side (int32: 0 left / legs, 1 right / arms), jump ([T, 3] root offset, m).
    """
    weights = jnp.stack([jnp.asarray(w, jnp.float32) for w in (
        cfg.w_swap, cfg.w_flip_knee, cfg.w_flip_elbow, cfg.w_collapse, cfg.w_root_jump)])
    total = jnp.sum(weights)
    rate = jnp.where(total > 0, cfg.burst_rate * cfg.strength, 0.0)
    p_start = jnp.minimum(rate / fps, 1.0)
    k_start, k_len, k_kind, k_side, k_dir = jax.random.split(rng, 5)
    T = num_frames
    starts = jax.random.uniform(k_start, (T,)) < p_start
    lo = jnp.asarray(cfg.burst_min_frames).astype(jnp.int32)
    hi = jnp.asarray(cfg.burst_max_frames).astype(jnp.int32)
    lengths = jax.random.randint(k_len, (T,), lo, hi + 1)
    logits = jnp.log(jnp.maximum(weights, 1e-30) / jnp.maximum(total, 1e-30))
    kinds = jax.random.categorical(k_kind, logits, shape=(T,)).astype(jnp.int32)
    sides = jax.random.bernoulli(k_side, 0.5, (T,)).astype(jnp.int32)
    dirs = jax.random.normal(k_dir, (T, 3))
    dirs = dirs / jnp.maximum(jnp.linalg.norm(dirs, axis=-1, keepdims=True), 1e-9)
    jumps = cfg.root_jump_m * dirs

    def step(carry, x):
        remaining, kind, side, jump, was_active = carry
        s, n, k, sd, jp = x
        begin = (remaining == 0) & s & ~was_active  # one clean frame at least between bursts
        remaining = jnp.where(begin, n, remaining)
        kind = jnp.where(begin, k, kind)
        side = jnp.where(begin, sd, side)
        jump = jnp.where(begin, jp, jump)
        active = remaining > 0
        out = (jnp.where(active, kind, NO_BURST), side, jnp.where(active, jump, 0.0))
        return (jnp.maximum(remaining - 1, 0), kind, side, jump, active), out

    init = (jnp.int32(0), jnp.int32(NO_BURST), jnp.int32(0), jnp.zeros(3), jnp.bool_(False))
    _, (kind, side, jump) = jax.lax.scan(step, init, (starts, lengths.astype(jnp.int32), kinds,
                                                      sides, jumps))
    return dict(kind=kind, side=side, jump=jump)


def _flip(local, joints, axes, side, flip_rad):
    """Set joint joints[side] to a wrong-way bend of (its flexion angle + flip) about its axis."""
    j = jnp.asarray(joints)[side]
    axis = jnp.asarray(axes, local.dtype)[side]
    q = jnp.take(local, j, axis=0)
    flex = jnp.maximum(jnp.sum(R.quat_to_axis_angle(q) * axis), 0.0)
    bent = R.axis_angle_to_quat(-(flex + flip_rad) * axis)
    return local.at[j].set(bent)


def apply_burst_frame(root, local, kind, side, jump, cfg):
    """One frame's flaw: root [3], local [24, 4] -> flawed (root, local) for `kind` (-1: none)."""
    mirror = np.asarray(MIRROR)
    limb = jnp.where(side == 0, 1.0, 0.0)
    legs = jnp.zeros(24, bool).at[_LEGS].set(True)
    arms = jnp.zeros(24, bool).at[_ARMS].set(True)
    swap_set = jnp.where(limb > 0, legs, arms)
    swapped = jnp.where(swap_set[:, None], mirror_quat(local[mirror]), local)
    flip_rad = jnp.deg2rad(cfg.flip_deg)
    knee = _flip(local, _KNEES, _KNEE_AXIS, side, flip_rad)
    elbow = _flip(local, _ELBOWS, _ELBOW_AXIS, side, flip_rad)
    target = R.axis_angle_to_quat(jnp.asarray(_COLLAPSE_AA, local.dtype))
    collapsed = local.at[1:].set(R.slerp(local[1:], target[1:], cfg.collapse_fraction))
    options = jnp.stack([swapped, knee, elbow, collapsed, local])  # root_jump keeps the pose
    new_local = jnp.where(kind >= 0, options[jnp.clip(kind, 0, len(BURST_KINDS) - 1)], local)
    new_root = root + jnp.where(kind == BURST_KINDS.index("root_jump"), jump, 0.0)
    return new_root, new_local


def apply_bursts(root_pos, local_rot, schedule, cfg):
    """Flawed (root_pos [T, 3], local_rot [T, 24, 4]) for a `sample_bursts` schedule."""
    return jax.vmap(lambda r, q, k, s, j: apply_burst_frame(r, q, k, s, j, cfg))(
        root_pos, local_rot, schedule["kind"], schedule["side"], schedule["jump"])
