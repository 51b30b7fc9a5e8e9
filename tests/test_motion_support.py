"""motion.support: the spans a flat floor cannot carry, on the shipped clips (only CMU 01_03,
which stands on playground equipment twice) and on a walk lifted by hand."""

import json
import logging

import numpy as np
import pytest

from mjxrestore.cli import main
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.support import (elevated_notice, elevated_spans, floor_offset, grounded,
                                      lowest_joint_height)


def lifted(clip: Clip, start: int, end: int, dz: float) -> Clip:
    root = np.array(clip.root_pos, dtype=np.float64)
    root[start:end, 2] += dz
    return Clip(clip.fps, root, np.asarray(clip.local_rot), meta={"name": "lifted"})


def test_only_cmu_01_03_rests_on_something(motions_dir):
    """01_03 is clear of the floor by over 0.3 m for 3.7-11.1 s and 21.1-26.6 s; no other shipped
    clip is for longer than a jump (the backflip's and the spin's flights last 0.4 s)."""
    files = sorted(motions_dir.glob("deepmimic/humanoid3d_*.txt")) + sorted(
        motions_dir.glob("cmu/*.bvh"))
    assert len(files) == 17
    for f in files:
        clip = load_clip(f)
        spans = elevated_spans(clip)
        if f.stem != "01_03":
            assert spans == [], (f.name, spans)
            continue
        seconds = [(a / clip.fps, b / clip.fps) for a, b in spans]
        assert len(seconds) == 2, seconds
        np.testing.assert_allclose(seconds, [(3.7, 11.1), (21.1, 26.6)], atol=0.1)
        assert np.all(lowest_joint_height(clip)[spans[0][0]:spans[0][1]] > 0.3)


def test_spans_on_a_lifted_walk(motions_dir):
    """A walk raised 1 m for 2 s has exactly that span; raised for 0.5 s (a jump's length) or by
    0.2 m (still near the floor), none."""
    walk = load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    loop = Clip(walk.fps, np.concatenate([np.asarray(walk.root_pos)] * 4),
                np.concatenate([np.asarray(walk.local_rot)] * 4), meta={"name": "walk4"})
    assert elevated_spans(loop) == []
    assert elevated_spans(lifted(loop, 30, 90, 1.0)) == [(30, 90)]
    assert elevated_spans(lifted(loop, 30, 45, 1.0)) == []
    assert elevated_spans(lifted(loop, 30, 90, 0.2)) == []
    up = lifted(loop, 30, 90, 1.0)
    text = elevated_notice(up, elevated_spans(up), "restore")
    assert text.startswith("restore: lifted: ") and "1.0-3.0 s" in text and "2.0 s of" in text


