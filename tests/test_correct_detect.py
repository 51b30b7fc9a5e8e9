"""MCM inputs and mismatch detection: file layouts and their errors, segment logic, the outside
distance and score filters by hand, flawed frames of a real clip found and clean ones left alone,
slow drift not flagged, a swapped-limb burst flagged where whole-body scores miss it, padding
invariance and no recompiles per clip length, the slerp baseline, and `correct` without video
signals."""

import json

import jax
import numpy as np
import pytest

from mjxrestore.correction import (CorrectConfig, correct, correct_with_report, detect,
                                   interpolate_segments, load_camera, load_keypoints, load_masks)
from mjxrestore.correction.detect import (PAD, _camera_arrays, _pad, _running_median,
                                          _smooth_similarity, _window_trend_at_ends, bucket, dilate,
                                          keypoint_scores, mask_scores, outside_distance,
                                          running_median, segments_from_flags, signal_flags)
from mjxrestore.correction.inbetween import blend
from mjxrestore.motion.processing import np_slerp
from mjxrestore.correction.inputs import camera_from_clip
from mjxrestore.degrade import DegradeConfig, degrade
from mjxrestore.humanoid.skeleton import JOINT_INDEX, MIRROR
from mjxrestore.metrics.keypoints import COCO17_FLIP
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.formats.smpl import CAMERA_TO_WORLD
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.processing import mirror_quat

# Only flawed-frame bursts that a whole-body 2D signal can see (collapse, root jump); every
# continuous flaw and the detector noise off, a small image.
BURSTS = dict(rot_jitter_deg=0.0, root_jitter_m=0.0, depth_drift_m=0.0, vertical_offset_m=0.0,
              skate_speed=0.0, kp_noise_px=0.0, kp_dropout=0.0, burst_rate=0.5, w_swap=0.0,
              w_flip_knee=0.0, w_flip_elbow=0.0, image_width=96, image_height=72)
# No flaw at all: the video signals of a clean clip (same camera stream as BURSTS' key).
CLEAN = dict(BURSTS, burst_rate=0.0)


@pytest.fixture(scope="module")
def cmu(motions_dir):
    """Five seconds of CMU 01_01 (jumps, turns) at 30 fps."""
    return load_clip(motions_dir / "cmu" / "01_01.bvh", fps=30.0, ground_align=True).slice(0, 150)


@pytest.fixture(scope="module")
def degraded(cmu):
    bad, info = degrade(cmu, DegradeConfig(**BURSTS), jax.random.key(1))
    return bad, jax.tree_util.tree_map(np.asarray, info)


# --- inputs -------------------------------------------------------------------------------------


def test_masks_from_png_folder_in_natural_order_and_errors(tmp_path):
    from PIL import Image

    folder = tmp_path / "masks"
    folder.mkdir()
    for k in (1, 2, 10):  # natural order: 1, 2, 10 (not 1, 10, 2)
        img = np.zeros((6, 8), np.uint8)
        img[k % 6, :k % 8] = 255
        Image.fromarray(img).save(folder / f"frame_{k}.png")
    m = load_masks(folder, num_frames=3, size=(6, 8))
    assert m.shape == (3, 6, 8) and m.dtype == bool
    assert m[0].sum() == 1 and m[1].sum() == 2 and m[2].sum() == 2  # 10 -> row 4, 2 pixels
    assert m[2][4, :2].all()
    with pytest.raises(ClipError, match=r"masks.*'masks'.*3 frames but the clip has 4"):
        load_masks(folder, num_frames=4)
    with pytest.raises(ClipError, match=r"'masks'.*8x6 pixels.*camera image is 9x6"):
        load_masks(folder, num_frames=3, size=(6, 9))
    Image.fromarray(np.zeros((7, 8), np.uint8)).save(folder / "frame_11.png")
    with pytest.raises(ClipError, match=r"frame_11.png: field 'mask'.*8x7"):
        load_masks(folder)
    npz = tmp_path / "m.npz"
    np.savez(npz, masks=np.zeros((2, 4)))
    with pytest.raises(ClipError, match=r"m.npz: field 'masks': expected shape \[T, H, W\]"):
        load_masks(npz)


