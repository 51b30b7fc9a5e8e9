"""The command line: info and convert on every shipped real clip, round trips, clear errors."""

import json
import subprocess
import sys

import numpy as np

from mjxrestore.cli import main
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import joint_positions


def shipped(motions_dir):
    return sorted(motions_dir.glob("deepmimic/humanoid3d_*.txt")) + sorted(motions_dir.glob("cmu/*.bvh"))


def test_convert_and_info_on_every_shipped_clip(motions_dir, tmp_path, capsys):
    files = shipped(motions_dir)
    assert len(files) == 17
    for src in files:
        out = tmp_path / f"{src.stem}.npz"
        assert main(["convert", str(src), str(out)]) == 0
        clip = Clip.load(out)
        assert clip.fps == 30.0 and clip.num_frames >= 2
        capsys.readouterr()
        assert main(["info", str(out), "--json"]) == 0
        info = json.loads(capsys.readouterr().out)
        assert info["finite"] and info["frames"] == clip.num_frames
        assert info["joints"] == 24
        assert info["bone_length_spread_m"] < 1e-4  # bone lengths constant
        assert -0.03 < info["min_foot_height_m"] < 0.05, (src.name, info["min_foot_height_m"])


def test_bvh_first_frame_option(motions_dir, tmp_path):
    src = str(motions_dir / "cmu" / "01_01.bvh")
    clips = {}
    for mode in ("auto", "keep"):
        out = tmp_path / f"{mode}.npz"
        assert main(["convert", src, str(out), "--first-frame", mode]) == 0
        clips[mode] = Clip.load(out)
    # Kept, frame 0 is the calibration T-pose: the largest joint rotation change to frame 1 is
    # far beyond the motion's; dropped, the clip starts in motion.
    def first_step_deg(c):
        q = np.asarray(c.local_rot)
        return np.rad2deg(2 * np.arccos(np.abs(np.sum(q[1] * q[0], -1)).clip(0, 1))).max()

    assert first_step_deg(clips["keep"]) > 45.0 > 15.0 > first_step_deg(clips["auto"])
    assert clips["auto"].meta["dropped_first_frame"]
    assert not clips["keep"].meta["dropped_first_frame"]


def test_info_prints_a_readable_table(motions_dir, capsys):
    assert main(["info", str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")]) == 0
    out = capsys.readouterr().out
    for key in ("fps", "length", "joints", "root path length", "min foot height", "NaN/inf"):
        assert key in out
    assert "none" in out


def test_convert_to_bvh_and_back(motions_dir, tmp_path):
    npz = tmp_path / "walk.npz"
    bvh = tmp_path / "walk.bvh"
    assert main(["convert", str(motions_dir / "deepmimic" / "humanoid3d_walk.txt"), str(npz)]) == 0
    assert main(["convert", str(npz), str(bvh), "--no-ground-align"]) == 0
    back = tmp_path / "back.npz"
    assert main(["convert", str(bvh), str(back), "--no-ground-align"]) == 0
    a, b = Clip.load(npz), Clip.load(back)
    np.testing.assert_allclose(np.asarray(joint_positions(b)), np.asarray(joint_positions(a)),
                               atol=1e-4)


def test_errors_are_clear_and_leave_nothing(tmp_path, capsys):
    missing = tmp_path / "nope.bvh"
    assert main(["info", str(missing)]) == 2
    assert "nope.bvh" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    out = tmp_path / "out.npz"
    assert main(["convert", str(bad), str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.npz" in err and "cannot tell the motion format" in err
    assert not out.exists()
    nan = tmp_path / "nan.npz"
    Clip(30.0, np.zeros((5, 3)), np.broadcast_to([1.0, 0, 0, 0], (5, 24, 4))).save(nan)
    data = dict(np.load(nan))
    data["root_pos"] = data["root_pos"].copy()
    data["root_pos"][2, 1] = np.nan
    np.savez(nan, **data)
    assert main(["info", str(nan)]) == 2
    err = capsys.readouterr().err
    assert "nan.npz" in err and "root_pos" in err and "NaN" in err


def test_config_and_sweep_commands(capsys):
    assert main(["config", "humanoid.contact_mode=floor"]) == 0
    assert "contact_mode: floor" in capsys.readouterr().out
    assert main(["sweep", "humanoid.iterations=2,4", "humanoid.solver=newton,cg"]) == 0
    assert "4 run(s)" in capsys.readouterr().out
    assert main(["config", "humanoid.nonsense=1"]) == 2


def test_console_entry_point_runs():
    r = subprocess.run([sys.executable, "-m", "mjxrestore.cli", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "convert" in r.stdout and "info" in r.stdout


def test_restore_hint_names_the_settings_to_try():
    """A clip not tracked to its end gets a hint: more iterations, windows for a long capture
    that was adapted whole, and which spans are off the floor for longer than a jump; none when
    it was tracked."""
    from mjxrestore.cli import restore_hint

    base = {"success": False, "frames": 688, "fps": 30.0, "windows": 1}
    long = restore_hint(base, 300)
    assert "adapt.max_iters, now 300" in long and "adapt.window_s=5" in long
    short = restore_hint({**base, "frames": 150}, 20)
    assert "adapt.max_iters, now 20" in short and "window_s" not in short
    assert "window_s" not in restore_hint({**base, "windows": 6}, 300)  # already windowed
    assert restore_hint({**base, "success": True}, 300) is None
    assert "off the floor" not in long
    up = restore_hint({**base, "elevated_spans_s": [[3.68, 11.14], [21.15, 26.58]]}, 300)
    assert "longer than a jump at 3.7-11.1 s, 21.1-26.6 s" in up and "no setting" in up
