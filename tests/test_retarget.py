"""Retargeting a synthetic rig onto SMPL-24: axes, rest alignment (arms-down rest -> arms down), units,
bone directions under random motion, and joint-map errors. Expected values are derived by hand in the
comments."""

import numpy as np
import pytest

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import retarget as RT
from mjxrestore.motion import rig as RIG
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.kinematics import forward_kinematics

J = S.JOINT_INDEX
OFF = S.REST_OFFSETS

# A LaFAN-named rig in centimetres, y up, facing +z, left at +x, resting with its arms hanging down.
_RIG = (
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (10, -5, 0)), ("LeftLeg", "LeftUpLeg", (0, -45, 0)),
    ("LeftFoot", "LeftLeg", (0, -42, 0)), ("LeftToe", "LeftFoot", (0, -6, 12)),
    ("RightUpLeg", "Hips", (-10, -5, 0)), ("RightLeg", "RightUpLeg", (0, -45, 0)),
    ("RightFoot", "RightLeg", (0, -42, 0)), ("RightToe", "RightFoot", (0, -6, 12)),
    ("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 12, 0)),
    ("Spine2", "Spine1", (0, 12, 0)),
    ("Neck", "Spine2", (0, 15, 0)), ("Head", "Neck", (0, 10, 0)),
    ("LeftShoulder", "Spine2", (5, 12, 0)), ("LeftArm", "LeftShoulder", (12, 0, 0)),
    ("LeftForeArm", "LeftArm", (0, -28, 0)), ("LeftHand", "LeftForeArm", (0, -25, 0)),
    ("RightShoulder", "Spine2", (-5, 12, 0)), ("RightArm", "RightShoulder", (-12, 0, 0)),
    ("RightForeArm", "RightArm", (0, -28, 0)), ("RightHand", "RightForeArm", (0, -25, 0)),
)
NAMES = tuple(n for n, _, _ in _RIG)
PARENTS = tuple(-1 if p is None else NAMES.index(p) for _, p, _ in _RIG)
OFFSETS_CM = np.array([o for _, _, o in _RIG], dtype=np.float64)
LEG_CM = 45.0 + 42.0
# y up, facing +z, left +x: our (forward, left, up) = (z, x, y).
C_YUP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def rig(offsets=OFFSETS_CM, names=NAMES):
    return RIG.SourceRig(names, PARENTS, offsets, source="test-rig")


def identity_motion(T=2, height=95.0):
    rot = np.tile([1.0, 0.0, 0.0, 0.0], (T, len(NAMES), 1))
    root = np.tile([0.0, height, 0.0], (T, 1))
    return root, rot


def smpl_fk(root, local):
    pos, _ = forward_kinematics(root, local)
    return np.asarray(pos, dtype=np.float64)