def test_keypoints_json_layouts_and_errors(tmp_path):
    kp = np.random.default_rng(0).uniform(1, 50, (3, 17, 3))
    per_frame = tmp_path / "frames.json"
    per_frame.write_text(json.dumps([{"keypoints": kp[0].ravel().tolist()}, None,
                                     kp[2].ravel().tolist()]))
    out = load_keypoints(per_frame, num_frames=3)
    np.testing.assert_allclose(out[0], kp[0], rtol=1e-6)
    assert np.all(out[1] == 0)
    np.testing.assert_allclose(out[2], kp[2], rtol=1e-6)
    # Detector results: two people in image 0 (the higher score wins), nothing in 1, 3 frames.
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"annotations": [
        {"image_id": 0, "score": 0.2, "keypoints": kp[1].ravel().tolist()},
        {"image_id": 0, "score": 0.9, "keypoints": kp[0].ravel().tolist()},
        {"image_id": 2, "keypoints": kp[2].ravel().tolist()}]}))
    out = load_keypoints(results, num_frames=4)
    assert out.shape == (4, 17, 3)
    np.testing.assert_allclose(out[0], kp[0], rtol=1e-6)
    assert np.all(out[1] == 0) and np.all(out[3] == 0)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"keypoints": [0.0] * 50}]))
    with pytest.raises(ClipError, match=r"bad.json: field '\[0\].keypoints': expected 51"):
        load_keypoints(bad)
    with pytest.raises(ClipError,
                       match=r"frames.json: field 'keypoints': has 3 frames but the clip has 5"):
        load_keypoints(per_frame, num_frames=5)
    np.savez(tmp_path / "k.npz", keypoints=kp[..., :2])
    with pytest.raises(ClipError, match=r"k.npz: field 'keypoints': expected shape \[T, 17, 3\]"):
        load_keypoints(tmp_path / "k.npz")
    (tmp_path / "cut.json").write_text('[{"keypoints": [1.0, 2.0')  # a file cut off mid-write
    with pytest.raises(ClipError, match=r"cut.json: field 'keypoints': invalid JSON"):
        load_keypoints(tmp_path / "cut.json")


