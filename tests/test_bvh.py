"""BVH: the parser on hand-written files (channel order, position channels, End Sites, errors with
line numbers), the CMU clips retargeted to SMPL-24 (checked against what the data shows), rig
detection, user maps and the save -> load round trip."""

import re

import numpy as np
import pytest
import yaml

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import processing as P
from mjxrestore.motion import retarget as RT
from mjxrestore.motion import rig as RIG
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.formats.bvh import calibration_frame, load_bvh, parse_bvh, save_bvh
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.kinematics import joint_positions

J = S.JOINT_INDEX

SMALL = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT child
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
1 2 3 90 0 0 0 0 0
1 2 3 0 0 0 90 0 0
0 0 0 90 90 0 0 0 0
"""


def write(tmp_path, text, name="m.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_parser_channel_order_and_end_sites(tmp_path):
    bvh = parse_bvh(write(tmp_path, SMALL))
    assert bvh.rig.names == ("root", "child", "child_End")
    assert bvh.rig.parents == (-1, 0, 1)
    assert bvh.fps == 2.0 and bvh.motion.shape == (3, 9)
    rot, trans = bvh.local_motion()
    pos, _ = RT.source_fk(bvh.rig, trans[:, 0], rot)
    pos = np.asarray(pos)
    # Frame 0: root at (1, 2, 3) turned 90 deg about y, which leaves the y-pointing bones alone.
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, 12, 3], [1, 17, 3]], atol=1e-5)
    # Frame 1: child turned +90 deg about z: its bone (0, 5, 0) -> (-5, 0, 0).
    np.testing.assert_allclose(pos[1, 2], [-4, 12, 3], atol=1e-5)
    # Frame 2: "Yrotation Xrotation" 90, 90 is Ry Rx: (0, 10, 0) -Rx-> (0, 0, 10) -Ry-> (10, 0, 0).
    # (The other order would give (0, 0, 10).)
    np.testing.assert_allclose(pos[2, 1], [10, 0, 0], atol=1e-5)


def test_position_channels_replace_the_offset(tmp_path):
    text = SMALL.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                         "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    rows = "1 2 3 0 0 0 0 20 0 0 0 0\n" * 3
    text = text.split("Frame Time: 0.5\n")[0] + "Frame Time: 0.5\n" + rows
    bvh = parse_bvh(write(tmp_path, text))
    rot, trans = bvh.local_motion()
    pos, _ = RT.source_fk(bvh.rig, trans[:, 0], rot, trans)
    np.testing.assert_allclose(np.asarray(pos)[0, 1], [1, 22, 3], atol=1e-5)


@pytest.mark.parametrize("old,new,line,what", [
    ("OFFSET 0 10 0", "OFFSET 0 10", 9, "expected a number for OFFSET of 'child'"),
    ("Zrotation Xrotation Yrotation", "Zrotation Wrotation Yrotation", 9, "unknown channel"),
    ("1 2 3 0 0 0 90 0 0", "1 2 3 0 0 0 90 0", 20, "motion frame 1 has 8 values"),
    ("1 2 3 0 0 0 90 0 0", "1 2 3 0 0 x 90 0 0", 20, "must be numbers"),
    ("Frames: 3", "Frames: 30", 17, "'Frames: 30' but the file has 3"),
    ("Frame Time: 0.5", "Frame Tim 0.5", 18, "expected 'Frame Time:"),
    ("HIERARCHY", "HIERARCHIE", 1, "expected 'HIERARCHY'"),
    ("    End Site", "    End Sight", 10, "expected 'End Site'"),
])
def test_malformed_files_name_file_and_line(tmp_path, old, new, line, what):
    assert old in SMALL
    path = write(tmp_path, SMALL.replace(old, new, 1))
    with pytest.raises(ClipError) as e:
        parse_bvh(path)
    msg = str(e.value)
    assert msg.startswith(path) and f"line {line}:" in msg and what in msg, msg


def test_truncated_hierarchy(tmp_path):
    path = write(tmp_path, SMALL.split("MOTION")[0].rsplit("}", 2)[0])
    with pytest.raises(ClipError, match="unexpected end of file"):
        parse_bvh(path)


def test_unknown_rig_lists_its_joints(tmp_path):
    path = write(tmp_path, SMALL)
    with pytest.raises(ClipError) as e:
        load_bvh(path)
    msg = str(e.value)
    assert "unknown rig" in msg and "root, child, child_End" in msg and "YAML" in msg


# --- the CMU clips ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cmu(motions_dir):
    return {n: load_bvh(motions_dir / "cmu" / f"{n}.bvh", fps=30) for n in ("01_01", "01_03")}


@pytest.fixture(scope="module")
def cmu_pos(cmu):
    return {n: np.asarray(joint_positions(c)) for n, c in cmu.items()}


def test_cmu_loads_as_cmu_rig(cmu):
    for name, frames in (("01_01", 2752), ("01_03", 4511)):
        c = cmu[name]
        assert c.meta["rig"] == "cmu" and c.meta["source_fps"] == 120.0 and c.fps == 30.0
        # The calibration T-pose in frame 0 is dropped; 120 fps -> 30 fps over (frames - 2) / 120 s.
        assert c.meta["dropped_first_frame"]
        assert c.num_frames == (frames - 2) // 4 + 1
        assert np.all(np.isfinite(c.local_rot)) and np.all(np.isfinite(c.root_pos))


def test_cmu_bone_lengths_constant(cmu_pos):
    for pos in cmu_pos.values():
        bones = np.linalg.norm(pos[:, 1:] - pos[:, list(S.PARENTS[1:])], axis=-1)
        rest = np.linalg.norm(S.REST_OFFSETS[1:], axis=-1)
        np.testing.assert_allclose(bones, np.broadcast_to(rest, bones.shape), atol=1e-5)


def test_cmu_feet_on_the_floor(cmu_pos):
    for pos in cmu_pos.values():
        sole = np.asarray(P.lowest_sole_height(pos))
        assert abs(np.percentile(sole, 5)) < 0.03
        assert sole.min() > -0.05
        # Standing/walking on the ground for most of the clip: half the frames within 3.5 cm.
        assert np.median(sole) < 0.035


def test_cmu_body_upright_and_moving_forward(cmu, cmu_pos):
    for name, c in cmu.items():
        pos = cmu_pos[name]
        # Head above the pelvis throughout (01_03 bends over while climbing: down to ~0.23 m).
        head = pos[:, J["Head"], 2] - pos[:, J["Pelvis"], 2]
        assert head.min() > 0.2 and np.median(head) > 0.5
        z = np.asarray(c.root_pos)[:, 2]
        # Upright: the pelvis is 0.8-1.0 m high for most of the clip (the subjects also climb).
        assert 0.85 < np.median(z) < 1.0 and z.min() > 0.7
        # Frames where the pelvis moves faster than 0.5 m/s: the body moves along its forward (+x)
        # axis (a sign error in the axes would give -1).
        root = np.asarray(c.root_pos)
        vel = np.diff(root[:, :2], axis=0) * c.fps
        speed = np.linalg.norm(vel, axis=-1)
        x_axis = np.tile([1.0, 0.0, 0.0], (c.num_frames - 1, 1))
        fwd = np.asarray(R.quat_rotate(c.local_rot[:-1, 0], x_axis))[:, :2]
        m = speed > 0.5
        cos = np.sum(fwd[m] * vel[m], axis=-1) / (np.linalg.norm(fwd[m], axis=-1) * speed[m])
        assert m.sum() > 100 and np.median(cos) > 0.9
    # 01_01 travels: its pelvis ends ~3 m from where it started (forward jumps).
    r = np.asarray(cmu["01_01"].root_pos)
    assert np.linalg.norm(r[-1, :2] - r[0, :2]) > 2.5


def test_cmu_first_frame_is_a_t_pose_then_arms_come_down(motions_dir):
    for name in ("01_01", "01_03"):
        kept = load_bvh(motions_dir / "cmu" / f"{name}.bvh", first_frame="keep")
        assert not kept.meta["dropped_first_frame"]
        pos = np.asarray(joint_positions(kept))
        arm = (np.linalg.norm(S.REST_OFFSETS[J["L_Elbow"]])
               + np.linalg.norm(S.REST_OFFSETS[J["L_Wrist"]]))
        for side, sign in (("L_", 1.0), ("R_", -1.0)):
            d = pos[0, J[side + "Wrist"]] - pos[0, J[side + "Shoulder"]]
            # Frame 0 of the CMU conversions is the calibration T-pose: arm straight out sideways.
            assert sign * d[1] > 0.95 * arm and abs(d[2]) < 0.1 and abs(d[0]) < 0.1
            # Later the arms mostly hang (01_03 climbs with its arms up a quarter of the time):
            # wrists below the shoulders in most frames.
            below = pos[1:, J[side + "Wrist"], 2] < pos[1:, J[side + "Shoulder"], 2]
            assert below.mean() > 0.7


def test_calibration_frame_detection(cmu):
    # The default load drops the T-pose: the clip now starts in motion (no jump at frame 0).
    for c in cmu.values():
        rot = np.asarray(c.local_rot)
        assert not calibration_frame(rot)
        # Put a T-pose (identity rotations) back in front: detected.
        tpose = np.tile([1.0, 0.0, 0.0, 0.0], (1, rot.shape[1], 1)).astype(rot.dtype)
        assert calibration_frame(np.concatenate([tpose, rot]))
    # A frame-0 change no larger than the clip's own changes is motion, not calibration.
    rot = np.asarray(cmu["01_01"].local_rot)
    assert not calibration_frame(np.concatenate([rot[:1], rot]))


def test_first_frame_modes(cmu_short):
    auto, kept = load_bvh(cmu_short), load_bvh(cmu_short, first_frame="keep")
    dropped = load_bvh(cmu_short, first_frame="drop")
    assert auto.meta["dropped_first_frame"] and not kept.meta["dropped_first_frame"]
    assert kept.num_frames == auto.num_frames + 1 == dropped.num_frames + 1
    np.testing.assert_allclose(np.asarray(auto.local_rot), np.asarray(kept.local_rot)[1:],
                               atol=1e-6)
    with pytest.raises(ValueError, match="first_frame"):
        load_bvh(cmu_short, first_frame="skip")


# --- rig detection, user maps -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cmu_short(motions_dir, tmp_path_factory):
    """The first 120 frames of 01_01 (1 s) as a small BVH file."""
    text = (motions_dir / "cmu" / "01_01.bvh").read_text()
    head, motion = text.split("MOTION")
    rows = [r for r in motion.splitlines()[3:] if r.strip()][:120]
    path = tmp_path_factory.mktemp("cmu") / "short.bvh"
    path.write_text(head + "MOTION\nFrames: 120\nFrame Time: .0083333\n" + "\n".join(rows) + "\n")
    return path


def test_user_yaml_map_on_a_renamed_rig(cmu_short, tmp_path):
    text = cmu_short.read_text()
    renamed = re.sub(r"\b(ROOT|JOINT) (\w+)", r"\1 bone_\2", text)
    path = tmp_path / "renamed.bvh"
    path.write_text(renamed)
    with pytest.raises(ClipError, match="unknown rig.*bone_Hips, bone_LHipJoint"):
        load_bvh(path)
    cmu_map = RIG.builtin_map("cmu")
    yml = tmp_path / "map.yaml"
    yml.write_text(yaml.safe_dump({k: "bone_" + v for k, v in cmu_map.items()}))
    a = load_bvh(cmu_short)
    b = load_bvh(path, rig_map=str(yml))
    assert b.meta["rig"] == f"file:{yml}"
    np.testing.assert_allclose(np.asarray(joint_positions(b)), np.asarray(joint_positions(a)),
                               atol=1e-5)
    # A map naming an SMPL joint that does not exist is refused with the SMPL names listed.
    yml.write_text(yaml.safe_dump({"Pelvis": "bone_Hips", "L_Toe": "bone_LeftToeBase"}))
    with pytest.raises(ClipError, match="unknown SMPL joint names \\['L_Toe'\\].*L_Hip"):
        load_bvh(path, rig_map=str(yml))


@pytest.fixture(scope="module")
def dm_backflip(motions_dir):
    return load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_backflip.txt")


@pytest.mark.parametrize("up", ["y", "z"])
def test_save_load_round_trip(dm_backflip, tmp_path, up):
    path = str(tmp_path / f"flip_{up}.bvh")
    save_bvh(dm_backflip, path, up=up)
    back = load_bvh(path)
    assert back.meta["rig"] == "smpl" and back.fps == dm_backflip.fps
    assert back.num_frames == dm_backflip.num_frames
    np.testing.assert_allclose(np.asarray(joint_positions(back)),
                               np.asarray(joint_positions(dm_backflip)), atol=1e-4)
    np.testing.assert_allclose(np.asarray(back.root_pos), np.asarray(dm_backflip.root_pos),
                               atol=1e-5)


def test_saved_heights_are_kept_for_the_smpl_rig(dm_backflip, tmp_path):
    """Our own export keeps a clip's floating offset (ground=None means off for the smpl rig)."""
    lifted = dm_backflip.replace(root_pos=np.asarray(dm_backflip.root_pos) + [0.0, 0.0, 0.3])
    path = str(tmp_path / "lifted.bvh")
    save_bvh(lifted, path)
    np.testing.assert_allclose(np.asarray(load_bvh(path).root_pos), np.asarray(lifted.root_pos),
                               atol=1e-5)
    grounded = load_bvh(path, ground=True)
    assert grounded.meta["ground_shift"] == pytest.approx(-0.3, abs=0.01)


