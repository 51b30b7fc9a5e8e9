"""Long clips as overlapping windows (mjxrestore/adaptation/windows.py): the ranges and the
stitch by hand. The end-to-end windowed adaptation is in test_adapt.py (it shares that module's
compiled programs)."""

import numpy as np
import pytest

from mjxrestore.adaptation.windows import split_windows, stitch, window_frames
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.processing import np_slerp


def test_windows_cover_the_clip_and_share_frames():
    assert split_windows(24, 12, 4) == [(0, 12), (8, 20), (12, 24)]
    assert split_windows(12, 12, 4) == [(0, 12)] and split_windows(5, 12, 4) == [(0, 5)]
    assert split_windows(30, 10, 0) == [(0, 10), (10, 20), (20, 30)]
    for T, w, o in [(1128, 150, 30), (151, 150, 30), (700, 64, 63)]:
        r = split_windows(T, w, o)
        assert r[0][0] == 0 and r[-1][1] == T and all(e - s == w for s, e in r)
        assert all(s2 <= e1 - o for (_, e1), (s2, _) in zip(r, r[1:]))  # share >= o frames
        assert all(s2 > s1 for (s1, _), (s2, _) in zip(r, r[1:]))
    with pytest.raises(ValueError, match="overlap < window"):
        split_windows(24, 8, 8)
    assert window_frames(5.0, 1.0, 120.0) == (600, 120) and window_frames(0.4, 0.134, 30) == (12, 4)
    assert window_frames(0.01, 1.0, 30.0) == (1, 0)  # always a frame, overlap below the window


def _clip(T, seed, fps=30.0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(T, 24, 4)).astype(np.float32)
    return Clip(fps, rng.normal(size=(T, 3)).astype(np.float32),
                q / np.linalg.norm(q, axis=-1, keepdims=True))


def test_stitch_takes_each_window_and_cross_fades_the_shared_frames():
    src = _clip(24, 0)
    ranges = [(0, 12), (8, 20), (12, 24)]
    parts = [_clip(12, k + 1) for k in range(3)]
    out = stitch(parts, ranges, src, {"windows": 3})
    assert out.num_frames == 24 and out.fps == src.fps and out.meta["windows"] == 3
    root, rot = np.asarray(out.root_pos), np.asarray(out.local_rot)
    r = [np.asarray(p.root_pos) for p in parts]
    np.testing.assert_allclose(root[:8], r[0][:8], atol=1e-6)      # window 0 alone
    np.testing.assert_allclose(root[20:], r[2][8:], atol=1e-6)     # window 2 alone
    w = np.arange(1, 5) / 5.0                                       # frames 8..11: 0 -> 1
    np.testing.assert_allclose(root[8:12], (1 - w)[:, None] * r[0][8:] + w[:, None] * r[1][:4],
                               atol=1e-6)
    # Frames 12..19: window 1's tail (window 0 ended) fading into window 2's head.
    w2 = np.arange(1, 9) / 9.0
    np.testing.assert_allclose(root[12:20], (1 - w2)[:, None] * r[1][4:] + w2[:, None] * r[2][:8],
                               atol=1e-5)
    q1, q2 = np.asarray(parts[1].local_rot), np.asarray(parts[2].local_rot)
    want = np_slerp(q1[4:], q2[:8], np.broadcast_to(w2[:, None], (8, 24)))
    np.testing.assert_allclose(rot[12:20], want, atol=1e-5)
    with pytest.raises(ValueError, match="do not cover"):
        stitch(parts[:2], ranges[:2], src)


