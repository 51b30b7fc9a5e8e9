"""Rendering (headless MuJoCo: EGL, else OSMesa, the first this machine has; nothing is skipped
when both are missing), video files, and the diagnostic plots."""

import numpy as np
import pytest

from mjxrestore.motion.io import load_clip
from mjxrestore.motion import rotations as R
from mjxrestore.viz import plots, render

W, H = 64, 48


@pytest.fixture(scope="module")
def walk(motions_dir):
    return load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30).slice(0, 10)


@pytest.fixture(scope="module")
def frames(walk):
    return render.render_frames(walk, width=W, height=H)


def _png_ok(path, min_std=0.01):
    import matplotlib.image

    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img[..., :3].std() > min_std  # not a blank canvas


# --- rendering ----------------------------------------------------------------------------------


def test_render_frames_show_the_moving_humanoid(frames, walk):
    assert frames.shape == (10, H, W, 3) and frames.dtype == np.uint8
    # The humanoid and the floor: far from a uniform image.
    assert frames[0].std() > 10
    # Walking changes the picture from frame to frame (camera and body both move).
    diffs = [np.abs(frames[t + 1].astype(int) - frames[t]).mean() for t in range(9)]
    assert min(diffs) > 0.1
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 1.0


def test_render_rest_pose_differs_from_the_walk(walk, frames):
    # The first pose held still: the camera (which follows the smoothed pelvis) stands still too,
    # so every frame is the same picture, unlike the walk.
    still = walk.replace(local_rot=np.broadcast_to(np.asarray(walk.local_rot[:1]),
                                                   walk.local_rot.shape),
                         root_pos=np.broadcast_to(np.asarray(walk.root_pos[:1]),
                                                  walk.root_pos.shape))
    img = render.render_frames(still, width=W, height=H)
    np.testing.assert_array_equal(img[0], img[-1])
    assert np.abs(img[-1].astype(int) - frames[-1]).mean() > 1.0


def test_side_by_side_panels(walk, frames):
    pair = render.render_frames([walk, walk], width=W, height=H)
    assert pair.shape == (10, H, 2 * W, 3)
    np.testing.assert_array_equal(pair[:, :, :W], pair[:, :, W:])  # same clip, same camera
    np.testing.assert_array_equal(pair[:, :, :W], frames)
    # A shorter second clip holds its last pose; with its own unsmoothed camera its panel freezes.
    short = walk.slice(0, 4)
    held = render.render_frames([walk, short], width=W, height=H, follow="each",
                                follow_seconds=0.0)
    assert held.shape[0] == 10
    for t in range(4, 10):
        np.testing.assert_array_equal(held[t, :, W:], held[3, :, W:])
    alone = render.render_frames(short, width=W, height=H, follow_seconds=0.0)
    np.testing.assert_array_equal(held[:4, :, W:], alone)
    assert np.abs(held[9, :, :W].astype(int) - held[9, :, W:]).mean() > 1.0


def test_labels_are_drawn(walk, frames):
    labelled = render.render_frames(walk, width=W, height=H, labels=["input"])
    corner = labelled[:, :14, :40]
    assert np.abs(corner.astype(int) - frames[:, :14, :40]).mean() > 1.0
    np.testing.assert_array_equal(labelled[:, 20:], frames[:, 20:])  # only the corner changes


@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_video_file_round_trip(tmp_path, frames, ext):
    path = render.write_video(frames, str(tmp_path / f"walk.{ext}"), fps=30)
    back = render.read_video(path)
    assert back.shape == frames.shape  # frame count and size survive
    err = np.abs(back.astype(int) - frames).mean()
    assert err < 8.0, err  # lossy codecs, but the same pictures
    # Frames still differ from each other in the file.
    assert np.abs(back[-1].astype(int) - back[0]).mean() > 1.0
    assert [p.name for p in tmp_path.iterdir()] == [f"walk.{ext}"]  # no temporary left


