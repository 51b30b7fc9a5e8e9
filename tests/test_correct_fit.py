"""The keypoint fit (`correction.fit`): the 2D shape error's invariances by hand, a slerp-filled gap
of a real clip pulled towards the clean motion by the clean clip's keypoints while every other
frame stays exactly as it was, the batched fit of several clips equal to fitting each alone, bad
input, and `correct` (and `correct_many`, fits batched; the `mjxrestore correct` command) running
it after a repair."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.correction import (CorrectConfig, correct_many_with_report, correct_with_report,
                                   fit_keypoints)
from mjxrestore.correction import interpolate_segments
from mjxrestore.correction.fit import (MIN_VISIBLE, MaskTarget, capsule_image, fit_keypoints_many,
                                   fit_to_video, mask_error, shape_error, spread_samples)
from mjxrestore.degrade.video import render_masks
from mjxrestore.correction.inputs import Camera
from mjxrestore.humanoid.skeleton import JOINT_INDEX
from mjxrestore.metrics import camera, keypoints
from mjxrestore.metrics.keypoints import COCO17_FLIP
from mjxrestore.motion import rotations as R
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.kinematics import forward_kinematics

GAP = (30, 50)  # 0.67 s of CMU 01_01 (a jump with turns) at 30 fps


@pytest.fixture(scope="module")
def scene(motions_dir):
    """(clean clip, Camera, the clean clip's COCO-17 keypoints [T, 17, 3] with 1 px noise; the
    person is ~120 px tall)."""
    clip = load_clip(motions_dir / "cmu" / "01_01.bvh", fps=30.0, ground_align=True).slice(0, 120)
    T = clip.num_frames
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    eye = jnp.tile(jnp.array([[4.0, 1.0, 1.3]]), (T, 1))
    Rc, t = camera.look_at(eye, jnp.tile(pos[T // 2, 0][None], (T, 1)))
    K = camera.intrinsics(320, 240, 60.0)
    uv, _ = keypoints.project_coco(pos, rot, K, Rc, t)
    noise = np.random.default_rng(0).normal(0.0, 1.0, (T, 17, 2))
    kp = np.concatenate([np.asarray(uv) + noise, np.ones((T, 17, 1))], -1).astype(np.float32)
    return clip, Camera(np.asarray(K), np.asarray(Rc), np.asarray(t), 320, 240), kp


def _joint_error(a, b, frames):
    pa, _ = forward_kinematics(jnp.asarray(a.root_pos), jnp.asarray(a.local_rot))
    pb, _ = forward_kinematics(jnp.asarray(b.root_pos), jnp.asarray(b.local_rot))
    rel = lambda p: np.asarray(p - p[:, :1])  # noqa: E731  (pelvis-aligned, as MPJPE)
    return np.linalg.norm(rel(pa)[frames] - rel(pb)[frames], axis=-1).mean()


def _knees_flipped(clip, s, e):
    """The clip with the capture broken on frames [s, e) (both knees bent the wrong way by 70
    degrees), then slerp-filled across them."""
    local = np.array(clip.local_rot)
    flip = np.asarray(R.quat_from_axis(1, jnp.float32(-1.2)))
    for j in ("L_Knee", "R_Knee"):
        local[s:e, JOINT_INDEX[j]] = np.asarray(R.quat_mul(flip, local[s:e, JOINT_INDEX[j]]))
    return interpolate_segments(clip.replace(local_rot=local), [(s, e)])


def test_shape_error_ignores_image_position_and_size_but_not_pose():
    rng = np.random.default_rng(1)
    uv = rng.uniform(50, 150, (3, 17, 2)).astype(np.float32)
    conf = np.ones((3, 17, 1), np.float32)
    moved = 2.5 * uv + np.array([40.0, -30.0], np.float32)  # same 2D shape, elsewhere, larger
    err, has = shape_error(jnp.asarray(uv), jnp.asarray(np.concatenate([moved, conf], -1)), 0.3)
    np.testing.assert_allclose(np.asarray(err), 0.0, atol=1e-6)
    assert np.asarray(has).all()
    # A wrist 30 px away in frame 1 only; frame 2 has only MIN_VISIBLE - 1 confident keypoints.
    obs = np.concatenate([uv, conf], -1)
    obs[1, 9, :2] += 30.0
    obs[2, MIN_VISIBLE - 1:, 2] = 0.1
    obs[2, 0, :2] += 50.0
    err, has = (np.asarray(a) for a in shape_error(jnp.asarray(uv), jnp.asarray(obs), 0.3))
    assert err[0] < 1e-6 and err[1] > 1e-3 and err[2] == 0.0
    np.testing.assert_array_equal(has, [True, True, False])
    # Left and right exchanged by the detector: an error, unless the fit is side-invariant.
    flipped = np.concatenate([uv, conf], -1)[:, COCO17_FLIP]
    one_sided, _ = shape_error(jnp.asarray(uv), jnp.asarray(flipped), 0.3)
    either, _ = shape_error(jnp.asarray(uv), jnp.asarray(flipped), 0.3, side_invariant=True)
    assert np.asarray(one_sided).min() > 1e-2
    np.testing.assert_allclose(np.asarray(either), 0.0, atol=1e-6)


def test_fit_pulls_a_slerp_filled_gap_towards_the_clean_motion(scene):
    clip, cam, kp = scene
    s, e = GAP
    filled = _knees_flipped(clip, s, e)
    out, info = fit_keypoints(filled, [GAP], kp, cam)
    frames = np.arange(s, e)
    before, after = _joint_error(filled, clip, frames), _joint_error(out, clip, frames)
    # Measured: 32 -> 16 mm (slerp across the gap -> fitted).
    assert info["frames"] == e - s and info["loss_last"] < 0.8 * info["loss_first"]
    assert after < 0.7 * before, (before, after)
    # Every other frame exactly as it was, rotations unit quaternions.
    rest = np.ones(clip.num_frames, bool)
    rest[s:e] = False
    for field in ("local_rot", "root_pos"):
        np.testing.assert_array_equal(np.asarray(getattr(out, field))[rest],
                                      np.asarray(getattr(filled, field))[rest])
    q = np.asarray(out.local_rot)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    # Continuous at the borders: the joints' step into and out of the gap is no larger than the
    # clean motion's largest frame-to-frame step around it.
    p_out, _ = forward_kinematics(jnp.asarray(out.root_pos), jnp.asarray(out.local_rot))
    p_ref, _ = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    step = lambda p, i: np.linalg.norm(np.asarray(p[i] - p[i - 1]), axis=-1).max()  # noqa: E731
    ref_step = max(step(p_ref, i) for i in range(s - 3, e + 4))
    assert step(p_out, s) < 1.5 * ref_step and step(p_out, e) < 1.5 * ref_step


@pytest.fixture(scope="module")
def scene_masks(scene):
    """The scene's human masks [T, 240, 320] rendered from the clean clip (the capsule body)."""
    clip, cam, _ = scene
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    return np.asarray(render_masks(pos, rot, dict(K=jnp.asarray(cam.K), R=jnp.asarray(cam.R),
                                                  t=jnp.asarray(cam.t)), 240, 320))