def test_stitch_cuts_where_told_not_to_blend():
    """After a window that fell, the next window's frames take over at its first frame."""
    src = _clip(24, 0)
    ranges = [(0, 12), (8, 20), (12, 24)]
    parts = [_clip(12, k + 1) for k in range(3)]
    out = stitch(parts, ranges, src, blend=[False, True])
    root, rot = np.asarray(out.root_pos), np.asarray(out.local_rot)
    r = [np.asarray(p.root_pos) for p in parts]
    np.testing.assert_allclose(root[:8], r[0][:8], atol=1e-6)
    np.testing.assert_allclose(root[8:12], r[1][:4], atol=1e-6)  # cut: window 1's own frames
    np.testing.assert_allclose(rot[8:12], np.asarray(parts[1].local_rot)[:4], atol=1e-6)
    blended = np.asarray(stitch(parts, ranges, src).root_pos)
    np.testing.assert_allclose(root[12:], blended[12:], atol=1e-6)  # seam 2 blends as before
    with pytest.raises(ValueError, match="1 blend flags for 2 seams"):
        stitch(parts, ranges, src, blend=[True])


def test_a_restored_clip_comes_back_at_the_input_fps_with_its_length():
    """600 frames at 120 fps are 150 at the 30-Hz control rate, which resample back to 597: the
    last three input frames hold the final simulated pose (found restoring CMU 01_01 in windows
    of 5 s: a window came back 3 frames short)."""
    from mjxrestore.adaptation.result import at_fps

    src = _clip(600, 0, fps=120.0)
    sim = _clip(150, 1, fps=30.0)
    out = at_fps(sim, src)
    assert out.num_frames == 600 and out.fps == 120.0
    root = np.asarray(out.root_pos)
    np.testing.assert_allclose(root[::4][:150], np.asarray(sim.root_pos), atol=1e-5)
    np.testing.assert_allclose(root[597:], np.repeat(root[596:597], 3, axis=0))
    np.testing.assert_allclose(root[596], np.asarray(sim.root_pos)[-1], atol=1e-5)
    assert at_fps(sim, _clip(597, 0, fps=120.0)).num_frames == 597


def test_a_clips_result_from_its_windows_cuts_its_simulation_after_a_fall_and_spans_their_time():
    """`stitched` on hand-made window results: window 0 fell, so the simulated motion takes
    window 1's frames over their overlap while the restored clip still blends there; seam 2
    (window 1 tracked) blends in both. The clip's time runs from the first window's entry to
    the last one's exit, less the step's compilation once (windows 0 and 1 sat through 2 s)."""
    from mjxrestore.adaptation.result import AdaptResult, stitched

    src = _clip(24, 0)
    ranges = [(0, 12), (8, 20), (12, 24)]
    clips = [_clip(12, k + 1) for k in range(3)]
    sims = [_clip(12, k + 10) for k in range(3)]
    spans = [(0.0, 10.0), (0.0, 12.0), (11.0, 20.0)]
    own = [8.0, 10.0, 9.0]
    parts = [AdaptResult(clip=c, success=k > 0, iterations=3 * (k + 1), wall_time_s=own[k],
                         compile_time_s=5.0, tracked_fraction=[0.5, 1.0, 1.0][k], history=[],
                         evaluations=[], policy=None, simulated=s, best_iteration=0,
                         batch_wall_time_s=21.0, slot_span_s=spans[k],
                         residual_force_n=[(10.0, 20.0), (30.0, 50.0), (20.0, 40.0)][k])
             for k, (c, s) in enumerate(zip(clips, sims))]
    res = stitched(src, ranges, parts)
    sim, clip = np.asarray(res.simulated.root_pos), np.asarray(res.clip.root_pos)
    np.testing.assert_allclose(sim[8:12], np.asarray(sims[1].root_pos)[:4], atol=1e-6)  # cut
    assert not np.allclose(clip[8:12], np.asarray(clips[1].root_pos)[:4])  # blended
    np.testing.assert_allclose(clip[8:12], np.asarray(stitch(clips, ranges, src).root_pos)[8:12],
                               atol=1e-6)
    np.testing.assert_allclose(sim[12:], np.asarray(stitch(sims, ranges, src).root_pos)[12:],
                               atol=1e-6)  # seam 2 blends
    assert not res.success and res.iterations == 9
    assert res.tracked_fraction == pytest.approx(0.5 * 12 / 36 + 24 / 36)
    assert res.slot_span_s == (0.0, 20.0) and res.wall_time_s == pytest.approx(18.0)
    assert res.residual_force_n == (20.0, 50.0)  # the windows' mean of means, their max