def test_mp4_pads_odd_sizes(tmp_path, frames):
    path = render.write_video(frames[:, :47, :63], str(tmp_path / "odd.mp4"), fps=30)
    assert render.read_video(path).shape == (10, 48, 64, 3)


def test_render_video_and_bad_inputs(tmp_path, walk):
    path = render.render_video(walk.slice(0, 3), str(tmp_path / "v.gif"), width=32, height=32)
    assert render.read_video(path).shape == (3, 32, 32, 3)
    with pytest.raises(ValueError, match="must end in .mp4 or .gif"):
        render.render_video(walk, str(tmp_path / "v.avi"))
    with pytest.raises(ValueError, match="uint8"):
        render.write_video(np.zeros((2, 8, 8, 3), np.float32), str(tmp_path / "f.mp4"), 30)
    with pytest.raises(ValueError, match="labels"):
        render.render_frames([walk], width=W, height=H, labels=["a", "b"])
    with pytest.raises(ValueError, match="follow"):
        render.render_frames(walk, width=W, height=H, follow="both")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.gif"]


def test_cli_render(tmp_path, walk):
    from mjxrestore.cli import main

    clip_path = walk.slice(0, 4).save(str(tmp_path / "w.npz"))
    out = tmp_path / "pair.mp4"
    assert main(["render", clip_path, clip_path, "--out", str(out), "--width", "32",
                 "--height", "24"]) == 0
    assert render.read_video(str(out)).shape == (4, 24, 64, 3)
    assert main(["render", clip_path, "--out", str(tmp_path / "x.webm")]) == 2


def test_camera_helpers():
    # A moving average keeps a straight constant-speed track where the window fits.
    t = np.arange(20, dtype=float)
    track = np.stack([0.1 * t, -0.05 * t, np.full(20, 0.9)], -1)
    smooth = render.smooth_track(track, fps=10, seconds=0.4)  # half window 2 frames
    np.testing.assert_allclose(smooth[2:-2], track[2:-2], atol=1e-12)
    # At the edges the held first frame pulls back: frame 0 = mean(x0, x0, x0, x1, x2).
    np.testing.assert_allclose(smooth[0, 0], (0 + 0 + 0 + 0.1 + 0.2) / 5)
    look = render.camera_track(track, fps=10, height=1.1)
    np.testing.assert_allclose(look[:, 2], 1.1)
    q = np.asarray(R.axis_angle_to_quat(np.array([0.0, 0.0, np.deg2rad(30.0)])))
    assert render.heading_deg(q) == pytest.approx(30.0, abs=1e-4)
    q = np.asarray(R.axis_angle_to_quat(np.array([0.0, 0.0, np.deg2rad(-120.0)])))
    assert render.heading_deg(q) == pytest.approx(-120.0, abs=1e-4)


def test_select_gl_rejects_unknown_backend():
    with pytest.raises(ValueError, match="backend"):
        render.select_gl("vulkan")


# --- plots --------------------------------------------------------------------------------------


def test_segments():
    assert plots.segments([0, 1, 1, 0, 0, 1, 0, 1, 1, 1]) == [(1, 3), (5, 6), (7, 10)]
    assert plots.segments([1, 1]) == [(0, 2)]
    assert plots.segments([0, 0, 0]) == []