def _mask_target(masks, frames, samples=96):
    """A MaskTarget for the given frames with the identity placement (the same camera)."""
    rng = np.random.default_rng(0)
    out = []
    for f in frames:
        v, u = np.nonzero(masks[f])
        px = np.stack([u, v], -1).astype(np.float32)
        radius = np.sqrt(np.mean(np.sum((px - px.mean(0)) ** 2, -1)))
        out.append((px[rng.choice(len(u), samples)], radius, np.sqrt(len(u) / samples)))
    n = len(frames)
    return MaskTarget(jnp.asarray(np.stack([o[0] for o in out])), jnp.ones(n),
                      jnp.ones(n), jnp.zeros((n, 2)), jnp.asarray([o[1] for o in out]),
                      jnp.asarray([o[2] for o in out]), jnp.asarray([240.0, 320.0]))


def test_mask_error_is_small_for_the_pose_the_mask_shows_and_large_for_another(scene,
                                                                               scene_masks):
    clip, cam, _ = scene
    frames = np.arange(30, 50)
    tgt = _mask_target(scene_masks, frames)
    K, Rc, t = jnp.asarray(cam.K), jnp.asarray(cam.R[frames]), jnp.asarray(cam.t[frames])

    def error(c):
        pos, rot = forward_kinematics(jnp.asarray(c.root_pos[frames]),
                                      jnp.asarray(c.local_rot[frames]))
        return np.asarray(mask_error(*capsule_image(pos, rot, K, Rc, t), tgt))

    same, flipped = error(clip), error(_knees_flipped(clip, 30, 50))
    # The mask is drawn from these capsules: only the samples' spacing and pixel rounding are
    # left (measured: median 1.6e-5, mean 3.4e-4 over the 20 frames); a pose with both knees
    # bent the wrong way leaves mask pixels uncovered and capsule points outside the mask
    # (median 3.2e-3, mean 3.0e-3).
    assert np.median(same) < 1e-4 and np.median(flipped) > 20 * np.median(same), (same, flipped)
    assert flipped.mean() > 5 * same.mean()


