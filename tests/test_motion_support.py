"""motion.support: the spans a flat floor cannot carry, on the shipped clips (only CMU 01_03,
which stands on playground equipment twice) and on a walk lifted by hand."""

import json
import logging

import numpy as np
import pytest

from mjxrestore.cli import main
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.support import elevated_notice, elevated_spans, lowest_joint_height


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
