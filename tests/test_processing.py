"""Resampling, ground alignment and mirroring, checked against hand-derived values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import processing as P
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import forward_kinematics

AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8], [0.0, 0.0, 1.0]])


def _spin(times, omega=2.0):
    """Joint j spins about AXES[j % 3] at omega * (1 + j / 24) rad/s; root moves linearly."""
    t = np.asarray(times, dtype=np.float64)
    rates = omega * (1.0 + np.arange(24) / 24.0)
    aa = (t[:, None, None] * rates[None, :, None]) * AXES[np.arange(24) % 3][None]
    local = np.asarray(R.axis_angle_to_quat(aa), dtype=np.float32)
    root = np.stack([0.5 * t, -0.2 * t, 0.9 + 0.1 * t], axis=-1)
    return root, local


def _project(K, Rc, tc, x):
    """Pixel coordinates [T, J, 2] of world points x [T, J, 3]."""
    xc = np.einsum("tij,tkj->tki", Rc, x) + tc[:, None, :]
    uv = np.einsum("ij,tkj->tki", K, xc)
    return uv[..., :2] / uv[..., 2:]


def test_resample_constant_angular_velocity_matches_analytic():
    src = np.arange(31) / 30.0  # 1 s at 30 fps
    root, local = _spin(src)
    out_pos, out_rot = P.resample_times(root, local, src, 50.0)
    assert out_rot.shape == (51, 24, 4) and out_pos.shape == (51, 3)  # 0 .. 1 s inclusive
    want_pos, want_rot = _spin(np.arange(51) / 50.0)
    np.testing.assert_allclose(out_pos, want_pos, atol=1e-5)  # linear motion: lerp is exact
    err = np.asarray(R.quat_angle_between(out_rot, want_rot))
    assert err.max() < 2e-3  # slerp of a constant-rate rotation is exact up to float32


def test_resample_nonuniform_times_hand_values():
    # Frames at 0, 0.1, 0.3 s; 10 fps output -> t = 0, .1, .2, .3; t = .2 is halfway in [.1, .3].
    src = np.array([0.0, 0.1, 0.3]) + 5.0  # absolute offset is ignored
    root = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 2.0, 0.0]])
    angles = np.array([0.0, 0.4, 1.0])
    local = np.tile(np.asarray(R.quat_from_axis(2, angles))[:, None], (1, 24, 1))
    out_pos, out_rot = P.resample_times(root, local, src, 10.0)
    np.testing.assert_allclose(out_pos, [[0, 0, 0], [1, 0, 0], [2, 1, 0], [3, 2, 0]], atol=1e-6)
    got = np.asarray(R.quat_to_axis_angle(out_rot[:, 5]))[:, 2]
    np.testing.assert_allclose(got, [0.0, 0.4, 0.7, 1.0], atol=1e-5)


def test_resample_slerp_takes_shortest_arc():
    # q and -q are the same rotation: the halfway sample must be a 0.1 rad turn, not ~pi.
    q0 = np.asarray(R.quat_from_axis(0, 0.0))
    q1 = -np.asarray(R.quat_from_axis(0, 0.2))
    local = np.stack([np.tile(q0, (24, 1)), np.tile(q1, (24, 1))])
    _, out = P.resample_times(np.zeros((2, 3)), local, np.array([0.0, 1.0]), 2.0)
    np.testing.assert_allclose(np.asarray(R.quat_angle(out[1])), 0.1, atol=1e-5)


def test_resample_times_rejects_bad_input():
    root, local = _spin(np.arange(4) / 10.0)
    with pytest.raises(ValueError, match="src_times.*increasing"):
        P.resample_times(root, local, np.array([0.0, 0.1, 0.1, 0.2]), 30.0)
    with pytest.raises(ValueError, match="fps"):
        P.resample_times(root, local, np.arange(4) / 10.0, 0.0)
    with pytest.raises(ValueError, match="same number of frames"):
        P.resample_times(root[:3], local, np.arange(4) / 10.0, 30.0)


def test_resample_clip_extras_and_meta():
    T = 21  # 1 s at 20 fps -> 41 frames at 40 fps
    src = np.arange(T) / 20.0
    root, local = _spin(src)
    cam_R = np.asarray(R.quat_to_matrix(R.quat_from_axis(1, 0.5 * src)))  # 0.5 rad/s yaw
    cam_t = np.stack([src, 2 * src, 3.0 + 0 * src], -1)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    flags = (np.arange(T) % 2).astype(np.int32)
    clip = Clip(20.0, root, local, extras=dict(cam_R=cam_R, cam_t=cam_t, cam_K=K, flags=flags))
    out = P.resample(clip, 40.0)
    assert out.fps == 40.0 and out.num_frames == 41 and out.meta["resampled_from_fps"] == 20.0
    t = np.arange(41) / 40.0
    np.testing.assert_allclose(out.extras["cam_R"],
                               np.asarray(R.quat_to_matrix(R.quat_from_axis(1, 0.5 * t))),
                               atol=1e-5)
    np.testing.assert_allclose(out.extras["cam_t"], np.stack([t, 2 * t, 3.0 + 0 * t], -1),
                               atol=1e-6)
    np.testing.assert_array_equal(out.extras["cam_K"], K)
    # Nearest source frame: output frame 2k is source k, 2k+1 is halfway -> the later frame.
    np.testing.assert_array_equal(out.extras["flags"][::2], flags)
    np.testing.assert_array_equal(out.extras["flags"][1::2], flags[1:])
    # Downsampling back to 20 fps recovers the source samples.
    back = P.resample(out, 20.0)
    assert back.num_frames == T and back.meta["resampled_from_fps"] == 20.0
    np.testing.assert_allclose(back.root_pos, root, atol=1e-5)
    assert np.asarray(R.quat_angle_between(back.local_rot, local)).max() < 2e-3


def _standing(T=20, root_z=1.5):
    local = np.tile(np.array([1.0, 0, 0, 0], np.float32), (T, 24, 1))
    root = np.tile(np.array([0.3, -0.1, root_z], np.float32), (T, 1))
    return Clip(30.0, root, local)


def test_ground_align_rest_pose_hand_value():
    # Rest pose: ankle z = -(0.09 + 0.38 + 0.40) = -0.87 below the pelvis, sole 0.08 lower;
    # toe z = -0.87 - 0.055, toe box bottom 0.025 lower: both at -0.95 -> pelvis at 0.95.
    out = P.ground_align(_standing())
    np.testing.assert_allclose(out.root_pos[:, 2], 0.95, atol=1e-6)
    np.testing.assert_allclose(out.root_pos[:, :2], _standing().root_pos[:, :2])
    assert out.meta["ground_shift"] == pytest.approx(-0.55, abs=1e-6)
    assert S.Skeleton().rest_root_height() == pytest.approx(0.95)


def test_ground_align_percentile_ignores_outliers_min_does_not():
    clip = _standing(T=20)
    root = np.asarray(clip.root_pos).copy()
    root[7, 2] -= 0.2  # one bad frame dips 20 cm into the floor
    clip = clip.replace(root_pos=root)
    robust = P.ground_align(clip, percentile=10.0)
    np.testing.assert_allclose(np.delete(robust.root_pos[:, 2], 7), 0.95, atol=1e-6)
    strict = P.ground_align(clip, percentile=0.0)
    np.testing.assert_allclose(strict.root_pos[7, 2], 0.95, atol=1e-6)
    np.testing.assert_allclose(strict.root_pos[0, 2], 1.15, atol=1e-6)


def test_ground_align_toes_decide_on_tiptoe_and_camera_follows():
    # Both ankles plantar-flexed 90 deg about y (toes pointing down): the toe joint lies
    # 0.12 below the ankle and 0.055 behind it, so the lowest point is the toe box bottom at
    # ankle z - 0.12 - 0.025 = -0.87 - 0.145 = -1.015 -> pelvis at 1.015.
    clip = _standing(T=4)
    local = np.asarray(clip.local_rot).copy()
    q = np.asarray(R.quat_from_axis(1, np.pi / 2))
    local[:, [S.JOINT_INDEX["L_Ankle"], S.JOINT_INDEX["R_Ankle"]]] = q
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cam_R = np.tile(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), (4, 1, 1))  # looks along +x
    cam_t = np.tile(np.array([0.0, 1.0, 4.0]), (4, 1))
    clip = clip.replace(local_rot=local, extras=dict(cam_K=K, cam_R=cam_R, cam_t=cam_t))
    out = P.ground_align(clip, percentile=0.0)
    np.testing.assert_allclose(out.root_pos[:, 2], 1.015, atol=1e-6)
    before = np.asarray(forward_kinematics(clip.root_pos, clip.local_rot)[0])
    after = np.asarray(forward_kinematics(out.root_pos, out.local_rot)[0])
    np.testing.assert_allclose(_project(K, out.extras["cam_R"], out.extras["cam_t"], after),
                               _project(K, cam_R, cam_t, before), atol=1e-3)


def _random_clip(T=6, seed=0, extras=None):
    rng = np.random.default_rng(seed)
    local = np.asarray(R.axis_angle_to_quat(rng.normal(scale=0.6, size=(T, 24, 3))), np.float32)
    root = rng.normal(size=(T, 3)).astype(np.float32) + np.array([0, 0, 1], np.float32)
    return Clip(30.0, root, local, extras=extras)


def test_mirror_twice_is_identity():
    clip = _random_clip()
    twice = P.mirror(P.mirror(clip))
    np.testing.assert_array_equal(twice.root_pos, clip.root_pos)
    np.testing.assert_array_equal(twice.local_rot, clip.local_rot)
    assert twice.meta["mirrored"] == 0 and P.mirror(clip).meta["mirrored"] == 1


def test_mirror_fk_is_reflected_fk_with_sides_swapped():
    clip = _random_clip(seed=1)
    M = np.diag([1.0, -1.0, 1.0])
    pos, rot = forward_kinematics(clip.root_pos, clip.local_rot, S.REST_OFFSETS)
    m = P.mirror(clip)
    mpos, mrot = forward_kinematics(m.root_pos, m.local_rot, P.mirror_offsets(S.REST_OFFSETS))
    idx = list(S.MIRROR)
    np.testing.assert_allclose(mpos, np.asarray(pos)[:, idx] @ M.T, atol=1e-5)
    # Global rotations: M R M for the partner joint.
    Rm = np.asarray(R.quat_to_matrix(mrot))
    Ro = np.asarray(R.quat_to_matrix(rot))[:, idx]
    np.testing.assert_allclose(Rm, M @ Ro @ M, atol=1e-5)
    assert np.allclose(np.linalg.det(Rm), 1.0, atol=1e-5)


def test_mirror_symmetric_skeleton_and_hand_case():
    # A left/right symmetric skeleton is its own mirror.
    off = S.REST_OFFSETS.copy()
    for j, k in enumerate(S.MIRROR):
        if j < k:
            avg = 0.5 * (off[j] + off[k] * [1, -1, 1])
            off[j], off[k] = avg, avg * [1, -1, 1]
        elif j == k:
            off[j, 1] = 0.0
    np.testing.assert_allclose(P.mirror_offsets(off), off, atol=1e-12)
    # Left arm raised by +0.7 rad about x (hand goes up on the +y side) becomes the right arm
    # raised by -0.7 rad about x (hand up on the -y side), and a +0.3 rad yaw becomes -0.3.
    clip = _standing(T=2)
    local = np.asarray(clip.local_rot).copy()
    local[:, S.JOINT_INDEX["L_Shoulder"]] = np.asarray(R.quat_from_axis(0, 0.7))
    local[:, 0] = np.asarray(R.quat_from_axis(2, 0.3))
    m = P.mirror(clip.replace(local_rot=local))
    np.testing.assert_allclose(m.local_rot[0, S.JOINT_INDEX["R_Shoulder"]],
                               np.asarray(R.quat_from_axis(0, -0.7)), atol=1e-6)
    np.testing.assert_allclose(m.local_rot[0, S.JOINT_INDEX["L_Shoulder"]], [1, 0, 0, 0])
    np.testing.assert_allclose(m.local_rot[0, 0], np.asarray(R.quat_from_axis(2, -0.3)),
                               atol=1e-6)
    np.testing.assert_allclose(m.root_pos[0], [0.3, 0.1, 1.5])
    pos = np.asarray(forward_kinematics(m.root_pos, m.local_rot, off)[0])
    hand_r, hand_l = pos[0, S.JOINT_INDEX["R_Hand"]], pos[0, S.JOINT_INDEX["L_Hand"]]
    assert hand_r[2] > hand_l[2] + 0.2 and hand_r[1] < 0.0


def test_mirror_camera_sees_flipped_image():
    T = 3
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cam_R = np.asarray(R.quat_to_matrix(R.quat_mul(
        R.quat_from_axis(0, -np.pi / 2), R.quat_from_axis(1, -np.pi / 2 + 0.2))))
    cam_R = np.tile(cam_R, (T, 1, 1))
    cam_t = np.tile(np.array([0.1, 0.5, 4.0]), (T, 1))
    kp = np.zeros((T, 17, 2))
    clip = _random_clip(T=T, seed=3, extras=dict(cam_K=K, cam_R=cam_R, cam_t=cam_t, kp2d=kp))
    m = P.mirror(clip)
    assert "kp2d" not in m.extras and m.meta["mirror_dropped_extras"] == "kp2d"
    assert np.allclose(np.linalg.det(m.extras["cam_R"]), 1.0)
    pos = np.asarray(forward_kinematics(clip.root_pos, clip.local_rot)[0])
    mpos = np.asarray(forward_kinematics(m.root_pos, m.local_rot, P.mirror_offsets())[0])
    uv = _project(K, cam_R, cam_t, pos)[:, list(S.MIRROR)]
    muv = _project(K, m.extras["cam_R"], m.extras["cam_t"], mpos)
    # Flipped about the principal point: u' = 2 cx - u, v' = v.
    np.testing.assert_allclose(muv[..., 0], 2 * 320 - uv[..., 0], atol=1e-2)
    np.testing.assert_allclose(muv[..., 1], uv[..., 1], atol=1e-2)


def test_transform_world_moves_body_and_camera_together():
    T = 3
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cam_R = np.tile(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), (T, 1, 1))
    cam_t = np.tile(np.array([0.0, 1.0, 4.0]), (T, 1))
    clip = _random_clip(T=T, seed=4, extras=dict(cam_K=K, cam_R=cam_R, cam_t=cam_t))
    rot = np.asarray(R.quat_to_matrix(R.quat_from_axis(2, 0.7)))
    out = P.transform_world(clip, rot, [1.0, 2.0, 3.0])
    pos = np.asarray(forward_kinematics(clip.root_pos, clip.local_rot)[0])
    opos = np.asarray(forward_kinematics(out.root_pos, out.local_rot)[0])
    np.testing.assert_allclose(opos, pos @ rot.T + [1.0, 2.0, 3.0], atol=1e-5)
    np.testing.assert_allclose(_project(K, out.extras["cam_R"], out.extras["cam_t"], opos),
                               _project(K, cam_R, cam_t, pos), atol=1e-3)
    with pytest.raises(ValueError, match="rot"):
        P.transform_world(clip, np.diag([1.0, -1.0, 1.0]), np.zeros(3))


# --- host (numpy) quaternion twins agree with the JAX rotations ---------------------------------


def _random_quats(n, seed):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _same_rotation(a, b, atol):
    """Quaternions equal up to sign (q and -q are one rotation)."""
    d = np.abs(np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1))
    np.testing.assert_allclose(d, 1.0, atol=atol)


def test_host_quaternion_algebra_matches_jax():
    a, b = _random_quats(50, 10), _random_quats(50, 11)
    v = np.random.default_rng(12).normal(size=(50, 3))
    np.testing.assert_allclose(P.np_quat_mul(a, b), np.asarray(R.quat_mul(a, b)), atol=1e-6)
    np.testing.assert_allclose(P.np_quat_rotate(a, v), np.asarray(R.quat_rotate(a, v)), atol=1e-5)
    np.testing.assert_allclose(P.np_quat_conj(a), np.asarray(R.quat_conj(a)), atol=0)
    np.testing.assert_allclose(P.np_quat_to_matrix(a), np.asarray(R.quat_to_matrix(a)), atol=1e-6)
    t = np.random.default_rng(13).uniform(size=50)
    np.testing.assert_allclose(P.np_slerp(a, b, t), np.asarray(R.slerp(a, b, t)), atol=1e-5)
    u = np.random.default_rng(14).normal(size=(50, 3))
    qb = P.np_quat_between_vectors(u, v)
    _same_rotation(qb, np.asarray(R.quat_between_vectors(u, v)), 1e-6)
    np.testing.assert_allclose(P.np_quat_rotate(qb, u / np.linalg.norm(u, axis=-1)[:, None]),
                               v / np.linalg.norm(v, axis=-1)[:, None], atol=1e-12)
    # Opposite vectors: a half turn (w = 0) that still maps u onto -u.
    qo = P.np_quat_between_vectors(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]))
    assert abs(qo[0]) < 1e-12
    np.testing.assert_allclose(P.np_quat_rotate(qo, np.array([1.0, 0, 0])), [-1, 0, 0],
                               atol=1e-12)


def test_host_matrix_to_quat_every_branch():
    # Half turns about x, y, z and a generic axis make each of the four candidates the largest;
    # w >= 0 as in rotations.matrix_to_quat.
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0.6, 0.0, 0.8]])
    aa = np.concatenate([axes * (np.pi - 1e-3), axes * 0.3, _random_quats(20, 15)[:, 1:] * 2.0])
    q = np.asarray(R.axis_angle_to_quat(aa), np.float64)
    m = np.asarray(R.quat_to_matrix(q), np.float64)
    got = P.np_matrix_to_quat(m)
    assert np.all(got[:, 0] >= 0.0)
    _same_rotation(got, q, 1e-6)
    np.testing.assert_allclose(P.np_quat_to_matrix(got), m, atol=1e-6)
    np.testing.assert_allclose(got, np.asarray(R.matrix_to_quat(m)), atol=1e-5)


def test_host_joint_positions_match_forward_kinematics():
    clip = _random_clip(T=5, seed=6)
    want = np.asarray(forward_kinematics(clip.root_pos, clip.local_rot, S.REST_OFFSETS)[0])
    got = P.np_joint_positions(clip.root_pos, clip.local_rot, S.REST_OFFSETS)
    assert got.dtype == np.float64 and got.shape == (5, 24, 3)
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(P.lowest_sole_height(got),
                               np.asarray(P.lowest_sole_height(jnp.asarray(want))), atol=1e-5)
    assert isinstance(P.lowest_sole_height(got), np.ndarray)


def test_resample_times_host_and_jax_paths_agree():
    src = np.array([0.0, 0.07, 0.15, 0.31, 0.4])
    root, local = _spin(src, omega=5.0)
    host_pos, host_rot = P.resample_times(root, local, src, 30.0)
    jax_pos, jax_rot = P.resample_times(jnp.asarray(root), jnp.asarray(local), src, 30.0)
    assert isinstance(host_rot, np.ndarray) and host_rot.dtype == np.float32
    assert isinstance(jax_rot, jax.Array)
    np.testing.assert_allclose(host_pos, np.asarray(jax_pos), atol=1e-6)
    np.testing.assert_allclose(host_rot, np.asarray(jax_rot), atol=1e-5)
    # Jitted with the grid fixed by the host times (the JAX path is traceable).
    jit_rot = jax.jit(lambda r, q: P.resample_times(r, q, src, 30.0)[1])(root, local)
    np.testing.assert_allclose(np.asarray(jit_rot), host_rot, atol=1e-5)


def _angle_deg(q1, q2):
    """Rotation angle between unit quaternions [..., 4], degrees (from the chord, which keeps
    float32 precision where arccos of the dot product does not)."""
    q1, q2 = np.asarray(q1, np.float64), np.asarray(q2, np.float64)
    chord = np.minimum(np.linalg.norm(q1 - q2, axis=-1), np.linalg.norm(q1 + q2, axis=-1))
    return np.degrees(4.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)))


def test_smoothed_keeps_constant_rate_motion_up_to_its_edges():
    # Each joint turns at a constant rate about a fixed axis and the root moves on a line: the
    # point-reflected ends continue both, so smoothing changes nothing, first and last frames too.
    root, local = _spin(np.arange(31) / 30.0)
    clip = Clip(30.0, root, local, extras={"cam_K": np.eye(3)})
    out = P.smoothed(clip, 2.0 / 30.0)
    np.testing.assert_allclose(out.root_pos, root, atol=1e-5)
    assert _angle_deg(out.local_rot, local).max() < 1e-3
    assert out.meta["smoothed_sigma_s"] == pytest.approx(2.0 / 30.0)
    np.testing.assert_array_equal(out.extras["cam_K"], np.eye(3))


def test_smoothed_removes_frame_to_frame_jitter():
    # White jitter of 3 degrees per axis on a still pose: Gaussian weights of sigma 2 frames
    # keep sqrt(sum w^2) = (2 sqrt(pi) 2)^(-1/2) = 0.38 of its amplitude.
    rng = np.random.default_rng(0)
    T = 300
    base = np.asarray(R.axis_angle_to_quat(np.tile([[0.3, -0.2, 0.5]], (T, 24, 1))), np.float32)
    noise = np.asarray(R.axis_angle_to_quat(np.radians(3.0) * rng.standard_normal((T, 24, 3))))
    jittered = np.asarray(R.quat_mul(base, noise), np.float32)
    root = np.array([0.0, 0.0, 0.9]) + 0.01 * rng.standard_normal((T, 3))
    out = P.smoothed(Clip(30.0, root, jittered), 2.0 / 30.0)
    before, after = _angle_deg(jittered, base), _angle_deg(out.local_rot, base)
    assert 0.3 < np.sqrt(np.mean(after ** 2)) / np.sqrt(np.mean(before ** 2)) < 0.45
    err = np.asarray(out.root_pos) - np.array([0.0, 0.0, 0.9])
    assert 0.3 < np.sqrt(np.mean(err ** 2)) / 0.01 < 0.45


def test_smoothed_ignores_quaternion_signs_and_checks_sigma():
    root, local = _spin(np.arange(20) / 30.0)
    flipped = local.copy()
    flipped[::3] *= -1.0  # the same rotations, every third frame written with the other sign
    a = P.smoothed(Clip(30.0, root, local), 1.5 / 30.0)
    b = P.smoothed(Clip(30.0, root, flipped), 1.5 / 30.0)
    assert _angle_deg(a.local_rot, b.local_rot).max() < 1e-3
    clip = Clip(30.0, root, local)
    assert P.smoothed(clip, 0.0) is clip
    with pytest.raises(ValueError, match="seconds >= 0"):
        P.smoothed(clip, -0.1)