def test_camera_files_in_camera_and_errors(tmp_path):
    K = [[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]
    f = tmp_path / "cam.json"
    f.write_text(json.dumps({"K": K, "R": np.eye(3).tolist(), "t": [0, 0, 3], "width": 640,
                             "height": 480}))
    cam = load_camera(f, num_frames=4)
    assert cam.R.shape == (4, 3, 3) and cam.t.shape == (4, 3)
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(cam.t[2], [0, 0, 3])
    # GVHMR in-camera: identity extrinsic of the camera's own axes, i.e. the fixed axis change.
    incam = load_camera({"fx": 500, "fy": 500, "cx": 320, "cy": 240, "in_camera": True}, 2)
    np.testing.assert_allclose(incam.R[1], CAMERA_TO_WORLD.T)
    np.testing.assert_allclose(incam.t, 0.0)
    # Our +x (forward) is the camera's depth axis: a point 2 m ahead projects to the centre.
    assert np.allclose(incam.R[0] @ np.array([2.0, 0, 0]), [0, 0, 2])
    g = tmp_path / "cam.npz"
    np.savez(g, K=np.array(K), R=np.tile(np.eye(3), (3, 1, 1)), t=np.zeros((3, 3)))
    with pytest.raises(ClipError, match=r"cam.npz: field 'R': has 3 frames but the clip has 4"):
        load_camera(g, num_frames=4)
    np.savez(g, K=np.array(K), R=2 * np.eye(3), t=np.zeros(3))
    with pytest.raises(ClipError, match=r"cam.npz: field 'R': expected rotation matrices"):
        load_camera(g, num_frames=4)
    np.savez(g, R=np.eye(3), t=np.zeros(3))
    with pytest.raises(ClipError, match=r"cam.npz: field 'K': missing intrinsics"):
        load_camera(g, num_frames=4)
    (tmp_path / "cut.json").write_text('{"K": [[500.0, 0')
    with pytest.raises(ClipError, match=r"cut.json: field 'camera': invalid JSON"):
        load_camera(tmp_path / "cut.json", num_frames=4)


# --- segments -----------------------------------------------------------------------------------


def test_segments_dilation_and_merging_by_hand():
    f = np.zeros(20, bool)
    f[[0, 1, 5, 9, 10, 19]] = True
    assert segments_from_flags(f) == [(0, 2), (5, 6), (9, 11), (19, 20)]
    # Gaps: 2-4 (3 frames), 6-8 (3 frames), 11-18 (8 frames).
    assert segments_from_flags(f, merge_gap=3) == [(0, 11), (19, 20)]
    assert segments_from_flags(f, merge_gap=2, min_length=2) == [(0, 2), (9, 11)]
    d = dilate(f, 1)
    assert segments_from_flags(d) == [(0, 3), (4, 7), (8, 12), (18, 20)]
    # The running median ignores a 3-frame outlier inside a 9-frame window, and NaN rows.
    x = np.zeros((12, 1))
    x[4:7] = 100.0
    x[0] = np.nan
    assert np.all(running_median(x, 9) == 0.0)


# --- detection on a real clip -------------------------------------------------------------------


def _pixel_error(clean, bad, cam):
    """Mean 2D distance (px) per frame between the COCO keypoints of two clips."""
    from mjxrestore.metrics.keypoints import project_coco
    from mjxrestore.motion.kinematics import forward_kinematics

    uv = [np.asarray(project_coco(*forward_kinematics(c.root_pos, c.local_rot), cam.K, cam.R,
                                  cam.t)[0]) for c in (clean, bad)]
    return np.linalg.norm(uv[0] - uv[1], axis=-1).mean(-1)


def test_detection_flags_injected_bursts_and_not_clean_frames(cmu, degraded):
    bad, info = degraded
    flawed, kind = info["flawed"], info["burst_kind"]
    cam = camera_from_clip(bad)
    # A root jump along the camera ray moves nothing in the image (depth ambiguity): only bursts
    # that move the keypoints by 5 px on average (the person is ~50 px tall) can be asked of a
    # 2D signal.
    err = _pixel_error(cmu, bad, cam)
    bursts = segments_from_flags(flawed)
    visible = [(s, e) for s, e in bursts if err[s:e].mean() > 5.0]
    assert len(visible) >= 3 and {int(kind[s]) for s, _ in visible} == {3, 4}
    jumps = [(s, e) for s, e in visible if kind[s] == 4]  # root jumps
    cfg = CorrectConfig()
    cases = (({"keypoints": info["keypoints"]}, visible), ({"masks": info["masks"]}, jumps),
             ({"keypoints": info["keypoints"], "masks": info["masks"]}, visible))
    for signals, expected in cases:
        det = detect(bad, camera=cam, config=cfg, **signals)
        for s, e in expected:  # most frames of every visible burst lie in a detected segment
            assert det.flags[s:e].mean() >= 0.75, (signals.keys(), s, e, det.segments)
        # Clean frames are flagged only next to a burst (dilation and merging).
        near = dilate(flawed, cfg.dilate + cfg.merge_gap)
        assert not np.any(det.flags & ~near), (signals.keys(), det.segments)
    # The clean clip seen through its own video signals: nothing flagged, OKS ~ 1.
    det = detect(cmu, masks=info["masks"], keypoints=info["keypoints"], camera=cam, config=cfg)
    assert det.segments == [] and not det.flags.any()
    assert np.nanmin(det.oks) > 0.999 and np.nanmin(det.mask_share) > 0.95


def test_interpolation_baseline_and_correct_paths(cmu, degraded):
    bad, info = degraded
    with pytest.warns(UserWarning, match="neither masks nor keypoints"):
        same = correct(bad)
    assert same is bad
    cfg = CorrectConfig(method="interpolate", fit_keypoints=False)  # the slerp fill itself
    out, report = correct_with_report(bad, masks=info["masks"], keypoints=info["keypoints"],
                                      config=cfg)
    det = report.detection
    assert report.method == "interpolate" and det.segments
    assert out.num_frames == bad.num_frames
    q = np.asarray(out.local_rot)
    assert np.all(np.isfinite(q)) and np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(out.local_rot)[~det.flags],
                                  np.asarray(bad.local_rot)[~det.flags])
    assert out.meta["corrected_frames"] == int(det.flags.sum())
    # Interpolated frames: halfway through a 3-frame segment is the slerp at 1/2 of its neighbours.
    s, e = 10, 13
    mid = interpolate_segments(cmu, [(s, e)])
    expect = R.slerp(cmu.local_rot[s - 1], cmu.local_rot[e], 0.5 * np.ones(24))
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(mid.local_rot[s + 1]) * np.asarray(expect),
                                             -1)), 1.0, atol=1e-5)
    np.testing.assert_allclose(mid.root_pos[s + 1], 0.5 * (cmu.root_pos[s - 1] + cmu.root_pos[e]),
                               atol=1e-6)
    # A segment touching the start is held at the first clean frame.
    held = interpolate_segments(cmu, [(0, 4)])
    np.testing.assert_array_equal(held.local_rot[:4], np.repeat(cmu.local_rot[4:5], 4, 0))
    # The corrected clip agrees with the video better than the degraded one on the segments.
    after = detect(out, masks=info["masks"], keypoints=info["keypoints"],
                   camera=camera_from_clip(bad))
    assert np.nanmean(after.oks[det.flags]) > np.nanmean(det.oks[det.flags]) + 0.1