def test_axes_detected_from_rest_pose():
    r = rig()
    _, m = RIG.get_map(r)
    np.testing.assert_allclose(RT.source_to_world(r, m), C_YUP, atol=1e-12)
    assert np.allclose(C_YUP, S.SMPL_TO_WORLD)  # the same frame as SMPL's own model frame
    # The rig turned to z up facing -y: then left = +x and forward = left x up = x X z = -y.
    M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y -> z, z -> -y
    r2 = rig(OFFSETS_CM @ M.T)
    np.testing.assert_allclose(RT.source_to_world(r2, m),
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # Explicit axes override detection; parallel ones are refused.
    np.testing.assert_allclose(RT.source_to_world(r, m, up="y", left="x"), C_YUP, atol=1e-12)
    with pytest.raises(ClipError, match="parallel"):
        RT.source_to_world(r, m, up="y", left="-y")
    with pytest.raises(ClipError, match="up axis"):
        RT.source_to_world(r, m, up="w")


def test_arms_down_rest_gives_arms_down_and_straight_legs():
    r = rig()
    name, m = RIG.get_map(r)
    assert name == "lafan"
    root, rot = identity_motion()
    rp, lr, info = RT.retarget(r, root, rot, m)
    pos = smpl_fk(rp, lr)[0]
    for side in ("L_", "R_"):
        # Source arm hangs straight down: each SMPL arm bone points down at its own length.
        np.testing.assert_allclose(pos[J[side + "Elbow"]] - pos[J[side + "Shoulder"]],
                                   [0, 0, -np.linalg.norm(OFF[J[side + "Elbow"]])], atol=1e-5)
        np.testing.assert_allclose(pos[J[side + "Wrist"]] - pos[J[side + "Elbow"]],
                                   [0, 0, -np.linalg.norm(OFF[J[side + "Wrist"]])], atol=1e-5)
        # Collar -> shoulder: the source's shoulder bone is horizontal, sideways (+x = left).
        sign = 1.0 if side == "L_" else -1.0
        np.testing.assert_allclose(pos[J[side + "Shoulder"]] - pos[J[side + "Collar"]],
                                   [0, sign * np.linalg.norm(OFF[J[side + "Shoulder"]]), 0],
                                   atol=1e-5)
        # Legs straight down (the source's are), knee below hip, ankle below knee.
        np.testing.assert_allclose(pos[J[side + "Knee"]] - pos[J[side + "Hip"]],
                                   [0, 0, -np.linalg.norm(OFF[J[side + "Knee"]])], atol=1e-5)
        np.testing.assert_allclose(pos[J[side + "Ankle"]] - pos[J[side + "Knee"]],
                                   [0, 0, -np.linalg.norm(OFF[J[side + "Ankle"]])], atol=1e-5)
    # Root: 95 cm up, scaled by SMPL leg / source leg, in our z.
    s = RT.smpl_leg_length() / LEG_CM
    assert info["scale"] == pytest.approx(s)
    np.testing.assert_allclose(rp[0], [0, 0, 95.0 * s], atol=1e-5)
    # Torso joints rest upright in both: identity rotations.
    for name in RT.UPRIGHT_JOINTS:
        assert float(R.quat_angle(lr[0, J[name]])) < 1e-6


def test_raising_the_arm_sideways_puts_the_wrist_out_to_the_left():
    r = rig()
    _, m = RIG.get_map(r)
    root, rot = identity_motion()
    # +90 deg about the rig's forward axis (z) takes its down direction (0, -1, 0) to +x (left).
    rot[:, NAMES.index("LeftArm")] = np.asarray(R.quat_from_axis(2, np.pi / 2))
    rp, lr, _ = RT.retarget(r, root, rot, m)
    pos = smpl_fk(rp, lr)[0]
    arm = np.linalg.norm(OFF[J["L_Elbow"]]) + np.linalg.norm(OFF[J["L_Wrist"]])
    np.testing.assert_allclose(pos[J["L_Wrist"]] - pos[J["L_Shoulder"]], [0, arm, 0], atol=1e-5)
    # The right arm did not move: still straight down.
    assert pos[J["R_Wrist"], 2] < pos[J["R_Shoulder"], 2] - 0.5


def _random_motion(T, rng, scale=1.0):
    aa = rng.normal(scale=0.6, size=(T, len(NAMES), 3))
    rot = np.asarray(R.axis_angle_to_quat(aa))
    root = rng.normal(scale=30.0, size=(T, 3)) + [0.0, 95.0, 0.0]
    return root, rot


def test_units_do_not_matter():
    rng = np.random.default_rng(0)
    root, rot = _random_motion(5, rng)
    _, m = RIG.get_map(rig())
    a = RT.retarget(rig(), root, rot, m)
    b = RT.retarget(rig(OFFSETS_CM / 100.0), root / 100.0, rot, m)  # metres
    c = RT.retarget(rig(OFFSETS_CM * 0.3937), root * 0.3937, rot, m)  # inches
    for other in (b, c):
        np.testing.assert_allclose(other[0], a[0], atol=1e-5)
        np.testing.assert_allclose(np.abs(np.sum(other[1] * a[1], axis=-1)), 1.0, atol=1e-5)


def test_source_axes_do_not_matter():
    """The same physical motion recorded in a z-up world facing -y gives the same SMPL motion: every
    rest frame is world aligned, so all local rotations conjugate by the change of axes M."""
    rng = np.random.default_rng(1)
    root, rot = _random_motion(4, rng)
    _, m = RIG.get_map(rig())
    M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    qm = np.asarray(R.matrix_to_quat(M))
    rot_b = np.asarray(R.quat_mul(R.quat_mul(qm, rot), R.quat_conj(qm)))
    a = RT.retarget(rig(), root, rot, m)
    b = RT.retarget(rig(OFFSETS_CM @ M.T), root @ M.T, rot_b, m)
    np.testing.assert_allclose(b[0], a[0], atol=1e-4)
    np.testing.assert_allclose(np.abs(np.sum(b[1] * a[1], axis=-1)), 1.0, atol=1e-5)


def test_bone_directions_follow_the_source_under_random_motion():
    rng = np.random.default_rng(2)
    root, rot = _random_motion(6, rng)
    r = rig()
    _, m = RIG.get_map(r)
    rp, lr, info = RT.retarget(r, root, rot, m)
    pos_t = smpl_fk(rp, lr)
    pos_s, _ = RT.source_fk(r, root, rot)
    pos_s = np.asarray(pos_s, dtype=np.float64) @ info["C"].T
    checked = 0
    for j, name in enumerate(S.JOINT_NAMES):
        kids = [c for c in range(S.NUM_JOINTS) if S.PARENTS[c] == j]
        if name not in m or name in RT.UPRIGHT_JOINTS or len(kids) != 1 or \
                S.JOINT_NAMES[kids[0]] not in m:
            continue
        c = kids[0]
        u = pos_t[:, c] - pos_t[:, j]
        v = pos_s[:, r.index(m[S.JOINT_NAMES[c]])] - pos_s[:, r.index(m[name])]
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        np.testing.assert_allclose(u, v, atol=2e-4, err_msg=f"{name}->{S.JOINT_NAMES[c]}")
        checked += 1
    # Torso joints copy the source's world rotation (Q = I).
    for name in RT.UPRIGHT_JOINTS:
        if name in m:
            g_t = np.asarray(forward_kinematics(rp, lr)[1])[:, J[name]]
            g_s = np.asarray(RT.source_fk(r, root, rot)[1])[:, r.index(m[name])]
            qc = np.asarray(R.matrix_to_quat(info["C"]))
            g_s = np.asarray(R.quat_mul(R.quat_mul(qc, g_s), R.quat_conj(qc)))
            np.testing.assert_allclose(np.abs(np.sum(g_t * g_s, axis=-1)), 1.0, atol=1e-5)
    assert checked == 12  # hip, knee, ankle, collar, shoulder, elbow; both sides
    # The pelvis follows the source root position, scaled.
    np.testing.assert_allclose(rp, (root @ C_YUP.T) * info["scale"], atol=1e-4)


def test_unmapped_joints_follow_their_parent():
    r = rig()
    _, m = RIG.get_map(r)
    m = {k: v for k, v in m.items() if k not in ("Spine1", "Spine3", "L_Collar")}
    rng = np.random.default_rng(3)
    root, rot = _random_motion(3, rng)
    _, lr, _ = RT.retarget(r, root, rot, m)
    for name in ("Spine1", "Spine3", "L_Collar"):
        np.testing.assert_allclose(np.abs(lr[:, J[name], 0]), 1.0, atol=1e-6)


def test_map_errors_and_yaml_maps(tmp_path):
    r = rig()
    with pytest.raises(ClipError, match="unknown SMPL joint names \\['L_Toe'\\]"):
        RIG.resolve_map(r, {"L_Toe": "LeftToe", "Pelvis": "Hips"})
    with pytest.raises(ClipError) as e:
        RIG.resolve_map(r, {**RIG.builtin_map("lafan"), "L_Knee": "LeftKnee"})
    assert "L_Knee: LeftKnee" in str(e.value) and "LeftUpLeg" in str(e.value)
    with pytest.raises(ClipError, match="does not map the SMPL joints \\['L_Ankle'"):
        RIG.resolve_map(r, {k: v for k, v in RIG.builtin_map("lafan").items()
                           if k not in ("L_Ankle",)})
    # An unknown rig lists its joints and says how to supply a YAML map.
    odd = RIG.SourceRig(tuple(f"j{k}" for k in range(len(NAMES))), PARENTS, OFFSETS_CM, source="odd")
    with pytest.raises(ClipError) as e:
        RIG.get_map(odd)
    msg = str(e.value)
    assert "unknown rig" in msg and "j0, j1, j2" in msg and "YAML" in msg and "rig_map" in msg
    # The same map as a YAML file makes the odd rig work, and gives the built-in result.
    lafan = RIG.builtin_map("lafan")
    path = tmp_path / "odd.yaml"
    lines = [f"{k}: j{NAMES.index(v)}\n" for k, v in lafan.items()]
    path.write_text("".join(lines) + "L_Hand: null\n")
    name, m = RIG.get_map(odd, str(path))
    assert name.startswith("file:") and m["Pelvis"] == "j0" and "L_Hand" not in m
    root, rot = identity_motion()
    a = RT.retarget(r, root, rot, RIG.get_map(r)[1])
    b = RT.retarget(odd, root, rot, m)
    np.testing.assert_allclose(a[0], b[0], atol=1e-6)
    np.testing.assert_allclose(a[1], b[1], atol=1e-6)
    bad = tmp_path / "bad.yaml"
    bad.write_text("- Hips\n- Spine\n")
    with pytest.raises(ClipError, match="YAML mapping"):
        RIG.get_map(odd, str(bad))
    with pytest.raises(ClipError, match="no such joint map file"):
        RIG.get_map(odd, str(tmp_path / "missing.yaml"))


def test_namespace_prefixes_are_ignored_when_matching():
    names = tuple("mixamorig:" + n for n in NAMES)
    name, m = RIG.get_map(rig(names=names))
    assert name == "lafan"
    assert m["Pelvis"] == "mixamorig:Hips" and m["L_Foot"] == "mixamorig:LeftToe"


def test_bad_skeletons_are_refused():
    with pytest.raises(ClipError, match="parents before children"):
        RIG.SourceRig(("a", "b"), (-1, 2), np.zeros((2, 3)))
    with pytest.raises(ClipError, match="duplicate joint names"):
        RIG.SourceRig(("a", "a"), (-1, 0), np.zeros((2, 3)))