# Mixamo and LaFAN names for the SMPL joints their maps leave out.
_EXTRA = {"mixamo": {"L_Hand": "LeftHandIndex1", "R_Hand": "RightHandIndex1"},
          "lafan": {"L_Hand": "LeftHandEnd", "R_Hand": "RightHandEnd"}}


@pytest.mark.parametrize("rig,prefix", [("mixamo", "mixamorig:"), ("lafan", "")])
def test_mixamo_and_lafan_rigs_are_recognised(dm_backflip, tmp_path, rig, prefix):
    """The SMPL skeleton written under another rig's joint names is recognised as that rig and gives
    back the same body (hands aside: those rigs' maps end at the wrist)."""
    path = tmp_path / "smpl.bvh"
    save_bvh(dm_backflip.slice(0, 10), str(path))
    names = {**RIG.builtin_map(rig), **_EXTRA[rig]}
    text = path.read_text()
    text = re.sub(r"\b(ROOT|JOINT) (\w+)", lambda m: f"{m[1]} {prefix}{names[m[2]]}", text)
    other = tmp_path / f"{rig}.bvh"
    other.write_text(text)
    clip = load_bvh(other, ground=False)
    assert clip.meta["rig"] == rig
    want = np.asarray(joint_positions(dm_backflip.slice(0, 10)))
    got = np.asarray(joint_positions(clip))
    body = [j for j in range(S.NUM_JOINTS) if S.JOINT_NAMES[j] not in ("L_Hand", "R_Hand")]
    np.testing.assert_allclose(got[:, body], want[:, body], atol=1e-4)
