"""Motion library: the flat layout, bucketing, interpolated sampling under jit/vmap, and the padded
view evaluation reads."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import clip_kinematics, concatenated_kinematics
from mjxrestore.motion.library import (FIELDS, VELOCITY_FIELDS, bucket_total, build_library,
                                       clip_frames, sample, sample_clip_ids, sample_times)

FRAME_BYTES = 4 * (24 * 3 + 24 * 4 + 24 * 3 + 24 * 3 + 76 + 75)  # 1,852: one frame of every field


def smooth_clip(T, seed, fps=30.0, shift=0.0):
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / fps
    aa = 0.4 * np.sin(2.0 * t + rng.uniform(0, 6, size=(1, 24, 3)))
    root = np.stack([shift + np.arange(T) / fps, np.zeros(T),
                     0.9 + 0.05 * np.sin(np.arange(T) / 5)], -1)
    return Clip(fps, root, np.asarray(R.axis_angle_to_quat(aa)), meta={"name": f"c{seed}"})


def old_padded(kins, T):
    """The layout the library had before it went flat: every clip's kinematics (dicts of [n, ...]
    arrays) padded to T frames by repeating its last frame, velocities zero past its end
    ([N, T, ...])."""
    out = {k: [] for k in FIELDS}
    for kin in kins:
        n = kin["qpos"].shape[0]
        for k in FIELDS:
            x = np.asarray(kin[k])
            pad = np.zeros_like(x[-1:]) if k in VELOCITY_FIELDS else x[-1:]
            out[k].append(np.concatenate([x, np.repeat(pad, T - n, axis=0)]))
    return {k: np.stack(v).astype(np.float32) for k, v in out.items()}


def rows_of(lib, i):
    """Clip i's frames of every field, cut from the flat arrays."""
    s, n = int(lib.starts[i]), int(lib.lengths[i])
    return {k: np.asarray(getattr(lib, k)[s:s + n]) for k in FIELDS}


# Float32 rounding: `clip_kinematics` itself differs this much between two padded lengths of
# one clip (XLA's code for another shape), and a velocity is a position difference x 30 fps.
ATOL = {"joint_pos": 2e-6, "joint_rot": 1e-6, "qpos": 1e-6, "joint_linvel": 1e-4,
        "joint_angvel": 1e-4, "qvel": 1e-4}


def np_slerp(q0, q1, t):
    """Slerp written out: the shorter arc (q1 negated when the dot product is negative)."""
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    s = np.sin(theta)
    return (np.sin((1 - t) * theta) * q0 + np.sin(t * theta) * q1) / s


@pytest.fixture(scope="module")
def clips():
    return [smooth_clip(40, 0), smooth_clip(70, 1)]


@pytest.fixture(scope="module")
def lib(clips):
    return build_library(clips, bucket=32)


def test_flat_layout_and_bucketing(lib):
    # 40 + 70 = 110 frames of motion in 128 rows (4 buckets of 32); the longest clip's 70 frames
    # bucket to a 96-frame evaluation horizon.
    assert lib.lengths.tolist() == [40, 70] and lib.starts.tolist() == [0, 40]
    assert lib.num_frames == 128 and lib.max_length == 96 and lib.num_clips == 2
    assert lib.qpos.shape == (128, 76) and lib.joint_rot.shape == (128, 24, 4)
    # Rows past the motion hold the last clip's last frame, with zero velocity.
    np.testing.assert_array_equal(lib.qpos[109], lib.qpos[127])
    assert float(jnp.abs(lib.qvel[110:]).max()) == 0.0
    assert float(jnp.abs(lib.qvel[100:110]).max()) > 0.0
    # Default weights are proportional to duration.
    np.testing.assert_allclose(lib.weights, np.array([39, 69]) / 108, rtol=1e-6)


