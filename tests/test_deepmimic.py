"""DeepMimic humanoid3d clips as SMPL-24: all 15 shipped clips (loaded once), the rest pose and knee
axes on hand-made frames, and errors on malformed files."""

import json

import numpy as np
import pytest

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import processing as P
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.formats.deepmimic import FRAME_WIDTH, load_deepmimic
from mjxrestore.motion.kinematics import forward_kinematics, joint_positions

J = S.JOINT_INDEX
NAMES = ("backflip", "cartwheel", "crawl", "dance_a", "dance_b", "getup_facedown", "getup_faceup",
         "jump", "kick", "punch", "roll", "run", "spin", "spinkick", "walk")


@pytest.fixture(scope="module")
def clips(motions_dir):
    return {n: load_deepmimic(motions_dir / "deepmimic" / f"humanoid3d_{n}.txt") for n in NAMES}


@pytest.fixture(scope="module")
def positions(clips):
    return {n: np.asarray(joint_positions(c)) for n, c in clips.items()}


def _rows(motions_dir, name):
    return json.loads((motions_dir / "deepmimic" / f"humanoid3d_{name}.txt").read_text())


def test_all_clips_load_resampled_with_loop_kept(clips, motions_dir):
    for name, c in clips.items():
        data = _rows(motions_dir, name)
        dur = float(np.sum(np.asarray(data["Frames"])[:-1, 0]))
        assert c.fps == 30.0 and c.meta["loop"] == data["Loop"]
        assert c.meta["source_duration"] == pytest.approx(dur)
        # Output frames at 0, 1/30, ... up to the source's last time (processing's tolerance).
        assert c.num_frames == int(np.floor(dur * 30 + P._TIME_TOL * 30)) + 1, name
        assert np.all(np.isfinite(c.local_rot)) and np.all(np.isfinite(c.root_pos))
    assert clips["walk"].meta["loop"] == "wrap" and clips["kick"].meta["loop"] == "none"


def test_bone_lengths_constant(positions):
    rest = np.linalg.norm(S.REST_OFFSETS[1:], axis=-1)
    for pos in positions.values():
        bones = np.linalg.norm(pos[:, 1:] - pos[:, list(S.PARENTS[1:])], axis=-1)
        np.testing.assert_allclose(bones, np.broadcast_to(rest, bones.shape), atol=1e-5)


def test_feet_on_the_floor(positions):
    for name, pos in positions.items():
        sole = np.asarray(P.lowest_sole_height(pos))
        assert abs(np.percentile(sole, 5)) < 0.03 and sole.min() > -0.05, name
    for name in ("walk", "run"):
        sole = np.asarray(P.lowest_sole_height(positions[name]))
        # Walking, a foot is always on the ground: the lowest sole stays within 2.5 cm of it. The
        # run has flight phases (up to ~15 cm).
        assert sole.max() < (0.025 if name == "walk" else 0.2), name


def test_backflip_turns_once_backwards_about_the_lateral_axis(clips):
    c = clips["backflip"]
    _, rot = forward_kinematics(c.root_pos, c.local_rot)
    q = np.asarray(rot[:, J["Pelvis"]])
    # World angular velocity between frames, projected on the pelvis's lateral (left, +y) axis.
    w = np.asarray(R.quat_to_axis_angle(R.quat_mul(q[1:], R.quat_conj(q[:-1]))))
    lateral = np.asarray(R.quat_rotate(q[:-1], np.tile([0.0, 1.0, 0.0], (len(q) - 1, 1))))
    pitch = float(np.sum(w * lateral))
    # A rotation about +y by a positive angle tips the head forward, so a backflip is negative.
    assert -2.5 * np.pi < pitch < -1.5 * np.pi
    # Nothing of the sort while walking.
    cw = clips["walk"]
    _, rw = forward_kinematics(cw.root_pos, cw.local_rot)
    qw = np.asarray(rw[:, 0])
    ww = np.asarray(R.quat_to_axis_angle(R.quat_mul(qw[1:], R.quat_conj(qw[:-1]))))
    assert abs(np.sum(ww[:, 1])) < 0.5


def test_walk_goes_forward_upright_with_arms_down(clips, positions):
    c, pos = clips["walk"], positions["walk"]
    root = np.asarray(c.root_pos)
    # DeepMimic's walker faces +x, our forward: it covers ~1.1 m along +x in 1.25 s, straight.
    assert root[-1, 0] - root[0, 0] > 1.0 and abs(root[-1, 1] - root[0, 1]) < 0.1
    fwd = np.asarray(R.quat_rotate(c.local_rot[:, 0], np.tile([1.0, 0.0, 0.0], (c.num_frames, 1))))
    assert np.all(fwd[:, 0] > 0.95)
    assert np.all((root[:, 2] > 0.85) & (root[:, 2] < 1.0))
    assert np.all(pos[:, J["Head"], 2] > pos[:, J["Pelvis"], 2] + 0.45)
    for side in ("L_", "R_"):
        # Arms hang: the wrists are well below the shoulders in every frame.
        assert np.all(pos[:, J[side + "Wrist"], 2] < pos[:, J[side + "Shoulder"], 2] - 0.3)
    # Left is left: the left hip is at +y of the right hip in the pelvis frame.
    across = pos[:, J["L_Hip"]] - pos[:, J["R_Hip"]]
    hips = np.asarray(R.quat_rotate_inv(c.local_rot[:, 0], across))
    assert np.all(hips[:, 1] > 0.1)


