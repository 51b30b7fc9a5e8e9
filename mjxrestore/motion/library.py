"""Motion library: many clips stacked into padded device arrays, sampled under jit and vmap.

The env and the AMP discriminator read reference frames at continuous times from here. All clips are
resampled to one fps and padded to a bucketed length (`bucket` frames) so that a library of new clips
with similar lengths has the same array shapes and does not recompile the world. Padding repeats the
last valid frame; `lengths` says how many frames are real.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjxrestore.humanoid.skeleton import REST_OFFSETS
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import clip_kinematics
from mjxrestore.motion.processing import resample


class Frame(NamedTuple):
    """Reference state at one time (leading axes = those of the query).

    joint_pos [..., 24, 3], joint_rot [..., 24, 4], joint_linvel / joint_angvel [..., 24, 3] (world),
    qpos [..., 76], qvel [..., 75].
    """

    joint_pos: jax.Array
    joint_rot: jax.Array
    joint_linvel: jax.Array
    joint_angvel: jax.Array
    qpos: jax.Array
    qvel: jax.Array


@struct.dataclass
class MotionLibrary:
    """Padded per-frame arrays [N, T_pad, ...] for N clips at one fps."""

    joint_pos: jax.Array      # [N, T, 24, 3]
    joint_rot: jax.Array      # [N, T, 24, 4]
    joint_linvel: jax.Array   # [N, T, 24, 3]
    joint_angvel: jax.Array   # [N, T, 24, 3]
    qpos: jax.Array           # [N, T, 76]
    qvel: jax.Array           # [N, T, 75]
    lengths: jax.Array        # [N] int32, valid frames per clip
    weights: jax.Array        # [N] float32 sampling weights (sum 1)
    # Static: a change recompiles. Clip names stay with the caller so that a new set of clips of the
    # same padded length reuses compiled functions.
    fps: float = struct.field(pytree_node=False, default=30.0)

    @property
    def num_clips(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def padded_length(self) -> int:
        return int(self.qpos.shape[1])

    def durations(self) -> jax.Array:
        """Seconds from first to last valid frame, [N]."""
        return (self.lengths - 1).astype(jnp.float32) / self.fps


def bucket_length(num_frames: int, bucket: int) -> int:
    """Smallest multiple of `bucket` that holds `num_frames`."""
    return int(-(-num_frames // bucket) * bucket)


def build_library(clips: Sequence[Clip], fps: float | None = None, bucket: int = 64,
                  weights: Sequence[float] | None = None, offsets=REST_OFFSETS,
                  pad_to: int | None = None) -> MotionLibrary:
    """Stack clips into a `MotionLibrary`.

    Args:
      clips: clips to include; all are resampled to `fps` (default: the first clip's fps).
      bucket: padded length is a multiple of this many frames.
      weights: sampling weights per clip (default: proportional to duration).
      pad_to: force a padded length (>= every clip's length), e.g. to share shapes across runs.
    """
    if not clips:
        raise ValueError("build_library: no clips given")
    fps = float(fps or clips[0].fps)

    prepared = [c if abs(c.fps - fps) < 1e-9 else resample(c, fps) for c in clips]
    kin = [jax.tree_util.tree_map(np.asarray, clip_kinematics(c, offsets)) for c in prepared]
    lengths = np.array([c.num_frames for c in prepared], dtype=np.int32)
    T = bucket_length(int(lengths.max()), bucket)
    if pad_to is not None:
        if pad_to < lengths.max():
            raise ValueError(f"build_library: pad_to={pad_to} is shorter than the longest clip "
                             f"({lengths.max()} frames)")
        T = int(pad_to)

    def pad(a):
        extra = T - a.shape[0]
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)], axis=0) if extra else a

    stacked = {k: np.stack([pad(d[k]) for d in kin]).astype(np.float32) for k in kin[0]}
    # Padded frames hold still: zero velocity past the end.
    valid = np.arange(T)[None, :] < lengths[:, None]
    for k in ("joint_linvel", "joint_angvel", "qvel"):
        stacked[k] = np.where(valid.reshape(valid.shape + (1,) * (stacked[k].ndim - 2)),
                              stacked[k], 0.0).astype(np.float32)
    if weights is None:
        w = (lengths - 1).astype(np.float64)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != lengths.shape or np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
            raise ValueError(f"build_library: weights must be {len(clips)} non-negative numbers "
                             f"with a positive sum, got {weights}")
    w = w / w.sum()
    return MotionLibrary(
        **{k: jnp.asarray(v) for k, v in stacked.items()},
        lengths=jnp.asarray(lengths), weights=jnp.asarray(w, dtype=jnp.float32), fps=fps)


def sample(lib: MotionLibrary, ids, times) -> Frame:
    """Reference frames of clips `ids` at `times` seconds (any matching shapes), interpolated.

    Times are clamped to each clip's valid range. Positions and velocities are interpolated
    linearly, rotations by slerp, hinge angles along the shorter arc.
    """
    ids = jnp.asarray(ids, dtype=jnp.int32)
    times = jnp.asarray(times, dtype=jnp.float32)
    last = (lib.lengths[ids] - 1).astype(jnp.float32)
    f = jnp.clip(times * lib.fps, 0.0, last)
    i0 = jnp.floor(f).astype(jnp.int32)
    i1 = jnp.minimum(i0 + 1, last.astype(jnp.int32))
    a = f - i0.astype(jnp.float32)

    def lerp(x):
        x0, x1 = x[ids, i0], x[ids, i1]
        w = a.reshape(a.shape + (1,) * (x0.ndim - a.ndim))
        return x0 + w * (x1 - x0)

    rot0, rot1 = lib.joint_rot[ids, i0], lib.joint_rot[ids, i1]
    joint_rot = R.slerp(rot0, rot1, jnp.broadcast_to(a[..., None], rot0.shape[:-1]))
    q0, q1 = lib.qpos[ids, i0], lib.qpos[ids, i1]
    w = a[..., None]
    root_quat = R.slerp(q0[..., 3:7], q1[..., 3:7], a)
    hinges = q0[..., 7:] + w * R.wrap_angle(q1[..., 7:] - q0[..., 7:])
    qpos = jnp.concatenate([q0[..., :3] + w * (q1[..., :3] - q0[..., :3]), root_quat,
                            R.wrap_angle(hinges)], axis=-1)
    return Frame(joint_pos=lerp(lib.joint_pos), joint_rot=joint_rot,
                 joint_linvel=lerp(lib.joint_linvel), joint_angvel=lerp(lib.joint_angvel),
                 qpos=qpos, qvel=lerp(lib.qvel))


def sample_clip_ids(lib: MotionLibrary, rng, shape=()) -> jax.Array:
    """Clip ids drawn by the library's weights."""
    return jax.random.choice(rng, lib.num_clips, shape=shape, p=lib.weights)


def sample_times(lib: MotionLibrary, rng, ids) -> jax.Array:
    """Uniform random start times within each clip (seconds), leaving the last frame out."""
    u = jax.random.uniform(rng, jnp.shape(ids))
    return u * jnp.maximum(lib.durations()[ids] - 1.0 / lib.fps, 0.0)