def test_sample_at_frames_equals_kinematics(lib):
    kin = clip_kinematics(smooth_clip(70, 1))
    frames = jnp.array([0, 5, 69])
    f = sample(lib, jnp.ones(3, jnp.int32), frames / lib.fps)
    np.testing.assert_allclose(f.joint_pos, kin["joint_pos"][frames], atol=1e-5)
    np.testing.assert_allclose(f.qpos, kin["qpos"][frames], atol=1e-5)
    np.testing.assert_allclose(f.qvel, kin["qvel"][frames], atol=1e-4)


def test_interpolation_in_the_second_clip_is_the_hand_computed_lerp_and_slerp(lib):
    """Clip 1 starts at row 40: time 10.25 frames reads rows 50 and 51 with weight a = 1/4."""
    f = sample(lib, 1, 10.25 / lib.fps)
    x = {k: np.asarray(getattr(lib, k)[50:52], np.float64) for k in FIELDS}
    a = 0.25
    for k in ("joint_pos", "joint_linvel", "joint_angvel", "qvel"):
        np.testing.assert_allclose(getattr(f, k), x[k][0] + a * (x[k][1] - x[k][0]), atol=1e-6)
    np.testing.assert_allclose(f.joint_rot, np_slerp(x["joint_rot"][0], x["joint_rot"][1], a),
                               atol=1e-6)
    q0, q1 = x["qpos"]
    np.testing.assert_allclose(f.qpos[:3], q0[:3] + a * (q1[:3] - q0[:3]), atol=1e-6)
    np.testing.assert_allclose(f.qpos[3:7], np_slerp(q0[3:7], q1[3:7], a), atol=1e-6)
    d = (q1[7:] - q0[7:] + np.pi) % (2 * np.pi) - np.pi  # hinges along the shorter arc
    np.testing.assert_allclose(np.angle(np.exp(1j * (np.asarray(f.qpos[7:]) - (q0[7:] + a * d)))),
                               0.0, atol=1e-5)


def test_hinges_take_the_shorter_arc_across_pi():
    """A hinge going from 3.1 to -3.1 rad turns 0.083 rad through pi, not 6.2 rad back through 0."""
    c = smooth_clip(20, 5)
    lib = build_library([smooth_clip(20, 4), c], bucket=32)
    q = np.asarray(lib.qpos).copy()
    s = int(lib.starts[1])
    q[s + 3, 7], q[s + 4, 7] = 3.1, -3.1
    lib = lib.replace(qpos=jnp.asarray(q))
    h = float(sample(lib, 1, 3.5 / lib.fps).qpos[7])
    assert abs(abs(h) - np.pi) < 1e-4, h


def test_a_clips_last_frame_never_reads_the_next_clips_first():
    """Two clips 100 m apart laid end to end: reads at and past clip 0's end give clip 0's last
    frame, reads before clip 1's start give its first frame."""
    a, b = smooth_clip(33, 0), smooth_clip(45, 1, shift=100.0)
    lib = build_library([a, b], bucket=32)
    ka, kb = rows_of(lib, 0), rows_of(lib, 1)
    assert float(lib.qpos[33, 0]) > 99.0 and float(lib.qpos[32, 0]) < 2.0  # the seam
    # Clip 0's velocities come from its own frames: 1 m/s forward, not the 3,000 m/s of a
    # difference across the 100-m seam.
    np.testing.assert_allclose(lib.qvel[:33, 0], 1.0, atol=1e-3)
    end = (a.num_frames - 1) / lib.fps
    f = sample(lib, jnp.zeros(4, jnp.int32), jnp.array([end, end + 0.4 / lib.fps, end + 1.0,
                                                         1e4]))
    for k in FIELDS:
        np.testing.assert_allclose(getattr(f, k), np.broadcast_to(ka[k][-1], getattr(f, k).shape),
                                   atol=2e-6, err_msg=k)
    # Just before the end: between clip 0's last two frames, nowhere near clip 1.
    f = sample(lib, 0, end - 0.5 / lib.fps)
    np.testing.assert_allclose(f.joint_pos, 0.5 * (ka["joint_pos"][-2] + ka["joint_pos"][-1]),
                               atol=1e-6)
    f = sample(lib, jnp.ones(2, jnp.int32), jnp.array([-1.0, 0.0]))
    np.testing.assert_allclose(f.qpos, np.broadcast_to(kb["qpos"][0], (2, 76)), atol=1e-5)
    # The padded view likewise holds clip 0 at its last frame.
    v = clip_frames(lib, "qpos", jnp.array([0]), lib.max_length)[0]
    assert float(jnp.max(v[:, 0])) < 2.0