# --- detection internals by hand ------------------------------------------------------------------


def test_outside_distance_running_median_and_score_filter_by_hand():
    mask = np.zeros((6, 8), bool)
    mask[1, 2] = mask[4, 6] = True
    uv = np.array([[2.0, 1.0],  # on the pixel: 0
                   [2.0, 3.0],  # two rows below (1, 2): 2
                   [4.0, 2.0],  # (1, 2) is at sqrt(4 + 1), (4, 6) at sqrt(4 + 4)
                   [7.0, 0.0],  # (4, 6): sqrt(1 + 16) > cap 3
                   [9.5, 4.0]], np.float32)  # beyond the image by 2.5 px, then 1 px from (4, 6)
    d = np.asarray(outside_distance(mask, uv, 3))
    np.testing.assert_allclose(d, [0.0, 2.0, np.sqrt(5.0), 3.0, 2.5 + 1.0], rtol=1e-6)
    # Padding frames (valid False) are not part of any window: the window of the 6 valid frames
    # shifts inwards at their end as it does at a clip end.
    x = np.array([[0.0], [1], [2], [3], [4], [5], [100], [100]], np.float32)
    valid = np.arange(8) < 6
    med = np.asarray(_running_median(x, valid, window=3))[:6, 0]
    np.testing.assert_array_equal(med, [1, 1, 2, 3, 4, 4])
    # Where the window is cut by an end, a line through it: a drift speeding up at the clip end
    # (slope 1, then 3 per frame) is followed, not trailed; the interior is left to the median.
    ramp = np.concatenate([np.arange(6.0), 5.0 + 3.0 * np.arange(1, 5)])[:, None].astype(np.float32)
    ramp[7] = np.nan  # a frame the first pass found inconsistent
    v10 = np.ones(10, bool)
    trend = np.asarray(_window_trend_at_ends(ramp, v10, 5))[:, 0]
    assert np.all(np.isnan(trend[2:8]))
    np.testing.assert_allclose(trend[:2], [0.0, 1.0], atol=1e-5)
    # Frame 9 from frames 8 and 9 only (7 is NaN, 10 and 11 are outside): a line through 3 values
    # at least is needed; frame 8 from 6, 8, 9: on the steep part, far ahead of a median.
    assert np.isnan(trend[9]) and trend[8] > 13.0
    smooth = np.asarray(_smooth_similarity(np.repeat(ramp, 3, 1), np.ones(10, bool), v10, 11,
                                           fallback=np.zeros((10, 3), np.float32)))[:, 0]
    assert smooth[8] > 13.0
    # A one-frame spike is detector noise, a two-frame run a burst (majority of 3 frames;
    # frames without evidence do not vote, and at frames 0 and 6 one of two is no majority).
    err = np.array([0.0, 0.5, 0.0, 0.0, 0.5, 0.5, 0.0, np.nan, np.nan])
    cfg = CorrectConfig()
    nan = np.full(9, np.nan)
    kp, mk = signal_flags(err, nan, nan, nan, cfg)
    np.testing.assert_array_equal(kp, [0, 0, 0, 0, 1, 1, 0, 0, 0])
    assert not mk.any()
    kp1, _ = signal_flags(err, np.full(9, 1.0), nan, nan, CorrectConfig(vote_frames=1))
    np.testing.assert_array_equal(kp1, [0, 1, 0, 0, 1, 1, 0, 0, 0])
    with pytest.raises(ValueError, match="field 'vote_frames'"):
        CorrectConfig(vote_frames=2)
    with pytest.raises(ValueError, match="field 'keypoint_tolerance'"):
        CorrectConfig(keypoint_tolerance=0.0)