def test_spread_samples_cover_the_mask_better_than_independent_draws():
    # A torso block with one thin limb (560 of 8,560 pixels): count pixels of the mask, each at
    # most once, which leave smaller unsampled gaps than as many independent draws do, and
    # which reach the limb.
    m = np.zeros((200, 200), bool)
    m[20:120, 60:140] = True
    m[120:190, 95:103] = True
    v, u = np.nonzero(m)
    px = np.stack([u, v], -1).astype(np.float32)

    def widest_gap(q):  # the farthest any mask pixel is from its nearest sample (pixels)
        return np.sqrt(((px[:, None] - q[None]) ** 2).sum(-1).min(1)).max()

    for count in (24, 96):
        gaps = {"spread": [], "iid": []}
        for seed in range(5):
            q = spread_samples(px, count, np.random.default_rng(seed))
            assert q.shape == (count, 2) and len(np.unique(q, axis=0)) == count
            assert m[q[:, 1].astype(int), q[:, 0].astype(int)].all()
            assert (q[:, 1] >= 120).sum() >= 2  # the limb is sampled
            gaps["spread"].append(widest_gap(q))
            iid = px[np.random.default_rng(seed).choice(len(px), count, replace=False)]
            gaps["iid"].append(widest_gap(iid))
        assert np.mean(gaps["spread"]) < 0.8 * np.mean(gaps["iid"]), gaps
    # Fewer pixels than samples: all of them, repeated.
    few = px[:10]
    got = spread_samples(few, 16, np.random.default_rng(0))
    assert len(got) == 16 and set(map(tuple, got)) == set(map(tuple, few))


def test_masks_alone_pull_a_slerp_filled_gap_towards_the_clean_motion(scene, scene_masks):
    clip, cam, kp = scene
    s, e = GAP
    filled = _knees_flipped(clip, s, e)
    out, info = fit_to_video(filled, [GAP], None, scene_masks, cam)
    frames = np.arange(s, e)
    before, after = _joint_error(filled, clip, frames), _joint_error(out, clip, frames)
    assert info["signals"] == "masks" and info["frames"] == e - s
    assert info["loss_last"] < 0.8 * info["loss_first"]
    assert after < 0.85 * before, (before, after)
    rest = np.ones(clip.num_frames, bool)
    rest[s:e] = False
    np.testing.assert_array_equal(np.asarray(out.local_rot)[rest],
                                  np.asarray(filled.local_rot)[rest])
    # Masks and keypoints together; fit_mask_weight = 0 is the keypoint fit exactly.
    both, info_both = fit_to_video(filled, [GAP], kp, scene_masks, cam)
    assert info_both["signals"] == "keypoints+masks"
    assert _joint_error(both, clip, frames) < 0.7 * before
    off = CorrectConfig(fit_mask_weight=0.0)
    kp_only, _ = fit_to_video(filled, [GAP], kp, scene_masks, cam, off)
    np.testing.assert_array_equal(np.asarray(kp_only.local_rot),
                                  np.asarray(fit_keypoints(filled, [GAP], kp, cam)[0].local_rot))
    with pytest.raises(ValueError, match="field 'masks': expected \\[120, H, W\\]"):
        fit_to_video(filled, [GAP], None, scene_masks[:10], cam)


