"""Rotation algebra: hand-checkable values and round trips."""

import numpy as np
import pytest

from mjxrestore.motion import rotations as R

RNG = np.random.default_rng(0)


def rand_quats(n):
    return np.asarray(R.axis_angle_to_quat(RNG.normal(size=(n, 3)) * 1.2))


def test_quat_rotate_quarter_turn_about_z():
    q = R.axis_angle_to_quat(np.array([0.0, 0.0, np.pi / 2]))
    # +90 deg about z takes x to y.
    np.testing.assert_allclose(R.quat_rotate(q, np.array([1.0, 0.0, 0.0])), [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-6)


def test_quat_mul_composes_like_matrices():
    a, b = rand_quats(50), rand_quats(50)
    np.testing.assert_allclose(R.quat_to_matrix(R.quat_mul(a, b)),
                               np.asarray(R.quat_to_matrix(a)) @ np.asarray(R.quat_to_matrix(b)),
                               atol=1e-5)


def test_matrix_and_axis_angle_round_trip():
    q = R.quat_canonical(rand_quats(200))
    np.testing.assert_allclose(R.matrix_to_quat(R.quat_to_matrix(q)), q, atol=1e-5)
    np.testing.assert_allclose(R.quat_canonical(R.axis_angle_to_quat(R.quat_to_axis_angle(q))),
                               q, atol=1e-5)


def test_sixd_is_first_two_columns_and_round_trips():
    q = rand_quats(100)
    m = np.asarray(R.quat_to_matrix(q))
    d6 = np.asarray(R.quat_to_6d(q))
    np.testing.assert_allclose(d6[:, :3], m[:, :, 0], atol=1e-6)
    np.testing.assert_allclose(d6[:, 3:], m[:, :, 1], atol=1e-6)
    np.testing.assert_allclose(R.sixd_to_matrix(d6), m, atol=1e-5)
    # Gram-Schmidt repairs a perturbed 6D vector into a rotation.
    mm = np.asarray(R.sixd_to_matrix(d6 + 0.05 * RNG.normal(size=d6.shape)))
    np.testing.assert_allclose(mm @ np.swapaxes(mm, -1, -2), np.broadcast_to(np.eye(3), mm.shape),
                               atol=1e-5)


def test_slerp_constant_angular_velocity():
    axis = np.array([0.0, 1.0, 0.0])
    q0 = R.axis_angle_to_quat(axis * 0.2)
    q1 = R.axis_angle_to_quat(axis * 1.4)
    for t in (0.0, 0.25, 0.5, 1.0):
        expect = R.axis_angle_to_quat(axis * (0.2 + t * 1.2))
        assert float(R.quat_angle_between(R.slerp(q0, q1, t), expect)) < 1e-5
    # The shorter arc is taken for sign-flipped inputs.
    assert float(R.quat_angle_between(R.slerp(q0, -np.asarray(q1), 0.5),
                                      R.axis_angle_to_quat(axis * 0.8))) < 1e-5


def test_hinge_decomposition_is_intrinsic_xyz_and_inverts():
    a, b, c = 0.3, -0.7, 1.1
    expect = (np.asarray(R.quat_to_matrix(R.quat_from_axis(0, a)))
              @ np.asarray(R.quat_to_matrix(R.quat_from_axis(1, b)))
              @ np.asarray(R.quat_to_matrix(R.quat_from_axis(2, c))))
    np.testing.assert_allclose(R.quat_to_matrix(R.hinge_xyz_to_quat(np.array([a, b, c]))), expect,
                               atol=1e-6)
    q = rand_quats(500)
    back = R.hinge_xyz_to_quat(R.quat_to_hinge_xyz(q))
    assert float(np.max(R.quat_angle_between(back, q))) < 1e-4


def test_hinge_gimbal_lock_keeps_rotation():
    q = R.hinge_xyz_to_quat(np.array([0.4, np.pi / 2, 0.3]))
    back = R.hinge_xyz_to_quat(R.quat_to_hinge_xyz(q))
    assert float(R.quat_angle_between(back, q)) < 1e-3


def test_quat_between_vectors_including_opposite():
    u = RNG.normal(size=(100, 3))
    v = RNG.normal(size=(100, 3))
    q = R.quat_between_vectors(u, v)
    out = np.asarray(R.quat_rotate(q, u / np.linalg.norm(u, axis=-1, keepdims=True)))
    np.testing.assert_allclose(out, v / np.linalg.norm(v, axis=-1, keepdims=True), atol=1e-5)
    q = R.quat_between_vectors(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]))
    np.testing.assert_allclose(R.quat_rotate(q, np.array([1.0, 0, 0])), [-1, 0, 0], atol=1e-6)


def test_heading_of_yawed_and_pitched_body():
    q = R.quat_mul(R.quat_from_axis(2, 0.8), R.quat_from_axis(1, 0.5))  # yaw 0.8 after pitch
    assert float(R.heading_angle(q)) == pytest.approx(0.8, abs=1e-5)
    np.testing.assert_allclose(R.heading_quat(q), R.quat_from_axis(2, 0.8), atol=1e-6)


def test_wrap_angle():
    np.testing.assert_allclose(R.wrap_angle(np.array([3 * np.pi / 2, -3 * np.pi / 2, 0.1])),
                               [-np.pi / 2, np.pi / 2, 0.1], atol=1e-6)


def test_hinge_decomposition_prefers_small_side_angles_for_deep_bends():
    # A knee bent 130 deg about y: (0, 130 deg, 0), not the equivalent (pi, 50 deg, pi).
    q = R.quat_from_axis(1, np.deg2rad(130.0))
    np.testing.assert_allclose(R.quat_to_hinge_xyz(q), [0.0, np.deg2rad(130.0), 0.0], atol=1e-5)
    q = R.hinge_xyz_to_quat(np.array([0.1, np.deg2rad(-120.0), -0.2]))
    np.testing.assert_allclose(R.quat_to_hinge_xyz(q), [0.1, np.deg2rad(-120.0), -0.2], atol=1e-4)