def test_times_clamp_to_the_valid_range(lib):
    f = sample(lib, 0, 100.0)
    np.testing.assert_allclose(f.joint_pos, lib.joint_pos[39], atol=1e-6)
    f = sample(lib, 1, -1.0)
    np.testing.assert_allclose(f.joint_pos, lib.joint_pos[40], atol=1e-6)


def test_memory_is_the_motion_not_clips_times_the_longest():
    """One 20-s clip among nine 1-s ones: padded, 10 x 608 frames; flat, the 870 frames of motion
    in 896 rows, and the bytes are those rows' and three [N] vectors'."""
    clips = [smooth_clip(30, i) for i in range(9)] + [smooth_clip(600, 9)]
    lib = build_library(clips, bucket=32)
    assert lib.num_frames == bucket_total(870, 32) == 896
    assert lib.max_length == 608 and lib.num_frames < 10 * lib.max_length / 6
    assert lib.nbytes == 896 * FRAME_BYTES + 3 * 4 * 10


def test_bucket_total_is_geometric_and_wastes_under_a_sixteenth():
    assert bucket_total(110, 32) == 128
    assert bucket_total(31 * 64 + 1, 64) == 32 * 64  # up to 32 buckets: multiples of the bucket
    assert bucket_total(33 * 64, 64) == 34 * 64  # then steps of 2, 4, ... buckets
    assert bucket_total(4_320_000, 64) == 17 * 2 ** 18  # 40 h at 30 fps: 3.2 % padding
    for n in [1, 63, 64, 65, 1000, 2047, 2049, 10 ** 5 + 7, 4_320_000, 10 ** 7]:
        b = bucket_total(n, 64)
        assert b >= n and b % 64 == 0 and (b - n) < max(64, n / 16), n
        assert bucket_total(b, 64) == b  # a bucket is its own bucket
    # Few buckets: the totals 1..1M frames fall into 16 per doubling.
    assert len({bucket_total(n, 64) for n in range(1, 10 ** 6, 97)}) < 16 * 20


def test_jit_vmap_and_no_recompile_for_same_buckets(lib):
    fn = jax.jit(jax.vmap(sample, in_axes=(None, 0, 0)))
    ids = jnp.array([0, 1, 1])
    times = jnp.array([0.3, 1.0, 2.2])
    out = fn(lib, ids, times)
    direct = sample(lib, ids, times)
    np.testing.assert_allclose(out.qpos, direct.qpos, atol=1e-6)
    # Other clips whose total (120 frames) and longest clip (90) fall in the same buckets: the same
    # tree of the same shapes, and the compiled function is reused.
    lib2 = build_library([smooth_clip(30, 3), smooth_clip(90, 4)], bucket=32)
    shapes = lambda t: jax.tree_util.tree_map(jnp.shape, t)  # noqa: E731
    assert jax.tree_util.tree_structure(lib2) == jax.tree_util.tree_structure(lib)
    assert shapes(lib2) == shapes(lib)
    n = fn._cache_size()
    fn(lib2, ids, times)
    assert fn._cache_size() == n