def test_batched_fit_of_several_clips_equals_fitting_each_alone(scene):
    clip, cam, kp = scene
    # Three clips of different lengths, gaps and cameras, one with nothing to fit: the batch is
    # padded (frames to a shared length, 3 problems to 4) and must not change any result.
    short = clip.slice(10, 100)
    moved = Camera(cam.K * np.array([[1.2], [1.2], [1.0]], np.float32), cam.R[10:100],
                   cam.t[10:100] + np.array([0.1, 0.0, 0.5], np.float32), 320, 240)
    uv, _ = keypoints.project_coco(*forward_kinematics(jnp.asarray(short.root_pos),
                                                       jnp.asarray(short.local_rot)),
                                   jnp.asarray(moved.K), jnp.asarray(moved.R),
                                   jnp.asarray(moved.t))
    kp_short = np.concatenate([np.asarray(uv), np.ones((90, 17, 1))], -1).astype(np.float32)
    clips = [_knees_flipped(clip, *GAP), _knees_flipped(short, 50, 62), clip,
             _knees_flipped(clip, 70, 110)]
    frames = [[GAP], [(50, 62)], [], [(70, 110)]]
    kps, cams = [kp, kp_short, kp, kp], [cam, moved, cam, cam]
    refs = [clip, short, clip, clip]
    many = fit_keypoints_many(clips, frames, kps, cams)
    assert many[2][0] is clips[2] and many[2][1]["frames"] == 0
    for i in (0, 1, 3):
        alone, info = fit_keypoints(clips[i], frames[i], kps[i], cams[i])
        out, info_many = many[i]
        (s, e), = frames[i]
        assert info_many["frames"] == info["frames"] == e - s
        # The same problem (its first loss to float precision); 500 Adam steps then amplify the
        # float noise of the differently padded batch a little (measured: <= 8 % in the last
        # loss, <= 0.01 in the quaternions, <= 0.24 mm in the joint error).
        np.testing.assert_allclose(info_many["loss_first"], info["loss_first"], rtol=1e-5)
        assert info_many["loss_last"] < 0.8 * info_many["loss_first"]
        np.testing.assert_allclose(np.asarray(out.local_rot), np.asarray(alone.local_rot),
                                   atol=3e-2)
        np.testing.assert_allclose(np.asarray(out.root_pos), np.asarray(alone.root_pos),
                                   atol=5e-3)
        err = [_joint_error(c, refs[i], np.arange(s, e)) for c in (clips[i], alone, out)]
        assert err[2] < err[0] and abs(err[2] - err[1]) < 5e-4, err  # measured: <= 0.24 mm
        np.testing.assert_array_equal(np.asarray(out.local_rot)[:s - 2],
                                      np.asarray(clips[i].local_rot)[:s - 2])
    with pytest.raises(ValueError, match="as many frame masks, keypoint arrays, masks and cameras"):
        fit_keypoints_many(clips, frames[:3], kps, cams)


def test_fit_input_errors_and_no_op(scene):
    clip, cam, kp = scene
    with pytest.raises(ValueError, match=r"field 'keypoints': expected \[120, 17, 3\]"):
        fit_keypoints(clip, [GAP], kp[:, :13], cam)
    with pytest.raises(ValueError, match=r"expected a \[120\] frame mask"):
        fit_keypoints(clip, np.zeros(119, bool), kp, cam)
    nan = kp.copy()
    nan[3, 4, 0] = np.nan
    with pytest.raises(ValueError, match="field 'keypoints': contains NaN"):
        fit_keypoints(clip, [GAP], nan, cam)
    nan_masks = np.ones((clip.num_frames, 8, 8), np.float32)
    nan_masks[5, 2, 2] = np.nan  # not thresholded to False silently
    with pytest.raises(ValueError, match="field 'masks': contains NaN"):
        fit_to_video(clip, [GAP], kp, nan_masks, cam)
    same, info = fit_keypoints(clip, [], kp, cam)
    assert same is clip and info["frames"] == 0
    with pytest.raises(ValueError, match="CorrectConfig: field 'fit_smooth'"):
        CorrectConfig(fit_smooth=-1.0)


def test_correct_fits_the_repaired_frames_when_keypoints_are_given(scene):
    clip, cam, kp = scene
    s, e = GAP
    local = np.array(clip.local_rot)
    tip = np.asarray(R.quat_from_axis(0, jnp.float32(np.pi / 2)))
    local[s:e, 0] = np.asarray(R.quat_mul(tip, local[s:e, 0]))  # the pelvis tipped over
    bad = clip.replace(local_rot=local)
    cfg = CorrectConfig(method="interpolate", align_window=0)
    out, report = correct_with_report(bad, keypoints=kp, camera=cam, config=cfg)
    plain, report_plain = correct_with_report(bad, keypoints=kp, camera=cam, config=CorrectConfig(
        method="interpolate", align_window=0, fit_keypoints=False))
    flags = report.detection.flags
    assert flags[s:e].all() and report_plain.fit is None
    assert report.fit["frames"] == out.meta["video_fit_frames"] == int(flags.sum())
    assert out.meta["correct_method"] == "interpolate"
    np.testing.assert_array_equal(np.asarray(out.local_rot)[~flags],
                                  np.asarray(plain.local_rot)[~flags])
    frames = np.flatnonzero(flags)
    assert _joint_error(out, clip, frames) < 0.8 * _joint_error(plain, clip, frames)


