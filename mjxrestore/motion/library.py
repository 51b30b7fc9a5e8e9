"""Motion library: many clips' frames concatenated into flat device arrays, sampled under jit/vmap.

The env and the AMP discriminator read reference frames at continuous times from here. All clips are
resampled to one fps and their frames laid end to end: every per-frame field is one array [F, ...]
over all frames of all clips, clip n being frames `starts[n]` .. `starts[n] + lengths[n] - 1`.

Why flat: memory is proportional to the motion itself. Padding every clip to the longest one
([N, T_max, ...]) costs N x T_max frames, which for a corpus with AMASS's spread of lengths (11 K
clips of one second to several minutes) is tens of GB of repeated last frames; flat, 40 h at 30 fps
is 4.3 M frames of 1,852 bytes (8 GB).

Why bucketed: every jitted function takes the library as an argument, so its shapes are part of
the compiled program. The stored frame count F is rounded up to a geometric bucket
(`bucket_total`, under 1/16 more than the motion) and the evaluation horizon `max_length` (the
longest clip) to a multiple of `bucket` frames, so a new set of the same number of clips with
similar lengths has the same shapes and static fields and reuses every compiled function. The
clip count N is not bucketed: `lengths`, `starts` and `weights` are [N], as the per-clip evaluation
and re-weighting expect one entry per real clip.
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
from mjxrestore.motion.kinematics import NQ, NV, concatenated_kinematics
from mjxrestore.motion.processing import resample

FIELDS = ("joint_pos", "joint_rot", "joint_linvel", "joint_angvel", "qpos", "qvel")
VELOCITY_FIELDS = ("joint_linvel", "joint_angvel", "qvel")  # zero on frames past a clip's end
_FRAME_SHAPES = {"joint_pos": (24, 3), "joint_rot": (24, 4), "joint_linvel": (24, 3),
                 "joint_angvel": (24, 3), "qpos": (NQ,), "qvel": (NV,)}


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
    """Per-frame arrays [F, ...] of N clips at one fps, frames of clip n at starts[n] + [0,
    lengths[n]). Frames after the last clip (up to the bucketed F) repeat its last frame with zero
    velocity; nothing reads them."""

    joint_pos: jax.Array      # [F, 24, 3]
    joint_rot: jax.Array      # [F, 24, 4]
    joint_linvel: jax.Array   # [F, 24, 3]
    joint_angvel: jax.Array   # [F, 24, 3]
    qpos: jax.Array           # [F, 76]
    qvel: jax.Array           # [F, 75]
    starts: jax.Array         # [N] int32, first frame of each clip
    lengths: jax.Array        # [N] int32, frames of each clip
    weights: jax.Array        # [N] float32 sampling weights (sum 1)
    # Static: a change recompiles. Clip names stay with the caller so that a new set of clips of the
    # same bucketed sizes reuses compiled functions.
    fps: float = struct.field(pytree_node=False, default=30.0)
    # The longest clip's frames rounded up to the bucket (or `pad_to`): the horizon of a rollout
    # over whole clips and the T of `clip_frames`'s [B, T] view.
    max_length: int = struct.field(pytree_node=False, default=0)

    @property
    def num_clips(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_frames(self) -> int:
        """Frames stored, F (the motion's frames plus the bucket padding)."""
        return int(self.qpos.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes of all arrays (what the library occupies on its device)."""
        return int(sum(x.nbytes for x in jax.tree_util.tree_leaves(self)))

    def durations(self) -> jax.Array:
        """Seconds from first to last valid frame, [N]."""
        return (self.lengths - 1).astype(jnp.float32) / self.fps


def bucket_length(num_frames: int, bucket: int) -> int:
    """Smallest multiple of `bucket` that holds `num_frames`."""
    return int(-(-num_frames // bucket) * bucket)


def bucket_total(num_frames: int, bucket: int) -> int:
    """The stored frame count for `num_frames` frames of motion: a geometric bucket.

    In units of u = ceil(num_frames / bucket) buckets, the count is rounded up to a multiple of
    2^max(0, bits(u) - 5), i.e. to one of 16 steps per doubling: exact multiples of `bucket` up to
    32 buckets, then at most 1/16 more than the motion. Why geometric: a fixed step small enough
    for little waste on a short library would change with every clip added to a large one (each
    change a recompile), and one large enough for stable shapes on a large library would double a
    small one.
    """
    u = -(-int(num_frames) // int(bucket))
    step = 1 << max(0, u.bit_length() - 5)
    return int(-(-u // step) * step * bucket)


def build_library(clips: Sequence[Clip], fps: float | None = None, bucket: int = 64,
                  weights: Sequence[float] | None = None, offsets=REST_OFFSETS,
                  pad_to: int | None = None, pad_total_to: int | None = None) -> MotionLibrary:
    """Concatenate clips into a flat `MotionLibrary`.

    Args:
      clips: clips to include; all are resampled to `fps` (default: the first clip's fps).
      bucket: `max_length` is a multiple of this many frames, and the stored frame count F a
        geometric bucket of it (`bucket_total`).
      weights: sampling weights per clip (default: proportional to duration).
      pad_to: force `max_length` (>= every clip's length), e.g. to share shapes across runs.
      pad_total_to: force F (>= the sum of the clips' lengths), e.g. to share shapes across runs.
    Returns:
      The library: F = `bucket_total(max(sum of lengths, max_length))` unless `pad_total_to`; F is
      at least `max_length` so that one-clip libraries of one `pad_to` (adaptation's, stacked per
      slot) have one shape.

    Example:
      lib = build_library([walk, run], fps=30.0)
      frame = sample(lib, jnp.array([0, 1]), jnp.array([0.5, 1.2]))  # Frame of [2, ...] arrays
    """
    if not clips:
        raise ValueError("build_library: no clips given")
    fps = float(fps or clips[0].fps)

    prepared = [c if abs(c.fps - fps) < 1e-9 else resample(c, fps) for c in clips]
    lengths = np.array([c.num_frames for c in prepared], dtype=np.int32)
    max_length = bucket_length(int(lengths.max()), bucket)
    if pad_to is not None:
        if pad_to < lengths.max():
            raise ValueError(f"build_library: pad_to={pad_to} is shorter than the longest clip "
                             f"({lengths.max()} frames)")
        max_length = int(pad_to)
    starts = np.concatenate([[0], np.cumsum(lengths[:-1], dtype=np.int64)])
    total = int(lengths.sum(dtype=np.int64))
    F = bucket_total(max(total, max_length), bucket)
    if pad_total_to is not None:
        if pad_total_to < total:
            raise ValueError(f"build_library: pad_total_to={pad_total_to} is fewer frames than the "
                             f"clips hold ({total})")
        F = int(pad_total_to)
    if F >= 2 ** 31:
        raise ValueError(f"build_library: {F} frames do not fit int32 frame indices")

    # All clips' kinematics in fixed chunks of frames (one compiled program whatever the clips),
    # written into arrays allocated once: no second copy of the whole motion.
    flat = {k: np.empty((F,) + _FRAME_SHAPES[k], np.float32) for k in FIELDS}
    concatenated_kinematics(np.concatenate([np.asarray(c.root_pos, np.float32) for c in prepared]),
                            np.concatenate([np.asarray(c.local_rot, np.float32) for c in prepared]),
                            lengths, fps, offsets, out=flat)
    # Frames past the last clip hold still: its last frame, zero velocity.
    for k in FIELDS:
        flat[k][total:] = 0.0 if k in VELOCITY_FIELDS else flat[k][total - 1]
    if weights is None:
        w = (lengths - 1).astype(np.float64)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != lengths.shape or np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
            raise ValueError(f"build_library: weights must be {len(clips)} non-negative numbers "
                             f"with a positive sum, got {weights}")
    w = w / w.sum()
    return MotionLibrary(
        **{k: jnp.asarray(v) for k, v in flat.items()},
        starts=jnp.asarray(starts, dtype=jnp.int32), lengths=jnp.asarray(lengths),
        weights=jnp.asarray(w, dtype=jnp.float32), fps=fps, max_length=max_length)


def sample(lib: MotionLibrary, ids, times) -> Frame:
    """Reference frames of clips `ids` at `times` seconds (any matching shapes), interpolated.

    Times are clamped to each clip's valid range, so a read never reaches a neighbouring clip's
    frames. Positions and velocities are interpolated linearly, rotations by slerp, hinge angles
    along the shorter arc.
    """
    ids = jnp.asarray(ids, dtype=jnp.int32)
    times = jnp.asarray(times, dtype=jnp.float32)
    last = (lib.lengths[ids] - 1).astype(jnp.float32)
    f = jnp.clip(times * lib.fps, 0.0, last)
    i0 = jnp.floor(f).astype(jnp.int32)
    i1 = jnp.minimum(i0 + 1, last.astype(jnp.int32))
    a = f - i0.astype(jnp.float32)
    start = lib.starts[ids]
    j0, j1 = start + i0, start + i1  # rows of the flat arrays

    def lerp(x):
        x0, x1 = x[j0], x[j1]
        w = a.reshape(a.shape + (1,) * (x0.ndim - a.ndim))
        return x0 + w * (x1 - x0)

    rot0, rot1 = lib.joint_rot[j0], lib.joint_rot[j1]
    joint_rot = R.slerp(rot0, rot1, jnp.broadcast_to(a[..., None], rot0.shape[:-1]))
    q0, q1 = lib.qpos[j0], lib.qpos[j1]
    w = a[..., None]
    root_quat = R.slerp(q0[..., 3:7], q1[..., 3:7], a)
    hinges = q0[..., 7:] + w * R.wrap_angle(q1[..., 7:] - q0[..., 7:])
    qpos = jnp.concatenate([q0[..., :3] + w * (q1[..., :3] - q0[..., :3]), root_quat,
                            R.wrap_angle(hinges)], axis=-1)
    return Frame(joint_pos=lerp(lib.joint_pos), joint_rot=joint_rot,
                 joint_linvel=lerp(lib.joint_linvel), joint_angvel=lerp(lib.joint_angvel),
                 qpos=qpos, qvel=lerp(lib.qvel))


def clip_frames(lib: MotionLibrary, field: str, ids, num_frames: int) -> jax.Array:
    """Whole clips as a padded view: `field`'s frames 0..num_frames-1 of clips `ids` [B],
    [B, num_frames, ...] (traceable; `num_frames` static, e.g. `lib.max_length`).

    Frames past a clip's end repeat its last frame, velocities (`VELOCITY_FIELDS`) are zero there:
    the layout the library had when it stored clips padded, which evaluation over whole clips
    compares rollouts with.
    """
    if field not in FIELDS:
        raise ValueError(f"clip_frames: field must be one of {FIELDS}, got {field!r}")
    ids = jnp.asarray(ids, dtype=jnp.int32)
    t = jnp.arange(int(num_frames), dtype=jnp.int32)
    n = lib.lengths[ids][:, None]
    x = getattr(lib, field)[lib.starts[ids][:, None] + jnp.minimum(t, n - 1)]
    if field in VELOCITY_FIELDS:
        valid = (t < n).reshape((t < n).shape + (1,) * (x.ndim - 2))
        x = jnp.where(valid, x, jnp.zeros((), x.dtype))
    return x


def sample_clip_ids(lib: MotionLibrary, rng, shape=()) -> jax.Array:
    """Clip ids drawn by the library's weights."""
    return jax.random.choice(rng, lib.num_clips, shape=shape, p=lib.weights)


def sample_times(lib: MotionLibrary, rng, ids) -> jax.Array:
    """Uniform random start times within each clip (seconds), leaving the last frame out."""
    u = jax.random.uniform(rng, jnp.shape(ids))
    return u * jnp.maximum(lib.durations()[ids] - 1.0 / lib.fps, 0.0)