def test_frame_scores_of_the_motion_that_made_the_signals(walk):
    # Keypoints projected from the clip itself (confidence 1) and the masks of its own capsule
    # body: every frame has OKS exactly 1 and every surface point inside the mask (MPS 1).
    from mjxrestore.degrade.video import render_masks
    from mjxrestore.metrics import camera, keypoints
    from mjxrestore.motion.kinematics import forward_kinematics

    pos, rot = forward_kinematics(walk.root_pos, walk.local_rot)
    eye = np.asarray(pos[:, 0]) + np.array([3.0, 0.5, 0.4])
    Rc, t = camera.look_at(eye, np.asarray(pos[:, 0]))
    K = camera.intrinsics(96, 72, 60.0)
    uv, _ = keypoints.project_coco(pos, rot, K, Rc, t)
    kps = np.concatenate([np.asarray(uv), np.ones((10, 17, 1))], -1)
    masks = render_masks(pos, rot, dict(K=K, R=Rc, t=t), 72, 96)
    s = plots.frame_scores(walk, kps, masks, K, Rc, t)
    np.testing.assert_allclose(s["oks"], 1.0, atol=1e-6)
    np.testing.assert_allclose(s["mps"], 1.0)
    assert s["has_keypoints"].all()
    # Moving the clip 0.3 m sideways lowers both on every frame.
    moved = walk.replace(root_pos=np.asarray(walk.root_pos) + np.array([0.0, 0.3, 0.0]))
    m = plots.frame_scores(moved, kps, masks, K, Rc, t)
    assert (m["oks"] < 0.9).all() and (m["mps"] < 0.95).all()


def test_plots_write_pngs(tmp_path, walk):
    lifted = walk.replace(root_pos=np.asarray(walk.root_pos) + np.array([0.0, 0.0, 0.1]))
    clips = {"clean": walk, "floating": lifted}
    _png_ok(plots.plot_feet(clips, str(tmp_path / "feet.png")))
    _png_ok(plots.plot_feet(walk, str(tmp_path / "feet1.png")))
    _png_ok(plots.plot_root_height(clips, str(tmp_path / "root.png")))
    T = walk.num_frames
    scores = {"clean": dict(oks=np.linspace(1, 0.8, T), mps=np.full(T, 0.95)),
              "input": dict(oks=np.linspace(0.5, 0.7, T), mps=np.full(T, 0.6))}
    flawed = np.zeros(T, bool)
    flawed[3:6] = True
    _png_ok(plots.plot_scores(scores, walk.fps, str(tmp_path / "scores.png"), flawed=flawed))
    table = {"clean": {"mpjpe": 0.0, "oks": 0.93, "rte": float("nan")},
             "input": {"mpjpe": 35.0, "oks": 0.75, "rte": 2.5}}
    _png_ok(plots.plot_metric_bars(table, str(tmp_path / "bars.png")))
    _png_ok(plots.plot_metric_bars(table, str(tmp_path / "bars2.png"), metrics=["rte"]))
    with pytest.raises(ValueError, match="not in the table"):
        plots.plot_metric_bars(table, str(tmp_path / "x.png"), metrics=["fs"])
    with pytest.raises(ValueError, match=".png"):
        plots.plot_root_height(walk, str(tmp_path / "root.jpg"))
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "root.jpg").exists()


def test_cli_plot(tmp_path, walk):
    import json

    from mjxrestore.cli import main

    a = walk.save(str(tmp_path / "clean.npz"))
    b = walk.replace(root_pos=np.asarray(walk.root_pos) + 0.05).save(str(tmp_path / "input.npz"))
    for kind in ("feet", "root"):
        out = tmp_path / f"{kind}.png"
        assert main(["plot", kind, a, b, "--out", str(out)]) == 0
        _png_ok(str(out))
    assert main(["plot", "clip", a, "--out", str(tmp_path / "clip.png")]) == 0
    _png_ok(str(tmp_path / "clip.png"))
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"rows": {"clean": {"mpjpe": 0.0, "rte": None},
                                            "input": {"mpjpe": 30.0, "rte": 1.0}}}))
    assert main(["plot", "metrics", str(summary), "--out", str(tmp_path / "bars.png")]) == 0
    _png_ok(str(tmp_path / "bars.png"))
    assert main(["plot", "metrics", str(summary), "--out", str(tmp_path / "b.png"),
                 "--metrics", "nope"]) == 2
    assert main(["plot", "feet", a, b, "--labels", "one", "--out", str(tmp_path / "f.png")]) == 2