# --- drift, swaps, padding ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def clean_video(cmu):
    """The clean CMU clip carrying the camera, with its masks and exact keypoints."""
    _, info = degrade(cmu, DegradeConfig(**CLEAN), jax.random.key(1))
    info = jax.tree_util.tree_map(np.asarray, info)
    clip = cmu.replace(extras=dict(cam_K=info["cam_K"], cam_R=info["cam_R"], cam_t=info["cam_t"]))
    return clip, info


def test_slow_drift_is_not_flagged(cmu, clean_video):
    clip, info = clean_video
    cam = camera_from_clip(clip)
    signals = dict(masks=info["masks"], keypoints=info["keypoints"], camera=cam)
    # Twice the default preset's depth drift and foot skating, no bursts: the root wanders 0.7 m.
    drift = dict(CLEAN, depth_drift_m=0.2, vertical_offset_m=0.05, skate_speed=0.3)
    bad, _ = degrade(cmu, DegradeConfig(**drift), jax.random.key(3))
    assert np.linalg.norm(bad.root_pos - cmu.root_pos, axis=-1).max() > 0.6
    # A constructed drift: 1 m away from the camera along its ray over the clip (the person's
    # image shrinks by a quarter) and a 5 cm vertical wave.
    eye = -np.einsum("tji,tj->ti", cam.R, cam.t)
    ray = cmu.root_pos - eye
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    s = np.linspace(0.0, 1.0, cmu.num_frames)[:, None]
    ramp = cmu.replace(root_pos=cmu.root_pos + s * ray + 0.05 * np.sin(2 * np.pi * s) * [0, 0, 1])
    for moved in (bad, ramp):
        det = detect(moved, config=CorrectConfig(), **signals)
        assert det.segments == [] and np.nanmax(det.keypoint_error) < 0.15
        # Without the drift alignment the same clip fails the checks on many frames.
        raw = detect(moved, config=CorrectConfig(align_window=0), **signals)
        assert raw.oks_flags.mean() > 0.3