@pytest.mark.parametrize("name,expect", [("01_03", 2), ("01_01", 0)])
def test_info_reports_the_spans(motions_dir, capsys, name, expect):
    path = str(motions_dir / "cmu" / f"{name}.bvh")
    assert main(["info", path, "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["elevated_spans_s"]) == expect
    assert main(["info", path]) == 0
    text = capsys.readouterr().out
    assert ("longer than a jump: needs support" in text) == bool(expect)


def test_restore_tells_the_user(motions_dir, caplog):
    """What `restore` and `restore-many` warn of before adapting 01_03 (and nothing for a
    walk, or with progress off)."""
    from mjxrestore.pipeline import _elevated

    with caplog.at_level(logging.INFO, logger="mjxrestore"):
        seconds = _elevated(load_clip(motions_dir / "cmu" / "01_03.bvh"), "restore", True)
    np.testing.assert_allclose(seconds, [(3.7, 11.1), (21.1, 26.6)], atol=0.1)  # for summary.json
    (record,) = caplog.records
    assert record.levelno == logging.WARNING and record.name == "mjxrestore.pipeline"
    text = record.getMessage()
    assert text.startswith("restore: 01_03: ") and "3.7-11.1 s, 21.1-26.6 s" in text
    assert "cannot follow the input's height" in text
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="mjxrestore"):
        assert _elevated(load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt"),
                         "restore", True) == []
        _elevated(load_clip(motions_dir / "cmu" / "01_03.bvh"), "restore", False)
    assert caplog.records == []


def test_a_sunk_walk_is_lifted_back_onto_the_floor(motions_dir):
    """The clean walk stands 0.4-6 mm up: left alone. Sunk 5 cm it is lifted by that less its own
    height, to stand on the floor, whatever a 3-frame burst 30 cm deeper in a longer clip does; raised 5 cm it is
    left alone (the floor does not hold a body down)."""
    walk = load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    base = floor_offset(walk)
    assert base.shape == (walk.num_frames,) and (base > 0).all() and (base < 0.006).all()
    assert grounded(walk) is walk
    sunk = lifted(walk, 0, walk.num_frames, -0.05)
    up = grounded(sunk)
    lift = np.asarray(up.root_pos)[:, 2] - np.asarray(sunk.root_pos)[:, 2]
    np.testing.assert_allclose(lift, 0.05 - base, atol=1e-5)
    np.testing.assert_allclose(up.meta["ground_shift_m"], lift.max(), atol=1e-6)
    assert np.abs(floor_offset(up)).max() < 1.5e-3
    np.testing.assert_allclose(np.asarray(up.root_pos)[:, :2], np.asarray(walk.root_pos)[:, :2])
    # a burst of 3 frames (under a tenth of the 1-s window) does not move the level
    loop = Clip(walk.fps, np.concatenate([np.asarray(sunk.root_pos)] * 4),
                np.concatenate([np.asarray(walk.local_rot)] * 4), meta={"name": "walk4"})
    lift_loop = np.asarray(grounded(loop).root_pos)[:, 2] - np.asarray(loop.root_pos)[:, 2]
    deep = lifted(loop, 70, 73, -0.3)
    lift_deep = np.asarray(grounded(deep).root_pos)[:, 2] - np.asarray(deep.root_pos)[:, 2]
    assert np.abs(lift_deep - lift_loop).max() < 2e-3
    raised = lifted(walk, 0, walk.num_frames, 0.05)
    assert grounded(raised) is raised


def test_grounding_moves_the_camera_with_the_body(motions_dir):
    """A lifted clip's camera moves with it: every joint projects where it did."""
    walk = load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    T = walk.num_frames
    ang = np.linspace(0.0, 0.5, T)
    cam_R = np.zeros((T, 3, 3), np.float32)
    cam_R[:, 0, 0], cam_R[:, 0, 1], cam_R[:, 1, 0], cam_R[:, 1, 1] = (np.cos(ang), -np.sin(ang),
                                                                      np.sin(ang), np.cos(ang))
    cam_R[:, 2, 2] = 1.0
    cam_t = np.tile(np.array([0.1, -0.2, 4.0], np.float32), (T, 1))
    sunk = lifted(walk, 0, T, -0.05).replace(extras={"cam_K": np.eye(3, dtype=np.float32),
                                                     "cam_R": cam_R, "cam_t": cam_t})
    up = grounded(sunk)
    assert up.meta["ground_shift_m"] > 0.04

    def in_camera(c):
        return np.einsum("tij,tj->ti", c.extras["cam_R"], np.asarray(c.root_pos)) + c.extras["cam_t"]

    np.testing.assert_allclose(in_camera(up), in_camera(sunk), atol=1e-5)
    assert not np.allclose(up.extras["cam_t"], cam_t)


def test_the_degraded_example_is_lifted_out_of_the_floor():
    """The README's degraded walk (a video-like estimate) stands 1-4.5 cm into the floor, its
    first half deepest: lifted by up to about 4.4 cm, more at its start than at its end."""
    from mjxrestore.motion.clip_set import SHIPPED_MOTIONS

    clip = load_clip(SHIPPED_MOTIONS.parent / "examples" / "walk_degraded" / "motion.npz")
    up = grounded(clip)
    lift = np.asarray(up.root_pos)[:, 2] - np.asarray(clip.root_pos)[:, 2]
    np.testing.assert_allclose(up.meta["ground_shift_m"], 0.044, atol=0.003)
    assert lift[:10].mean() > lift[-10:].mean() + 0.01
