"""Real-world BVH rig styles (issue #37), hand-built from the public descriptions of those rigs:
LAFAN1 (y up, cm, every bone along its local x: the zero pose is a straight line, legs along the
spine), a MotionBuilder/Vicon rig (Hips, Chest, Chest2, LeftCollar, LeftShoulder = upper arm,
LeftHip = thigh, ...; T-pose, 6 channels on every joint, CRLF and tabs), its Ab/LeftToes variant
(z up, inches, bones along local z, a miscounted 'Frames:') and a Blender rigify-style rig (pelvis,
spine, spine.001, thigh.L, upper_arm.L, ...; metres, bones along local y, and as Blender writes it: a
standing T-pose in world axes).

Each file is written from a known pose: the channel values are computed from per-joint rotations
(a standing body walking forward at 1 m/s whose left knee bends to 90 degrees at frame 20, in the
rig's own axes), so the tests assert values: upright, soles on the floor, the unit and height, the
SMPL left knee's angle and axis, and where the ankles are."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import automap
from mjxrestore.motion import processing as P
from mjxrestore.motion import retarget as RT
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.formats.bvh import load_bvh, parse_bvh

J = S.JOINT_INDEX
# Straight legs folded by half turns put some channels at gimbal lock: the angles are still exact.
pytestmark = pytest.mark.filterwarnings("ignore:Gimbal lock")
T, BENT = 40, 20          # frames; the frame where the left knee is bent 90 degrees
FPS = 30.0
SPEED = 1.0               # m/s, forward
# A 1.75 m person (m): pelvis -> hip sideways, thigh, shin, ankle -> toe, spine segments, ...
HIP_W, THIGH, SHIN, FOOT, TOE = 0.09, 0.43, 0.42, 0.14, 0.05
SPINE = (0.10, 0.12, 0.12)
NECK, HEAD, HEAD_TOP = 0.20, 0.12, 0.10
COLLAR_UP, COLLAR_W, CLAV, UPPER, FORE, HAND = 0.18, 0.03, 0.14, 0.29, 0.25, 0.08
ANKLE_H = 0.08


def _knee_angle(t):
    """Left knee flexion (degrees) at frame t: 0, rising to 90 at BENT, back to 0."""
    return 90.0 * np.sin(np.pi * np.clip((t - 10) / 20.0, 0.0, 1.0))


def _rot(axis, deg):
    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float)).as_matrix()


class RigSpec:
    """A rig: names, parents, per-joint body parts, and how it rests.

    posed: bones along local axis `a` (zero pose a straight line), lateral offsets along `l`; else
    a standing T-pose with offsets in world axes. `world` = (up, left) axes of the file."""

    def __init__(self, names, unit, world, posed=None, order="ZYX", all_positions=False,
                 fold="forward", turn=None, root=None, bend=True):
        self.names = names  # role -> joint name
        self.turn = turn  # a rotation the root applies on top (an exporter's axis change)
        self.root = root  # t -> root position (m, world), instead of walking forward
        self.bend = bend  # bend the left knee (frames 10-30)
        self.unit, self.world, self.posed, self.order = unit, world, posed, order
        self.all_positions = all_positions
        self.fold = fold  # the axis a posed rig's standing frames fold its legs down about

    def skeleton(self):
        """(names, parents, offsets in file units, roles) in file order."""
        n = self.names
        up_w, left_w = (np.array(v, float) for v in self.world)
        if self.posed:
            a, l = (np.array(v, float) for v in self.posed)
            down, left, fwd = -a, l, np.cross(l, a)
        else:
            a, down, left, fwd = up_w, -up_w, left_w, np.cross(left_w, up_w)
        joints = [("pelvis", None, np.zeros(3))]

        def bone(role, parent, vec):
            joints.append((role, parent, vec))

        for s, sign in (("L", 1.0), ("R", -1.0)):
            bone(s + "hip", "pelvis", sign * HIP_W * left)
            along = a if self.posed else down
            bone(s + "knee", s + "hip", THIGH * along)
            bone(s + "ankle", s + "knee", SHIN * along)
            bone(s + "toe", s + "ankle", FOOT * (a if self.posed else fwd))
            bone(s + "toe_end", s + "toe", TOE * (a if self.posed else fwd))
        prev = "pelvis"
        for k, length in enumerate(SPINE):
            bone(f"spine{k}", prev, length * a)
            prev = f"spine{k}"
        bone("neck", prev, NECK * a)
        bone("head", "neck", HEAD * a)
        bone("head_end", "head", HEAD_TOP * a)
        for s, sign in (("L", 1.0), ("R", -1.0)):
            bone(s + "collar", prev, COLLAR_UP * a + sign * COLLAR_W * left)
            side = a if self.posed else sign * left
            bone(s + "shoulder", s + "collar", CLAV * side)
            bone(s + "elbow", s + "shoulder", UPPER * side)
            bone(s + "wrist", s + "elbow", FORE * side)
            bone(s + "wrist_end", s + "wrist", HAND * side)
        roles = [r for r, _, _ in joints if r in n or r.endswith("_end")]
        keep = {r for r in roles}
        out_names, parents, offsets = [], [], []
        for role, parent, vec in joints:
            if role not in keep:
                continue
            while parent is not None and parent not in keep:  # a joint the rig lacks
                parent = next(p for r, p, _ in joints if r == parent)
            out_names.append(role)
            parents.append(-1 if parent is None else out_names.index(parent))
            offsets.append(vec / self.unit)
        return out_names, parents, np.array(offsets), roles

    def local_rotations(self, t):
        """Per-joint local rotation matrices at frame t, by role (missing roles: identity)."""
        up_w, left_w = (np.array(v, float) for v in self.world)
        fwd_w = np.cross(left_w, up_w)
        R = {}
        if self.posed:
            a, l = (np.array(v, float) for v in self.posed)
            f = np.cross(l, a)
            # Hips: the rig's body frame (f, l, a) onto the world's (forward, left, up).
            R["pelvis"] = np.stack([fwd_w, left_w, up_w], 1) @ np.stack([f, l, a], 1).T
            # The legs folded down about forward (LAFAN1) or left; the feet turned forward, the
            # left shin backwards (about the rig's own lateral axis, whose sign the fold sets).
            sign = 1.0 if self.fold == "forward" else -1.0
            for s in "LR":
                R[s + "hip"] = _rot(f if self.fold == "forward" else l, 180.0)
                R[s + "ankle"] = _rot(l, sign * 90.0)
            R["Lknee"] = _rot(l, -sign * _knee_angle(t) * self.bend)
            R["Lcollar"], R["Rcollar"] = _rot(-f, 90.0), _rot(f, 90.0)   # out to the sides
            R["Lshoulder"], R["Rshoulder"] = _rot(-f, 90.0), _rot(f, 90.0)  # arms hang down
        else:
            R["Lknee"] = _rot(left_w, _knee_angle(t))
        return R

    def write(self, path, frames_line=None, crlf=False, tabs=False):
        names, parents, offsets, roles = self.skeleton()
        n = self.names
        up_w = np.array(self.world[0], float)
        fwd_w = np.cross(np.array(self.world[1], float), up_w)
        kids = [[k for k, p in enumerate(parents) if p == j] for j in range(len(names))]
        axes = {"X": "Xrotation", "Y": "Yrotation", "Z": "Zrotation"}
        rot_ch = " ".join(axes[c] for c in self.order)
        ind = "\t" if tabs else "  "
        out = ["HIERARCHY"]

        def emit(j, depth):
            pad = ind * depth
            role = names[j]
            if role.endswith("_end"):
                out.extend([pad + "End Site", pad + "{",
                            pad + ind + "OFFSET " + " ".join(f"{x:.6f}" for x in offsets[j]),
                            pad + "}"])
                return
            out.append(pad + ("ROOT " if j == 0 else "JOINT ") + n[role])
            out.append(pad + "{")
            out.append(pad + ind + "OFFSET " + " ".join(f"{x:.6f}" for x in offsets[j]))
            pos = j == 0 or self.all_positions
            out.append(pad + ind + f"CHANNELS {6 if pos else 3} "
                       + ("Xposition Yposition Zposition " if pos else "") + rot_ch)
            for k in kids[j]:
                emit(k, depth + 1)
            out.append(pad + "}")

        emit(0, 0)
        out += ["MOTION", f"Frames: {frames_line or T}", f"Frame Time: {1.0 / FPS:.8f}"]
        pelvis_h = (THIGH + SHIN + ANKLE_H)
        for t in range(T):
            R = self.local_rotations(t)
            row = []
            for j, role in enumerate(names):
                if role.endswith("_end"):
                    continue
                turn = np.eye(3) if self.turn is None or j else self.turn
                if j == 0 or self.all_positions:
                    p = (up_w * pelvis_h + fwd_w * SPEED * t / FPS) / self.unit if j == 0 \
                        else offsets[j]
                    if j == 0 and self.root is not None:
                        p = np.asarray(self.root(t), float) / self.unit
                    row += list(turn @ p if self.root is None or j else p)
                m = turn @ R.get(role, np.eye(3))
                row += list(Rotation.from_matrix(m).as_euler(self.order, degrees=True))
            out.append(" ".join(f"{x:.6f}" for x in row) + (" " if tabs else ""))
        text = ("\r\n" if crlf else "\n").join(out) + "\n"
        path.write_bytes(text.encode())
        return str(path)


LAFAN = RigSpec(dict(pelvis="Hips", Lhip="LeftUpLeg", Lknee="LeftLeg", Lankle="LeftFoot",
                     Ltoe="LeftToe", Rhip="RightUpLeg", Rknee="RightLeg", Rankle="RightFoot",
                     Rtoe="RightToe", spine0="Spine", spine1="Spine1", spine2="Spine2",
                     neck="Neck", head="Head", Lcollar="LeftShoulder", Lshoulder="LeftArm",
                     Lelbow="LeftForeArm", Lwrist="LeftHand", Rcollar="RightShoulder",
                     Rshoulder="RightArm", Relbow="RightForeArm", Rwrist="RightHand"),
                unit=0.01, world=((0, 1, 0), (1, 0, 0)), posed=((1, 0, 0), (0, 0, 1)),
                order="ZYX")
VICON = RigSpec(dict(pelvis="Hips", spine0="Chest", spine2="Chest2", Lcollar="LeftCollar",
                     Lshoulder="LeftShoulder", Lelbow="LeftElbow", Lwrist="LeftWrist",
                     Rcollar="RightCollar", Rshoulder="RightShoulder", Relbow="RightElbow",
                     Rwrist="RightWrist", neck="Neck", head="Head", Lhip="LeftHip",
                     Lknee="LeftKnee", Lankle="LeftAnkle", Rhip="RightHip", Rknee="RightKnee",
                     Rankle="RightAnkle"),
                unit=0.01, world=((0, 1, 0), (1, 0, 0)), order="ZXY", all_positions=True)
VICON_AB = RigSpec(dict(pelvis="Hips", spine0="Ab", spine2="Chest", neck="Neck", head="Head",
                        Lcollar="LeftCollar", Lshoulder="LeftShoulder", Lelbow="LeftElbow",
                        Lwrist="LeftWrist", Rcollar="RightCollar", Rshoulder="RightShoulder",
                        Relbow="RightElbow", Rwrist="RightWrist", Lhip="LeftHip",
                        Lknee="LeftKnee", Lankle="LeftAnkle", Ltoe="LeftToes", Rhip="RightHip",
                        Rknee="RightKnee", Rankle="RightAnkle", Rtoe="RightToes"),
                   unit=0.0254, world=((0, 0, 1), (0, 1, 0)), posed=((0, 0, 1), (0, 1, 0)),
                   order="XYZ")
RIGIFY = RigSpec(dict(pelvis="pelvis", spine0="spine", spine2="spine.001", neck="neck",
                      head="face", Lcollar="shoulder.L", Lshoulder="upper_arm.L",
                      Lelbow="forearm.L", Lwrist="hand.L", Rcollar="shoulder.R",
                      Rshoulder="upper_arm.R", Relbow="forearm.R", Rwrist="hand.R",
                      Lhip="thigh.L", Lknee="shin.L", Lankle="foot.L", Ltoe="toe.L",
                      Rhip="thigh.R", Rknee="shin.R", Rankle="foot.R", Rtoe="toe.R"),
                 unit=1.0, world=((0, 1, 0), (1, 0, 0)), posed=((0, 1, 0), (1, 0, 0)),
                 order="YXZ")
# Bones along local x as LAFAN1, but the legs folded about the left axis: SMPL's knees would bend
# backwards under LAFAN1's fold, which the importer sees from the motion.
LEFT_FOLD = RigSpec(LAFAN.names, unit=0.01, world=((0, 1, 0), (1, 0, 0)),
                    posed=((1, 0, 0), (0, 0, 1)), order="ZYX", fold="left")
# Blender's own BVH export writes the rest in world axes: rigify's names on a standing T-pose.
RIGIFY_TPOSE = RigSpec(RIGIFY.names, unit=1.0, world=((0, 1, 0), (1, 0, 0)), order="ZXY")
RIGS = {"lafan": LAFAN, "lafan_left_fold": LEFT_FOLD, "vicon": VICON, "vicon_ab": VICON_AB,
        "rigify": RIGIFY, "rigify_tpose": RIGIFY_TPOSE}
UNIT_NAME = {0.01: "cm", 0.0254: "inch", 1.0: "m"}


def _write(tmp_path, key):
    spec = RIGS[key]
    kw = {}
    if key == "vicon":
        kw = dict(crlf=True, tabs=True)
    if key == "vicon_ab":
        kw = dict(frames_line=T - 1)  # the exporter's miscount: one line more than it says
    return spec.write(tmp_path / f"{key}.bvh", **kw)


@pytest.fixture(scope="module", params=sorted(RIGS))
def imported(request, tmp_path_factory):
    key = request.param
    path = _write(tmp_path_factory.mktemp(key), key)
    with pytest.warns(UserWarning, match="motion lines") if key == "vicon_ab" else _nothing():
        clip = load_bvh(path)
    pos = P.np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                               S.REST_OFFSETS)
    return key, clip, pos


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_the_map_names_each_rigs_own_joints(imported):
    key, clip, _ = imported
    spec = RIGS[key]
    n = spec.names
    m = dict(item.split("=", 1) for item in clip.meta["joint_map"])
    assert clip.meta["rig"] == ("lafan" if key.startswith("lafan") else "auto")
    expect = {"Pelvis": "pelvis", "L_Hip": "Lhip", "R_Hip": "Rhip", "L_Knee": "Lknee",
              "R_Knee": "Rknee", "L_Ankle": "Lankle", "R_Ankle": "Rankle", "Neck": "neck",
              "Head": "head", "L_Collar": "Lcollar", "R_Collar": "Rcollar",
              "L_Shoulder": "Lshoulder", "R_Shoulder": "Rshoulder", "L_Elbow": "Lelbow",
              "R_Elbow": "Relbow", "L_Wrist": "Lwrist", "R_Wrist": "Rwrist", "Spine3": "spine2",
              "Spine1": "spine0"}
    for smpl, role in expect.items():
        assert m[smpl] == n[role], (smpl, m.get(smpl))
    if "Ltoe" in n:
        assert m["L_Foot"] == n["Ltoe"] and m["R_Foot"] == n["Rtoe"]


def test_units_and_height(imported):
    key, clip, _ = imported
    spec = RIGS[key]
    assert clip.meta["units"] == UNIT_NAME[spec.unit]
    spine = sum(v for k, v in enumerate(SPINE) if f"spine{k}" in spec.names)
    height = THIGH + SHIN + spine + NECK + HEAD  # pelvis -> head plus the legs
    assert clip.meta["height_m"] == pytest.approx(height, abs=2e-3)
    assert clip.fps == FPS and clip.num_frames == T


def test_upright_on_the_floor_walking_forward(imported):
    _, clip, pos = imported
    trunk = pos[:, J["Neck"]] - pos[:, J["Pelvis"]]
    cos = trunk[:, 2] / np.linalg.norm(trunk, axis=-1)
    assert np.degrees(np.arccos(cos.min())) < 12.0  # SMPL's own spine leans a few degrees
    # Standing on straight legs: the right leg (never bent) hangs straight down.
    leg = pos[:, J["R_Ankle"]] - pos[:, J["R_Hip"]]
    np.testing.assert_allclose(leg / np.linalg.norm(leg, axis=-1, keepdims=True),
                               np.tile([0, 0, -1.0], (T, 1)), atol=1e-3)
    sole = P.lowest_sole_height(pos)
    assert abs(np.percentile(sole, 2)) < 1e-3 and sole.min() > -0.01
    assert 0.85 < pos[0, J["Pelvis"], 2] < 1.0
    # Forward is our +x; the speed is the file's, sized to the SMPL body (leg length ratio).
    step = np.diff(np.asarray(clip.root_pos)[:, :2], axis=0) * FPS
    ratio = RT.smpl_leg_length() / (THIGH + SHIN)
    np.testing.assert_allclose(step, np.tile([SPEED * ratio, 0.0], (T - 1, 1)), atol=1e-3)
    # Toes ahead of the ankles at rest.
    assert pos[0, J["L_Foot"], 0] > pos[0, J["L_Ankle"], 0] + 0.05


def test_known_pose_left_knee_bent_90_degrees(imported):
    _, clip, pos = imported
    q = np.asarray(clip.local_rot)[BENT, J["L_Knee"]]
    angle = np.degrees(2 * np.arccos(min(1.0, abs(q[0]))))
    # SMPL's rest shin already bends 9 degrees from its thigh's line (mostly sideways, 5.5 of them
    # backwards): its knee turns by a little less than 90 degrees to put the shin at 90 degrees.
    assert angle == pytest.approx(84.5, abs=1.0)
    axis = np.sign(q[0]) * q[1:] / np.linalg.norm(q[1:])
    assert axis[1] > 0.98  # +y flexes SMPL's knee (the foot moves backwards)
    # Thigh vertical, shin horizontal pointing backwards (-x) at SMPL's shin length.
    shin = np.linalg.norm(S.REST_OFFSETS[J["L_Ankle"]])
    np.testing.assert_allclose(pos[BENT, J["L_Ankle"]] - pos[BENT, J["L_Knee"]], [-shin, 0, 0],
                               atol=2e-3)
    thigh = pos[BENT, J["L_Knee"]] - pos[BENT, J["L_Hip"]]
    assert thigh[2] / np.linalg.norm(thigh) < -0.999
    # The other knee stays straight, and both are at frame 0: SMPL's knee turns by its own rest
    # bend (thigh and shin 8.8 degrees apart), straightening it as the rig's straight leg is.
    rest = S.Skeleton().rest_positions()
    u, v = (rest[J["L_Knee"]] - rest[J["L_Hip"]], rest[J["L_Ankle"]] - rest[J["L_Knee"]])
    rest_bend = np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))
    for t, j in ((BENT, "R_Knee"), (0, "L_Knee"), (0, "R_Knee")):
        q = np.asarray(clip.local_rot)[t, J[j]]
        assert np.degrees(2 * np.arccos(min(1.0, abs(q[0])))) == pytest.approx(rest_bend, abs=0.3)
        leg = pos[t, J[j.replace("Knee", "Ankle")]] - pos[t, J[j.replace("Knee", "Hip")]]
        assert leg[2] / np.linalg.norm(leg) < -0.9999, (t, j)


# --- what the check and the mapper refuse --------------------------------------------------------


def test_wrong_up_axis_is_an_error_that_says_what_to_try(tmp_path):
    path = _write(tmp_path, "lafan")
    for up in ("z", "-y", "-z"):
        with pytest.raises(ClipError) as e:
            load_bvh(path, up=up)
        msg = str(e.value)
        assert msg.startswith(path) and "does not look like a human body" in msg, msg
        assert "--up-axis" in msg and "--units" in msg and "rig-map" in msg
    with pytest.raises(ClipError, match="left axis"):  # x is this file's left
        load_bvh(path, up="x")


def test_the_error_names_the_up_axis_that_would_pass(tmp_path):
    # Rest offsets y up (a T-pose), but the root turns the whole take to z up (+90 degrees about
    # x), as some exporters write: the rest pose's "up" is wrong for the motion.
    spec = RigSpec(VICON.names, unit=0.01, world=VICON.world, order="ZXY",
                   turn=_rot([1, 0, 0], 90.0))
    path = spec.write(tmp_path / "turned.bvh")
    with pytest.raises(ClipError) as e:
        load_bvh(path)
    msg = str(e.value)
    assert "read from the file was y; with --up-axis=z the motion passes" in msg, msg
    clip = load_bvh(path, up="z")
    pos = P.np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                               S.REST_OFFSETS)
    assert pos[0, J["Head"], 2] > pos[0, J["Pelvis"], 2] + 0.5


def test_a_take_lying_on_the_floor_is_not_stood_up(tmp_path):
    # LAFAN1's rig on its back for the whole take (-90 degrees about left: the head along -z, the
    # front up), sliding head first along the floor: the pelvis -> head direction says "up is
    # -z", the floor (the lowest joint's level, constant along y only) says y.
    spec = RigSpec(LAFAN.names, unit=0.01, world=LAFAN.world, posed=LAFAN.posed, order="ZYX",
                   turn=_rot([1, 0, 0], -90.0), root=lambda t: (0.0, 0.12, -0.5 * t / FPS),
                   bend=False)  # (a knee bent the rig's way would go into the floor)
    clip = load_bvh(spec.write(tmp_path / "lying.bvh"))
    pos = P.np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                               S.REST_OFFSETS)
    assert pos[..., 2].max() < 0.6  # on the floor, not stood up
    trunk = pos[:, J["Neck"]] - pos[:, J["Pelvis"]]
    assert np.all(np.abs(trunk[:, 2]) / np.linalg.norm(trunk, axis=-1) < 0.2)  # horizontal
    # Facing up: SMPL's pelvis forward axis points up.
    fwd = P.np_quat_rotate(np.asarray(clip.local_rot)[:, 0], np.array([1.0, 0.0, 0.0]))
    assert np.all(fwd[:, 2] > 0.95)


def test_wrong_units_is_an_error_naming_the_legs(tmp_path):
    path = _write(tmp_path, "lafan")
    with pytest.raises(ClipError, match=r"legs are 85 m long .*read in m.*--units"):
        load_bvh(path, units="m")
    assert load_bvh(path, units="cm").meta["units"] == "cm"
    with pytest.raises(ClipError, match="units 'furlong'"):
        load_bvh(path, units="furlong")


def test_the_check_passes_a_clip_lying_on_the_floor_and_can_be_turned_off(tmp_path):
    from mjxrestore.motion.plausibility import body_problems

    # A standing clip turned to lie on its back on the floor (trunk horizontal, all low).
    path = _write(tmp_path, "vicon")
    clip = load_bvh(path)
    pos = P.np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                               S.REST_OFFSETS)
    pos = pos - pos[:, :1] * [1, 1, 0]  # in place
    lying = pos[..., [2, 1, 0]]  # x <-> z: the head along +x
    lying[..., 2] += 0.1 - lying[..., 2].min()
    assert body_problems(lying) == []
    lifted = lying.copy()
    lifted[..., 2] += 1.5  # the same body floating 1.5 m up: never upright, not on the floor
    assert "never upright" in body_problems(lifted)[0]
    upside_down = pos.copy()
    upside_down[..., 2] = 2.0 - upside_down[..., 2]
    assert body_problems(upside_down)


def test_unmappable_rigs_stay_a_clear_error(tmp_path):
    names, parents, offsets, _ = VICON.skeleton()
    bad = [n.replace("L", "").replace("R", "") for n in names]  # no side marks at all
    with pytest.raises(ClipError, match="no joint name marks a side"):
        automap.auto_map(bad, parents, offsets, "x.bvh")
    # Legs named as arms where the tree puts legs: the part words contradict the tree.
    roles = [VICON.names.get(n, n) for n in names]
    swapped = [r.replace("Knee", "Elbow") if "Knee" in r else r for r in roles]
    with pytest.raises(ClipError, match="named like an arm part"):
        automap.auto_map(swapped, parents, offsets, "x.bvh")


@pytest.mark.parametrize("name,side", [
    ("LeftUpLeg", "L"), ("RightHand", "R"), ("HipLeft", "L"), ("Left_Hip", "L"), ("L_Hip", "L"),
    ("l_hip", "L"), ("hip_r", "R"), ("thigh.L", "L"), ("upper_arm.R", "R"), ("Hip L", "L"),
    ("LHipJoint", "L"), ("RThigh", "R"), ("mixamorig:LeftArm", "L"), ("LeftUp", "L"),
    ("RightUp", "R"), ("Hips", None), ("LowerBack", None), ("Root", None), ("spine.001", None),
    ("Neck", None), ("Reference", None),
])
def test_side_marks(name, side):
    assert automap.side_of(name) == side


def test_hip_means_thigh_and_shoulder_means_upper_arm_by_position(tmp_path):
    names, parents, offsets, _ = VICON.skeleton()
    real = [VICON.names.get(n, n) for n in names]
    m = automap.auto_map(real, parents, offsets, "vicon.bvh")
    assert m["L_Hip"] == "LeftHip" and m["L_Knee"] == "LeftKnee" and m["L_Ankle"] == "LeftAnkle"
    assert m["L_Collar"] == "LeftCollar" and m["L_Shoulder"] == "LeftShoulder"
    assert m["Spine1"] == "Chest" and m["Spine3"] == "Chest2" and "Spine2" not in m
    # A root joint above the hips (exporters' "Reference") changes nothing.
    ref = ["Reference"] + real
    m2 = automap.auto_map(ref, [-1] + [p + 1 for p in parents], np.vstack([[0, 0, 0], offsets]))
    assert m2 == m


# --- what real exporters write -------------------------------------------------------------------


def test_reader_takes_what_exporters_write(tmp_path):
    text = (tmp_path / "v.bvh")
    VICON.write(text)
    src = text.read_text()
    # Blank lines, trailing spaces and tabs, 'End site' spellings, a BOM, 'Frames 40' headers.
    src = src.replace("End Site", "End site", 1).replace("\n{", "\n\n{\t ", 3)
    src = src.replace("Frames: 40", "Frames 40")
    body = src.split("Frame Time:")
    src = body[0] + "Frame Time:" + body[1].replace("\n", " \t\n\n", 5)
    (tmp_path / "w.bvh").write_bytes(b"\xef\xbb\xbf" + src.encode())
    a, b = load_bvh(str(tmp_path / "v.bvh")), load_bvh(str(tmp_path / "w.bvh"))
    np.testing.assert_allclose(np.asarray(a.local_rot), np.asarray(b.local_rot), atol=1e-6)
    # A count far off the lines present is still refused (a truncated file).
    short = src.replace("Frames 40", "Frames 80")
    (tmp_path / "s.bvh").write_text(short)
    with pytest.raises(ClipError, match="'Frames: 80' but the file has 40 motion lines"):
        parse_bvh(str(tmp_path / "s.bvh"))


def test_position_channels_on_every_joint_or_only_the_root_give_the_same_motion(tmp_path):
    only_root = RigSpec(VICON.names, unit=0.01, world=VICON.world, order="ZXY")
    a = load_bvh(VICON.write(tmp_path / "all.bvh"))
    b = load_bvh(only_root.write(tmp_path / "root.bvh"))
    np.testing.assert_allclose(np.asarray(a.local_rot), np.asarray(b.local_rot), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a.root_pos), np.asarray(b.root_pos), atol=1e-6)


def test_restore_commands_take_the_import_options(tmp_path, capsys):
    """restore, restore-many, correct and adapt read a file with the same options as info and
    convert (--up-axis, --units, --rig-map, --format, ...): the turned take that is refused as it
    comes names --up-axis=z, and that option reaches the loader of every one of them."""
    from mjxrestore import cli

    spec = RigSpec(VICON.names, unit=0.01, world=VICON.world, order="ZXY",
                   turn=_rot([1, 0, 0], 90.0))
    path = spec.write(tmp_path / "turned.bvh")
    parser = cli.build_parser()
    for argv in (["restore", path, "--out", "o"], ["restore-many", path, "--out", "o"],
                 ["correct", path, "--out", "o", "--keypoints", "k.json"],
                 ["adapt", path, "--out", "o.npz"], ["info", path],
                 ["convert", path, "o.npz"], ["render", path, "--out", "o.mp4"]):
        args = parser.parse_args(argv + ["--up-axis=z", "--units", "cm", "--format", "bvh"])
        assert cli._load_options(args) == {"format": "bvh", "up": "z", "units": "cm"}, argv
    # Refused as it comes (before anything compiles), with the option that would pass ...
    assert cli.main(["restore-many", path, "--out", str(tmp_path / "a"), "--keep-going"]) != 0
    printed = capsys.readouterr()
    assert "with --up-axis=z the motion passes" in printed.out + printed.err
    # ... which restore-many hands to its loader: the take loads (and is left out of nothing).
    from mjxrestore.pipeline import restore_many

    failed = []
    with pytest.raises(ValueError, match="no input loaded"):
        restore_many([path], keep_going=True, failed=failed, progress=False)
    assert len(failed) == 1 and "--up-axis=z" in failed[0]["error"]
    # With the option the take loads; the run then stops at the next check, the policy (a
    # missing file here, so that nothing compiles), not at the clip.
    with pytest.raises(Exception) as e:
        restore_many([path], policy=str(tmp_path / "missing.msgpack"), progress=False,
                     load_options={"up": "z"})
    assert "missing.msgpack" in str(e.value) and "up-axis" not in str(e.value), e.value