def test_swapped_arms_are_flagged_where_whole_body_scores_are_not(clean_video):
    """Left and right arms exchanged (each mirrored, as a pose estimator's swap) for 3 frames: the
    swapped hands move ~0.6 m, yet the whole-body OKS stays above its threshold and 80% of the
    body points stay inside the mask; the worst keypoint and the worst body part see it."""
    clip, info = clean_video
    cam = camera_from_clip(clip)
    arms = [JOINT_INDEX[f"{s}_{n}"] for s in "LR" for n in ("Collar", "Shoulder", "Elbow",
                                                            "Wrist", "Hand")]
    local = np.array(clip.local_rot)
    swapped = mirror_quat(local[:, list(MIRROR)])
    local[5:8, arms] = swapped[5:8][:, arms]
    bad = clip.replace(local_rot=local)
    cfg = CorrectConfig()
    det = detect(bad, keypoints=info["keypoints"], camera=cam, config=cfg)
    assert det.segments == [(5, 8)]
    assert np.all(det.keypoint_error[5:8] > 0.4) and np.all(det.keypoint_error[8:] < 0.01)
    assert np.all(det.oks[5:8] > 0.8)  # the whole-body OKS test (threshold 0.5) misses it
    # Masks alone, at the tolerance for mask-only input (CorrectConfig's comment): the swapped
    # forearms lie ~0.13 m outside the mask on average.
    det = detect(bad, masks=info["masks"], camera=cam, config=CorrectConfig(mask_tolerance=0.1))
    assert det.segments == [(5, 8)]
    assert np.all(det.mask_share[5:8] > 0.75) and np.all(det.mask_error[5:8] > 0.1)
    assert np.all(det.mask_error[8:] < 0.02)
    det = detect(bad, keypoints=info["keypoints"], masks=info["masks"], camera=cam, config=cfg)
    assert det.segments == [(5, 8)]


def test_a_detector_side_swap_is_not_a_mismatch_but_a_captured_swap_is(clean_video):
    """The 2D detector exchanges left and right on frames 20-24 of the clean clip: with
    `side_invariant` (default) nothing is flagged there, without it those frames are. A capture
    with swapped arms (frames 5-7) still disagrees with the detections either way round."""
    clip, info = clean_video
    cam = camera_from_clip(clip)
    kp = np.array(info["keypoints"])
    kp[20:25] = kp[20:25][:, COCO17_FLIP]
    det = detect(clip, keypoints=kp, camera=cam, config=CorrectConfig())
    assert det.segments == [] and np.nanmax(det.keypoint_error) < 0.01
    one_sided = detect(clip, keypoints=kp, camera=cam, config=CorrectConfig(side_invariant=False))
    assert one_sided.segments == [(20, 25)]
    arms = [JOINT_INDEX[f"{s}_{n}"] for s in "LR" for n in ("Collar", "Shoulder", "Elbow",
                                                            "Wrist", "Hand")]
    local = np.array(clip.local_rot)
    local[5:8, arms] = mirror_quat(local[:, list(MIRROR)])[5:8][:, arms]  # as in the test above
    det = detect(clip.replace(local_rot=local), keypoints=kp, camera=cam, config=CorrectConfig())
    assert det.segments == [(5, 8)] and np.all(det.keypoint_error[5:8] > 0.4)


def test_a_person_cut_by_the_image_border_is_not_flagged(cmu):
    """A camera 1.6 m away sees the person cut by the image border on every frame: the body
    points beyond the border are no evidence against the mask (which ends there)."""
    _, info = degrade(cmu, DegradeConfig(**dict(CLEAN, camera_distance_m=1.6)), jax.random.key(1))
    info = jax.tree_util.tree_map(np.asarray, info)
    m = info["masks"]
    assert np.all(m[:, 0].any(1) | m[:, -1].any(1) | m[:, :, 0].any(1) | m[:, :, -1].any(1))
    clip = cmu.replace(extras=dict(cam_K=info["cam_K"], cam_R=info["cam_R"], cam_t=info["cam_t"]))
    det = detect(clip, masks=m, keypoints=info["keypoints"], camera=camera_from_clip(clip))
    assert det.segments == [] and np.nanmax(det.mask_error) < 0.01
    assert np.nanmin(det.mask_share) < 0.7  # a third of the body points lie beyond the border


