"""The degraded example the README's main job restores (mjxrestore/data/examples/walk_degraded):
it is what experiments/make_degraded_example.py writes, its signals load as `restore` reads them,
and motion correction finds and repairs its burst."""

import json
import pathlib

import numpy as np
from experiment_scripts import load_script

from mjxrestore.correction import camera_from_clip, correct_with_report, load_keypoints, load_masks
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.kinematics import joint_positions

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "mjxrestore/data/examples/walk_degraded"


def test_the_example_is_what_its_script_writes(tmp_path):
    rec = load_script("make_degraded_example").make_example(
        EXAMPLE.parents[1] / "motions/deepmimic/humanoid3d_walk.txt", tmp_path)
    assert rec == json.loads((EXAMPLE / "example.json").read_text())
    shipped, again = load_clip(EXAMPLE / "motion.npz"), load_clip(tmp_path / "motion.npz")
    np.testing.assert_allclose(np.asarray(again.root_pos), np.asarray(shipped.root_pos),
                               atol=1e-5)
    # (Edge pixels and sub-pixel positions may move with another XLA's float rounding.)
    with np.load(EXAMPLE / "masks.npz") as a, np.load(tmp_path / "masks.npz") as b:
        inter, union = (a["masks"] & b["masks"]).sum(), (a["masks"] | b["masks"]).sum()
        assert a["masks"].shape == b["masks"].shape and inter / union > 0.99
    with np.load(EXAMPLE / "keypoints.npz") as a, np.load(tmp_path / "keypoints.npz") as b:
        np.testing.assert_allclose(b["keypoints"], a["keypoints"], atol=0.05)


def test_correction_repairs_the_examples_burst():
    """Detection flags the 8-frame collapse (and little else), and the repaired frames are much
    closer to the clean walk than the degraded ones."""
    rec = json.loads((EXAMPLE / "example.json").read_text())
    clip = load_clip(EXAMPLE / "motion.npz")
    cam = camera_from_clip(clip)
    masks = load_masks(str(EXAMPLE / "masks.npz"), clip.num_frames, (cam.height, cam.width))
    kp = load_keypoints(str(EXAMPLE / "keypoints.npz"), clip.num_frames)
    flawed = np.zeros(clip.num_frames, bool)
    flawed[rec["flawed_frames"]] = True
    assert flawed.sum() == 8
    out, report = correct_with_report(clip, masks=masks, keypoints=kp)
    flags = report.detection.flags
    assert flags[flawed].mean() >= 0.75 and (flags & ~flawed).sum() <= 4, np.flatnonzero(flags)
    clean = load_clip(EXAMPLE.parents[1] / "motions/deepmimic/humanoid3d_walk.txt", fps=30.0,
                      ground_align=True)
    ref, before, after = (np.asarray(joint_positions(c)) for c in (clean, clip, out))

    def err(p):  # pelvis-aligned joint error on the burst frames (m)
        d = (p - p[:, :1]) - (ref - ref[:, :1])
        return np.linalg.norm(d, axis=-1)[flawed].mean()

    e0, e1 = err(before), err(after)
    print(f"burst frames: {e0 * 1000:.0f} mm degraded, {e1 * 1000:.0f} mm corrected")
    assert e1 < 0.25 * e0, (e0, e1)  # 320 -> 32 mm when written