def test_correct_many_repairs_each_clip_as_correct_does(scene):
    clip, cam, kp = scene
    s, e = GAP
    local = np.array(clip.local_rot)
    tip = np.asarray(R.quat_from_axis(0, jnp.float32(np.pi / 2)))
    local[s:e, 0] = np.asarray(R.quat_mul(tip, local[s:e, 0]))
    bad = clip.replace(local_rot=local)
    other_local = np.array(clip.local_rot)
    other_local[80:95, 0] = np.asarray(R.quat_mul(tip, other_local[80:95, 0]))
    other = clip.replace(local_rot=other_local)
    cfg = CorrectConfig(method="interpolate", align_window=0)
    with pytest.warns(UserWarning, match="neither masks nor keypoints"):
        many = correct_many_with_report([bad, clip, other], keypoints=[kp, None, kp],
                                        cameras=[cam, None, cam], config=cfg)
    assert many[1][0] is clip and many[1][1].method == "none"
    for i, c in ((0, bad), (2, other)):
        alone, report = correct_with_report(c, keypoints=kp, camera=cam, config=cfg)
        out, rep = many[i]
        np.testing.assert_array_equal(rep.detection.flags, report.detection.flags)
        assert rep.fit["frames"] == report.fit["frames"] == out.meta["video_fit_frames"] > 0
        frames = np.flatnonzero(rep.detection.flags)
        assert abs(_joint_error(out, clip, frames) - _joint_error(alone, clip, frames)) < 5e-4
        np.testing.assert_array_equal(np.asarray(out.local_rot)[~rep.detection.flags],
                                      np.asarray(alone.local_rot)[~rep.detection.flags])
    with pytest.raises(ValueError, match="correct_many: field 'cameras': expected one entry per"):
        correct_many_with_report([bad, other], keypoints=[kp, kp], cameras=[cam], config=cfg)


def test_correct_command_writes_the_corrected_clip_and_its_report(scene, tmp_path, capsys):
    from mjxrestore.cli import main

    clip, cam, kp = scene
    s, e = GAP
    local = np.array(clip.local_rot)
    tip = np.asarray(R.quat_from_axis(0, jnp.float32(np.pi / 2)))
    local[s:e, 0] = np.asarray(R.quat_mul(tip, local[s:e, 0]))
    clip_file = clip.replace(local_rot=local).save(tmp_path / "bad.npz")
    np.savez(tmp_path / "kp.npz", keypoints=kp)
    np.savez(tmp_path / "cam.npz", K=cam.K, R=cam.R, t=cam.t)
    out = tmp_path / "out"
    args = ["correct", str(clip_file), "--keypoints", str(tmp_path / "kp.npz"), "--camera",
            str(tmp_path / "cam.npz"), "--out", str(out), "correct.method=interpolate",
            "correct.align_window=0"]
    assert main(args) == 0
    assert "motion correction:" in capsys.readouterr().err
    report = json.loads((out / "correction.json").read_text())
    corr = report["correction"]
    assert corr["method"] == "interpolate" and corr["flagged_frames"] >= e - s
    assert corr["video_fit"]["frames"] == corr["flagged_frames"]
    fixed = load_clip(out / "corrected.npz")
    assert fixed.num_frames == clip.num_frames and (out / "corrected.bvh").is_file()
    frames = np.arange(s, e)
    bad = load_clip(clip_file)
    assert _joint_error(fixed, clip, frames) < 0.3 * _joint_error(bad, clip, frames)
    assert set(report["physical_before"]) == set(report["physical_after"])
    # Nothing to check against: a clear error, nothing written.
    assert main(["correct", str(clip_file), "--out", str(tmp_path / "o2")]) == 2
    assert "neither --masks nor --keypoints" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()
