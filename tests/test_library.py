"""Motion library: padding, bucketing and interpolated sampling under jit/vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import clip_kinematics
from mjxrestore.motion.library import build_library, sample, sample_clip_ids, sample_times


def smooth_clip(T, seed, fps=30.0):
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / fps
    aa = 0.4 * np.sin(2.0 * t + rng.uniform(0, 6, size=(1, 24, 3)))
    root = np.stack([np.arange(T) / fps, np.zeros(T), 0.9 + 0.05 * np.sin(np.arange(T) / 5)], -1)
    return Clip(fps, root, np.asarray(R.axis_angle_to_quat(aa)), meta={"name": f"c{seed}"})


@pytest.fixture(scope="module")
def lib():
    return build_library([smooth_clip(40, 0), smooth_clip(70, 1)], bucket=32)


def test_padding_and_bucketing(lib):
    assert lib.padded_length == 96 and lib.lengths.tolist() == [40, 70]
    # Padded frames repeat the last valid frame with zero velocity.
    np.testing.assert_array_equal(lib.qpos[0, 39], lib.qpos[0, 95])
    assert float(jnp.abs(lib.qvel[0, 40:]).max()) == 0.0
    # Default weights are proportional to duration.
    np.testing.assert_allclose(lib.weights, np.array([39, 69]) / 108, rtol=1e-6)


def test_sample_at_frames_equals_kinematics(lib):
    kin = clip_kinematics(smooth_clip(70, 1))
    frames = jnp.array([0, 5, 69])
    f = sample(lib, jnp.ones(3, jnp.int32), frames / lib.fps)
    np.testing.assert_allclose(f.joint_pos, kin["joint_pos"][frames], atol=1e-5)
    np.testing.assert_allclose(f.qpos, kin["qpos"][frames], atol=1e-5)
    np.testing.assert_allclose(f.qvel, kin["qvel"][frames], atol=1e-4)


def test_sample_interpolates_between_frames(lib):
    f = sample(lib, 1, 10.5 / lib.fps)
    np.testing.assert_allclose(f.joint_pos, 0.5 * (lib.joint_pos[1, 10] + lib.joint_pos[1, 11]),
                               atol=1e-6)
    mid = R.slerp(lib.joint_rot[1, 10], lib.joint_rot[1, 11], 0.5)
    assert float(jnp.max(R.quat_angle_between(f.joint_rot, mid))) < 1e-5


def test_times_clamp_to_the_valid_range(lib):
    f = sample(lib, 0, 100.0)
    np.testing.assert_allclose(f.joint_pos, lib.joint_pos[0, 39], atol=1e-6)
    f = sample(lib, 0, -1.0)
    np.testing.assert_allclose(f.joint_pos, lib.joint_pos[0, 0], atol=1e-6)


def test_jit_vmap_and_no_recompile_for_same_bucket(lib):
    fn = jax.jit(jax.vmap(sample, in_axes=(None, 0, 0)))
    ids = jnp.array([0, 1, 1])
    times = jnp.array([0.3, 1.0, 2.2])
    out = fn(lib, ids, times)
    direct = sample(lib, ids, times)
    np.testing.assert_allclose(out.qpos, direct.qpos, atol=1e-6)
    # Another library with different clip lengths in the same bucket reuses the compiled function.
    lib2 = build_library([smooth_clip(50, 3), smooth_clip(90, 4)], bucket=32)
    assert lib2.padded_length == lib.padded_length
    n = fn._cache_size()
    fn(lib2, ids, times)
    assert fn._cache_size() == n


def test_random_ids_and_times_follow_weights_and_ranges(lib):
    ids = sample_clip_ids(lib, jax.random.PRNGKey(0), (4000,))
    share = float(jnp.mean(ids == 1))
    assert abs(share - 69 / 108) < 0.03
    t = sample_times(lib, jax.random.PRNGKey(1), ids)
    assert float(jnp.min(t)) >= 0.0
    assert bool(jnp.all(t <= lib.durations()[ids]))


def test_bad_weights_and_pad_to():
    clips = [smooth_clip(20, 0), smooth_clip(30, 1)]
    with pytest.raises(ValueError, match="weights"):
        build_library(clips, weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="pad_to"):
        build_library(clips, pad_to=10)
    assert build_library(clips, pad_to=128).padded_length == 128
