"""Rotation algebra in JAX, quaternions (w, x, y, z) as in MuJoCo.

Group operations (exp/log, products, matrix conversion) are delegated to `jaxlie.SO3`, which is
batched over leading axes; this module adds the representations the project needs on top: the 6D
rotation (first two matrix columns), slerp, the three-hinge decomposition of the humanoid's joints,
minimal rotations between vectors and the heading (yaw) frame.

Every function takes arrays with arbitrary leading batch axes `[..., 4]` / `[..., 3, 3]` / `[..., 3]`.
"""

from __future__ import annotations

import jax.numpy as jnp
import jaxlie

_EPS = 1e-9


def _so3(q):
    return jaxlie.SO3(wxyz=jnp.asarray(q))


def quat_identity(shape=()):
    """Identity quaternions of shape `[*shape, 4]`."""
    return jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0]), tuple(shape) + (4,))


def quat_normalize(q):
    q = jnp.asarray(q)
    return q / jnp.maximum(jnp.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def quat_canonical(q):
    """The representative with w >= 0 (q and -q are the same rotation)."""
    q = jnp.asarray(q)
    return jnp.where(q[..., :1] < 0.0, -q, q)


def quat_mul(a, b):
    """Hamilton product a * b (apply b first, then a)."""
    a, b = jnp.broadcast_arrays(jnp.asarray(a), jnp.asarray(b))
    return (_so3(a) @ _so3(b)).wxyz


def quat_conj(q):
    q = jnp.asarray(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


quat_inv = quat_conj  # for unit quaternions


def quat_rotate(q, v):
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4]."""
    q, v = jnp.asarray(q), jnp.asarray(v)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_rotate_inv(q, v):
    return quat_rotate(quat_conj(q), v)


def quat_to_matrix(q):
    return _so3(q).as_matrix()


def matrix_to_quat(m):
    return quat_canonical(jaxlie.SO3.from_matrix(jnp.asarray(m)).wxyz)


def axis_angle_to_quat(aa):
    """Rotation vectors (axis * angle, radians) [..., 3] to quaternions."""
    return jaxlie.SO3.exp(jnp.asarray(aa)).wxyz


def quat_to_axis_angle(q):
    """Quaternions to rotation vectors with angle in [0, pi]."""
    return jaxlie.SO3(wxyz=quat_canonical(quat_normalize(q))).log()


def quat_angle(q):
    """Rotation angle in [0, pi] of each quaternion."""
    q = quat_normalize(q)
    return 2.0 * jnp.arctan2(jnp.linalg.norm(q[..., 1:], axis=-1), jnp.abs(q[..., 0]))


def quat_angle_between(a, b):
    """Geodesic distance (radians) between rotations a and b."""
    return quat_angle(quat_mul(quat_conj(a), b))


def quat_from_axis(axis: int, angle):
    """Rotation by `angle` [...] about coordinate axis 0/1/2."""
    angle = jnp.asarray(angle)
    half = 0.5 * angle
    zeros = jnp.zeros_like(half)
    parts = [jnp.cos(half), zeros, zeros, zeros]
    parts[1 + axis] = jnp.sin(half)
    return jnp.stack(parts, axis=-1)


def matrix_to_6d(m):
    """First two columns of the rotation matrix, concatenated: [..., 6] = (c0, c1)."""
    m = jnp.asarray(m)
    return jnp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_matrix(d6):
    """Gram-Schmidt of the two columns back to a rotation matrix (Zhou et al. 2019)."""
    d6 = jnp.asarray(d6)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / jnp.maximum(jnp.linalg.norm(a1, axis=-1, keepdims=True), _EPS)
    a2 = a2 - jnp.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / jnp.maximum(jnp.linalg.norm(a2, axis=-1, keepdims=True), _EPS)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=-1)


def quat_to_6d(q):
    return matrix_to_6d(quat_to_matrix(q))


def sixd_to_quat(d6):
    return matrix_to_quat(sixd_to_matrix(d6))


def slerp(q0, q1, t):
    """Spherical interpolation between unit quaternions, t in [0, 1] broadcast over [...]."""
    q0, q1 = jnp.asarray(q0), jnp.asarray(q1)
    t = jnp.asarray(t)[..., None]
    dot = jnp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = jnp.where(dot < 0.0, -q1, q1)
    dot = jnp.abs(dot)
    theta = jnp.arccos(jnp.clip(dot, -1.0, 1.0))
    sin_theta = jnp.sin(theta)
    near = sin_theta < 1e-6
    safe = jnp.where(near, 1.0, sin_theta)
    w0 = jnp.where(near, 1.0 - t, jnp.sin((1.0 - t) * theta) / safe)
    w1 = jnp.where(near, t, jnp.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


# --- the humanoid's three hinges -------------------------------------------------------------------
# Each non-root joint of the humanoid is three hinge joints about the body's local x, y and z axes, in
# that order. MuJoCo composes the joints of one body left to right, so the local rotation is
# R = Rx(a) @ Ry(b) @ Rz(c) (intrinsic x-y-z Euler angles). The decomposition below is an exact
# inverse (of the two angle triples of each rotation it returns the one with the smaller x and z
# angles); at b = +-pi/2 (gimbal lock) a+c is kept and c is set to 0.


def hinge_xyz_to_quat(angles):
    """Three hinge angles [..., 3] (x, y, z) to the joint's local rotation quaternion."""
    angles = jnp.asarray(angles)
    qx = quat_from_axis(0, angles[..., 0])
    qy = quat_from_axis(1, angles[..., 1])
    qz = quat_from_axis(2, angles[..., 2])
    return quat_mul(quat_mul(qx, qy), qz)


def quat_to_hinge_xyz(q):
    """Local rotation quaternion to three hinge angles (x, y, z), each in (-pi, pi]; y may exceed
    pi/2 in magnitude when that keeps x and z small (deep knee and elbow bends)."""
    m = quat_to_matrix(quat_normalize(q))
    sb = jnp.clip(m[..., 0, 2], -1.0, 1.0)
    cb = jnp.hypot(m[..., 0, 0], m[..., 0, 1])
    b = jnp.arctan2(sb, cb)  # better conditioned than arcsin near +-pi/2
    locked = cb < 1e-6
    a = jnp.arctan2(-m[..., 1, 2], m[..., 2, 2])
    c = jnp.arctan2(-m[..., 0, 1], m[..., 0, 0])
    # Gimbal lock: R = Rx(a +- c) Ry(+-pi/2); pick c = 0 and recover a from the remaining block.
    a_locked = jnp.arctan2(m[..., 2, 1], m[..., 1, 1])
    a = jnp.where(locked, a_locked, a)
    c = jnp.where(locked, 0.0, c)
    # Every rotation has a second solution (a + pi, pi - b, c + pi). Take the one with the smaller
    # x and z angles: a knee or elbow bent past 90 deg about y then reads (0, >90 deg, 0), inside
    # the joint's range, instead of (pi, <90 deg, pi).
    a2, b2, c2 = wrap_angle(a + jnp.pi), wrap_angle(jnp.pi - b), wrap_angle(c + jnp.pi)
    use_alt = (jnp.abs(a2) + jnp.abs(c2) < jnp.abs(a) + jnp.abs(c) - 1e-6) & ~locked
    return jnp.stack([jnp.where(use_alt, a2, a), jnp.where(use_alt, b2, b),
                      jnp.where(use_alt, c2, c)], axis=-1)


def wrap_angle(x):
    """Wrap angles to (-pi, pi]."""
    x = jnp.asarray(x)
    return jnp.pi - jnp.mod(jnp.pi - x, 2.0 * jnp.pi)


# --- vectors and headings ----------------------------------------------------------------------


def quat_between_vectors(u, v):
    """Minimal rotation taking direction u [..., 3] onto direction v [..., 3]."""
    u = jnp.asarray(u)
    v = jnp.asarray(v)
    u = u / jnp.maximum(jnp.linalg.norm(u, axis=-1, keepdims=True), _EPS)
    v = v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), _EPS)
    dot = jnp.sum(u * v, axis=-1, keepdims=True)
    axis = jnp.cross(u, v)
    # Opposite vectors: rotate by pi about any axis orthogonal to u.
    alt = jnp.cross(u, jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0]), u.shape))
    alt = jnp.where(jnp.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6,
                    jnp.cross(u, jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0]), u.shape)), alt)
    opposite = dot < -1.0 + 1e-6
    q = jnp.concatenate([1.0 + dot, axis], axis=-1)
    q = jnp.where(opposite, jnp.concatenate([jnp.zeros_like(dot), alt], axis=-1), q)
    return quat_normalize(q)


def heading_angle(q):
    """Yaw of the body's forward (+x) axis projected on the ground plane, radians."""
    fwd = quat_rotate(q, jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0]), jnp.shape(q)[:-1] + (3,)))
    return jnp.arctan2(fwd[..., 1], fwd[..., 0])


def heading_quat(q):
    """Rotation about z by the heading angle of q (the heading frame of the body)."""
    return quat_from_axis(2, heading_angle(q))


def heading_quat_inv(q):
    return quat_from_axis(2, -heading_angle(q))