def test_buckets_are_coarse_for_long_clips():
    assert [bucket(n) for n in (1, 64, 65, 500, 512, 513, 1000, 1025, 18000)] == \
        [64, 64, 128, 512, 512, 576, 1024, 1152, 18432]
    lengths = range(1, 20001)
    sizes = {bucket(n) for n in lengths}
    assert all(bucket(n) >= n and bucket(n) <= max(1.125 * n, 64 * -(-n // 64)) for n in lengths)
    assert len(sizes) < 60  # one per 64 frames would be 313


def test_padding_does_not_change_scores_and_lengths_share_compiles(degraded):
    bad, info = degraded
    cam = camera_from_clip(bad)
    T = bad.num_frames
    args = []
    for n in (bucket(T), bucket(T) + PAD):
        K, Rc, t = _camera_arrays(cam, T, n)
        args.append((_pad(bad.root_pos, n), _pad(bad.local_rot, n),
                     _pad(info["keypoints"], n), K, Rc, t, np.arange(n) < T))
    scores = [keypoint_scores(*a, np.float32(0.3), np.float32(0.2), np.float32(0.5), window=31)
              for a in args]
    for a, b in zip(*scores):
        np.testing.assert_allclose(np.asarray(a)[:T], np.asarray(b)[:T], rtol=1e-5, atol=1e-6)
    # A shorter clip in the same padding bucket reuses the compiled kernels.
    det = detect(bad, keypoints=info["keypoints"], masks=info["masks"], camera=cam)
    sizes = (keypoint_scores._cache_size(), mask_scores._cache_size())
    short = bad.slice(0, T - 20)
    det_short = detect(short, keypoints=info["keypoints"][:T - 20], masks=info["masks"][:T - 20],
                       camera=camera_from_clip(short))
    assert (keypoint_scores._cache_size(), mask_scores._cache_size()) == sizes
    assert det_short.flags.shape == (T - 20,) and det.flags.shape == (T,)


def test_blending_and_interpolation_run_on_the_host(cmu):
    """np_slerp is rotations.slerp; blending and interpolation compile nothing for a new length."""
    import logging

    rng = np.random.default_rng(0)
    q0 = R.quat_normalize(rng.standard_normal((5, 24, 4))).astype(np.float32)
    q1 = R.quat_normalize(rng.standard_normal((5, 24, 4))).astype(np.float32)
    w = rng.uniform(0, 1, (5, 24)).astype(np.float32)
    np.testing.assert_allclose(np_slerp(q0, q1, w), np.asarray(R.slerp(q0, q1, w)), atol=2e-6)
    messages = []

    class Catch(logging.Handler):
        def emit(self, record):
            messages.append(record.getMessage())

    handler = Catch()
    logging.getLogger("jax").addHandler(handler)
    try:
        with jax.log_compiles():
            for n in (7, 11):  # segment lengths not seen before
                out = interpolate_segments(cmu, [(20, 20 + n), (60, 60 + n + 2)])
                root, rot = blend(cmu.root_pos[:n], cmu.local_rot[:n], cmu.root_pos[n:2 * n],
                                  cmu.local_rot[n:2 * n], np.linspace(0, 1, n))
    finally:
        logging.getLogger("jax").removeHandler(handler)
    assert not [m for m in messages if "ompil" in m], messages[:3]
    np.testing.assert_allclose(root[-1], cmu.root_pos[2 * n - 1], atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(rot[0] * cmu.local_rot[0], -1)), 1.0, atol=1e-6)
    assert out.num_frames == cmu.num_frames