def test_knees_bend_forward_only(clips):
    """The knee hinge maps onto SMPL's knee flexion about +y (shin swinging back): the y hinge angle
    never hyperextends and bends by > 1 rad while walking."""
    for name in ("walk", "jump", "kick", "punch", "dance_a"):
        q = clips[name].local_rot[:, [J["L_Knee"], J["R_Knee"]]]
        ang = np.asarray(R.quat_to_hinge_xyz(q))
        assert ang[..., 1].min() > -0.15, name
    walk = np.asarray(R.quat_to_hinge_xyz(clips["walk"].local_rot[:, [J["L_Knee"], J["R_Knee"]]]))
    assert walk[..., 1].max() > 1.0


def _write(tmp_path, frames, loop="none", name="m.txt"):
    p = tmp_path / name
    p.write_text(json.dumps({"Loop": loop, "Frames": frames}))
    return p


def _pose_row(duration=0.05, root=(0.0, 0.9, 0.0), right_knee=0.0, right_elbow=0.0):
    q = [1.0, 0.0, 0.0, 0.0]
    # duration, root, root quat, chest, neck, r hip, r knee, r ankle, r shoulder, r elbow, l hip,
    # l knee, l ankle, l shoulder, l elbow
    return [duration, *root, *q, *q, *q, *q, right_knee, *q, *q, right_elbow, *q, 0.0, *q, *q, 0.0]


def test_rest_pose_hangs_the_arms_and_stands_straight(tmp_path):
    path = _write(tmp_path, [_pose_row() for _ in range(4)])
    c = load_deepmimic(path, fps=20)
    assert c.num_frames == 4  # 0.15 s at 20 fps -> 0, 0.05, 0.1, 0.15
    pos = np.asarray(joint_positions(c))[0]
    off = np.linalg.norm(S.REST_OFFSETS, axis=-1)
    for side in ("L_", "R_"):
        np.testing.assert_allclose(pos[J[side + "Elbow"]] - pos[J[side + "Shoulder"]],
                                   [0, 0, -off[J[side + "Elbow"]]], atol=1e-5)
        np.testing.assert_allclose(pos[J[side + "Wrist"]] - pos[J[side + "Elbow"]],
                                   [0, 0, -off[J[side + "Wrist"]]], atol=1e-5)
        leg = off[J[side + "Knee"]] + off[J[side + "Ankle"]]
        np.testing.assert_allclose(pos[J[side + "Ankle"]] - pos[J[side + "Hip"]], [0, 0, -leg],
                                   atol=1e-5)
    # The foot rests flat as SMPL's does (virtual toe along SMPL's rest foot), and on the floor.
    _, rot = forward_kinematics(c.root_pos, c.local_rot)
    np.testing.assert_allclose(np.abs(np.asarray(rot)[0, J["L_Ankle"], 0]), 1.0, atol=1e-6)
    sole = float(np.asarray(P.lowest_sole_height(pos[None]))[0])
    assert abs(sole) < 1e-5
    assert pos[J["L_Hip"], 1] > 0.0 > pos[J["R_Hip"], 1]  # DeepMimic's right (+z) is our -y


def test_knee_and_elbow_hinges(tmp_path):
    # DeepMimic's hinges turn about its z axis (the body's right side): the knee flexes with negative
    # angles, Rz(-1) (0, -1, 0) = (-sin 1, -cos 1, 0), the shin swings back by 1 rad; the elbow with
    # positive ones, Rz(1) (0, -1, 0) = (sin 1, -cos 1, 0), the forearm swings forward.
    rows = [_pose_row(right_knee=-1.0, right_elbow=1.0) for _ in range(3)]
    pos = np.asarray(joint_positions(load_deepmimic(_write(tmp_path, rows), fps=20)))[0]
    shin = pos[J["R_Ankle"]] - pos[J["R_Knee"]]
    forearm = pos[J["R_Wrist"]] - pos[J["R_Elbow"]]
    np.testing.assert_allclose(np.arctan2(-shin[0], -shin[2]), 1.0, atol=1e-3)  # 1 rad backwards
    np.testing.assert_allclose(np.arctan2(forearm[0], -forearm[2]), 1.0, atol=1e-3)  # forwards


@pytest.mark.parametrize("frames,what", [
    ([[0.1] * 10, [0.1] * 10], f"frame 0 has 10 values, expected {FRAME_WIDTH}"),
    ([_pose_row()], "at least 2 frames"),
    ([_pose_row(), _pose_row(duration=0.0), _pose_row()], "frame 1 has duration 0"),
    ([_pose_row(), _pose_row()[:8] + [0.0] * 4 + _pose_row()[12:]], "frame 1 joint 'chest'"),
])
def test_malformed_files(tmp_path, frames, what):
    path = _write(tmp_path, frames)
    with pytest.raises(ClipError) as e:
        load_deepmimic(path)
    assert str(e.value).startswith(str(path)) and what in str(e.value), str(e.value)


def test_not_json_or_no_frames(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("{ not json")
    with pytest.raises(ClipError, match="not valid JSON"):
        load_deepmimic(p)
    p.write_text(json.dumps({"Loop": "wrap"}))
    with pytest.raises(ClipError, match="field 'Frames': missing"):
        load_deepmimic(p)
