"""Every shipped clip imports as before issue #37's importer work: same frames and rate, joint
positions within 1 mm of the reference saved from the code before it (tests/data/shipped_clips_fk.npz:
25 evenly spaced frames per clip, SMPL-24 FK of `load_clip(path)` with its defaults)."""

import numpy as np
import pytest

from mjxrestore.humanoid.skeleton import REST_OFFSETS
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.processing import np_joint_positions

from conftest import REPO

REF = np.load(REPO / "tests" / "data" / "shipped_clips_fk.npz")
NAMES = sorted({k.split(":")[0] for k in REF.files})


@pytest.mark.parametrize("name", NAMES)
def test_shipped_clip_joint_positions_unchanged(motions_dir, name):
    sub = "cmu" if name.endswith(".bvh") else "deepmimic"
    clip = load_clip(motions_dir / sub / name)
    frames, fps = REF[name + ":frames"]
    assert clip.num_frames == int(frames) and clip.fps == pytest.approx(fps)
    idx = REF[name + ":idx"]
    pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot), REST_OFFSETS)
    err = np.abs(pos[idx] - REF[name + ":pos"]).max()
    assert err < 1e-3, f"{name}: joints moved by {err * 1000:.2f} mm"
