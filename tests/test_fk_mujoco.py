"""motion.kinematics agrees with MuJoCo's own kinematics of the generated humanoid."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjxrestore.humanoid import mjcf
from mjxrestore.humanoid.skeleton import REST_OFFSETS, Skeleton
from mjxrestore.motion import kinematics as K
from mjxrestore.motion import rotations as R


def _quat_angle_np(a, b):
    """Rotation angle between quaternions [..., 4] (float64, sign-insensitive, accurate near 0)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    w = np.abs(np.sum(a * b, axis=-1))
    # |vector part of conj(a) b| = sqrt(1 - w^2), computed without cancellation.
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    v = aw * bv - bw * av - np.cross(av, bv)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=-1), w)


def _random_pose(rng, frames, max_angle=1.5):
    axis = rng.normal(size=(frames, 24, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    aa = axis * rng.uniform(0.0, max_angle, size=(frames, 24, 1))
    aa[:, 0] *= np.pi / max_angle  # any root orientation
    root = rng.uniform([-3.0, -3.0, 0.2], [3.0, 3.0, 1.5], size=(frames, 3))
    return root.astype(np.float32), R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))


@pytest.mark.parametrize("scale", [1.0, 0.9])
def test_fk_matches_mujoco(scale):
    skeleton = Skeleton(offsets=REST_OFFSETS * scale)
    m = mjcf.build_model(mjcf.HumanoidConfig(contact_mode="floor"), skeleton)
    idx = mjcf.humanoid_index(m)
    d = mujoco.MjData(m)
    root, local = _random_pose(np.random.default_rng(7), 48)
    pos, rot = K.forward_kinematics(root, local, skeleton.offsets)
    qpos = np.asarray(K.to_qpos(root, local), np.float64)
    assert qpos.shape == (48, 76)
    for t in range(len(qpos)):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.xpos[idx.body_ids], np.asarray(pos[t]), atol=1e-5)
        assert _quat_angle_np(d.xquat[idx.body_ids], rot[t]).max() < 1e-4
    # And the way back: MuJoCo's qpos through from_qpos gives the same local rotations.
    root2, local2 = K.from_qpos(jnp.asarray(qpos, jnp.float32))
    np.testing.assert_allclose(root2, root, atol=1e-6)
    assert _quat_angle_np(local2, local).max() < 1e-4


def test_bent_knee_by_hand():
    """One pose computed by hand: left knee flexed 60 deg about +y, pelvis at the origin."""
    m = mjcf.build_model()
    idx = mjcf.humanoid_index(m)
    d = mujoco.MjData(m)
    local = np.tile(np.array([1.0, 0, 0, 0], np.float32), (24, 1))
    local[4] = [np.cos(np.pi / 6), 0.0, np.sin(np.pi / 6), 0.0]  # L_Knee
    qpos = np.asarray(K.to_qpos(np.zeros(3, np.float32), jnp.asarray(local)), np.float64)
    knee_y = 7 + mjcf.HINGE_NAMES.index("L_Knee_y")
    assert qpos[knee_y] == pytest.approx(np.pi / 3, abs=1e-6)
    assert np.abs(np.delete(qpos[7:], knee_y - 7)).max() < 1e-6
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    # Knee at hip + knee offset = (-0.005, 0.10, -0.47); Ry(60) maps the ankle offset
    # (-0.04, -0.005, -0.40) to (x c + z s, y, -x s + z c), c = 1/2, s = sqrt(3)/2:
    # (-0.02 - 0.2 sqrt(3), -0.005, 0.02 sqrt(3) - 0.2) = (-0.366410, -0.005, -0.165359).
    np.testing.assert_allclose(d.xpos[idx.body_ids[4]], [-0.005, 0.10, -0.47], atol=1e-9)
    np.testing.assert_allclose(d.xpos[idx.body_ids[7]], [-0.371410, 0.095, -0.635359], atol=2e-6)


def test_qvel_integrates_to_the_next_qpos():
    m = mjcf.build_model()
    fps = 30.0
    frames = 40
    t = np.arange(frames)[:, None, None] / fps
    rng = np.random.default_rng(3)
    a0 = rng.normal(scale=0.5, size=(1, 24, 3))
    a1 = rng.normal(scale=0.6, size=(1, 24, 3))
    freq = rng.uniform(0.3, 1.5, size=(1, 24, 3))
    aa = a0 + a1 * np.sin(2 * np.pi * freq * t)  # smooth, several radians per second
    aa[:, 0] *= 3.0  # a tumbling root
    local = R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))
    root = np.stack([np.sin(t[:, 0, 0]), 0.5 * t[:, 0, 0], 1.0 + 0.2 * np.cos(3 * t[:, 0, 0])], -1)
    qpos = K.to_qpos(jnp.asarray(root, jnp.float32), local)
    qvel = np.asarray(K.qvel_from_qpos(qpos, fps), np.float64)
    qpos = np.asarray(qpos, np.float64)
    assert qvel.shape == (frames, 75)
    assert np.abs(qvel[:, 3:6]).max() > 1.0  # the root really rotates
    for i in range(frames - 1):
        q = qpos[i].copy()
        mujoco.mj_integratePos(m, q, qvel[i], 1.0 / fps)
        np.testing.assert_allclose(q[:3], qpos[i + 1, :3], atol=1e-5)
        assert _quat_angle_np(q[3:7], qpos[i + 1, 3:7]) < 1e-4
        hinge_err = np.asarray(R.wrap_angle(q[7:] - qpos[i + 1, 7:]))
        assert np.abs(hinge_err).max() < 1e-4
    # MuJoCo's own finite difference gives the same qvel.
    for i in range(frames - 1):
        v = np.zeros(75)
        mujoco.mj_differentiatePos(m, v, 1.0 / fps, qpos[i], qpos[i + 1])
        v_hinge_ok = np.abs(R.wrap_angle((v[6:] - qvel[i, 6:]) / fps)) < 1e-4
        assert v_hinge_ok.all()
        np.testing.assert_allclose(v[:6], qvel[i, :6], atol=1e-3)