def test_one_clip_libraries_of_one_pad_to_share_a_shape():
    """Adaptation builds one library per clip with pad_to=L and stacks them per slot."""
    a = build_library([smooth_clip(40, 0)], pad_to=128)
    b = build_library([smooth_clip(100, 1)], pad_to=128)
    assert a.max_length == b.max_length == 128 and a.num_frames == b.num_frames == 128
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), a, b)
    assert stacked.qpos.shape == (2, 128, 76) and stacked.max_length == 128


def test_clip_frames_equals_the_old_padded_arrays(clips, lib):
    """The padded view is exactly the old padded layout of the library's own frames, and those
    frames are each clip's `clip_kinematics` to float32 rounding."""
    ids = jnp.array([0, 1])
    old = old_padded([rows_of(lib, i) for i in range(2)], lib.max_length)
    for k in FIELDS:
        np.testing.assert_array_equal(clip_frames(lib, k, ids, lib.max_length), old[k],
                                      err_msg=k)
    per_clip = old_padded([clip_kinematics(c) for c in clips], lib.max_length)
    for k in FIELDS:
        np.testing.assert_allclose(old[k], per_clip[k], atol=ATOL[k], rtol=0, err_msg=k)
    # Any subset and order, and under jit with the frame count static.
    view = jax.jit(clip_frames, static_argnums=(1, 3))(lib, "qvel", jnp.array([1, 1, 0]), 80)
    np.testing.assert_array_equal(view, old["qvel"][[1, 1, 0], :80])
    with pytest.raises(ValueError, match="field"):
        clip_frames(lib, "lengths", ids, 4)


def test_concatenated_kinematics_is_each_clips_across_chunk_edges():
    """Clips of 7, 2, 30 and 9 frames in chunks of 8 frames: clips span chunks, and clip 1's last
    frame is row 8, a chunk's first. Every clip's kinematics equal its own `clip_kinematics`,
    and a last frame's velocities repeat the frame before it, never reaching the next clip."""
    clips = [smooth_clip(7, 0), smooth_clip(2, 1), smooth_clip(30, 2, shift=50.0),
             smooth_clip(9, 3)]
    n = [c.num_frames for c in clips]
    root = np.concatenate([c.root_pos for c in clips]).astype(np.float32)
    rot = np.concatenate([c.local_rot for c in clips]).astype(np.float32)
    kin = concatenated_kinematics(root, rot, n, 30.0, chunk=8)
    s = np.concatenate([[0], np.cumsum(n)])
    for i, c in enumerate(clips):
        want = clip_kinematics(c)
        for k in FIELDS:
            got = kin[k][s[i]:s[i + 1]]
            np.testing.assert_allclose(got, want[k], atol=ATOL[k], rtol=0, err_msg=f"{i} {k}")
            if k in VELOCITY_FIELDS:
                np.testing.assert_array_equal(got[-1], got[-2], err_msg=f"{i} {k}")
    with pytest.raises(ValueError, match=">= 2"):
        concatenated_kinematics(root[:1], rot[:1], [1], 30.0)


def test_random_ids_and_times_follow_weights_and_ranges(lib):
    ids = sample_clip_ids(lib, jax.random.PRNGKey(0), (4000,))
    share = float(jnp.mean(ids == 1))
    assert abs(share - 69 / 108) < 0.03
    t = sample_times(lib, jax.random.PRNGKey(1), ids)
    assert float(jnp.min(t)) >= 0.0
    assert bool(jnp.all(t <= lib.durations()[ids]))


def test_bad_weights_and_padding():
    clips = [smooth_clip(20, 0), smooth_clip(30, 1)]
    with pytest.raises(ValueError, match="weights"):
        build_library(clips, weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="pad_to"):
        build_library(clips, pad_to=10)
    with pytest.raises(ValueError, match="pad_total_to"):
        build_library(clips, pad_total_to=49)
    lib = build_library(clips, pad_to=128)
    assert lib.max_length == 128 and lib.num_frames == 128
    lib = build_library(clips, pad_total_to=50)
    assert lib.num_frames == 50 and lib.max_length == 64
