"""The command line on rigs no built-in map knows (issue #37): `info` prints the map it used,
`rig-map` writes it as the YAML `--rig-map` reads, `--up-axis` and `--units` reach the reader,
and a clip that does not look like a body stops with the error, not a summary."""

import numpy as np
import yaml

from mjxrestore.cli import main
from mjxrestore.motion.clip import Clip

from test_bvh_rigs import VICON, VICON_AB


def test_info_prints_the_automatic_map(tmp_path, capsys):
    path = VICON.write(tmp_path / "vicon.bvh")
    assert main(["info", path]) == 0
    out = capsys.readouterr().out
    assert "map 'auto', units cm" in out
    assert "L_Hip=LeftHip" in out and "L_Shoulder=LeftShoulder" in out


def test_rig_map_round_trip(tmp_path, capsys):
    path = VICON.write(tmp_path / "vicon.bvh")
    assert main(["rig-map", path]) == 0
    text = capsys.readouterr().out
    data = yaml.safe_load(text)
    assert data["L_Knee"] == "LeftKnee" and data["Spine2"] is None and len(data) == 24
    assert "LeftCollar" in text.split("SMPL-24 joint")[0]  # the rig's joints, listed in a comment
    # Edited (the collars left unmapped), the map is what --rig-map reads.
    data["L_Collar"] = data["R_Collar"] = None
    edited = tmp_path / "map.yaml"
    edited.write_text(yaml.safe_dump(data))
    a, b = tmp_path / "auto.npz", tmp_path / "edited.npz"
    assert main(["convert", path, str(a), "--fps", "0"]) == 0
    assert main(["convert", path, str(b), "--fps", "0", "--rig-map", str(edited)]) == 0
    ca, cb = Clip.load(a), Clip.load(b)
    assert ca.meta["rig"] == "auto" and cb.meta["rig"].startswith("file:")
    assert ca.num_frames == cb.num_frames
    assert not np.allclose(np.asarray(ca.local_rot), np.asarray(cb.local_rot), atol=1e-4)


def test_up_axis_and_units_options(tmp_path, capsys):
    path = VICON_AB.write(tmp_path / "ab.bvh", frames_line=40)
    assert main(["info", path, "--units", "inch", "--up-axis", "z"]) == 0
    assert "units inch" in capsys.readouterr().out
    assert main(["info", path, "--up-axis=-z"]) == 2
    err = capsys.readouterr().err
    assert "does not look like a human body" in err and "--up-axis" in err
    assert main(["info", path, "--units", "mm"]) == 2
    assert "legs are" in capsys.readouterr().err


def test_unmappable_rig_is_an_error(tmp_path, capsys):
    path = tmp_path / "blob.bvh"
    path.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n"
                    " CHANNELS 3 Xposition Yposition Zposition\n JOINT b\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
                    "  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 2\n"
                    "Frame Time: 0.1\n0 0 0 0 0 0\n0 0 0 0 0 0\n")
    assert main(["rig-map", str(path)]) == 2
    err = capsys.readouterr().err
    assert "unknown rig" in err and "automatic joint mapping failed" in err and "a, b, b_End" in err
