"""The video-capture degradation model: determinism, identity at strength 0, burst flags, the
synthetic video signals against the 2D metrics, the jitter's acceleration and preset ordering."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore import metrics as M
from mjxrestore.degrade import BURST_KINDS, DegradeConfig, degrade, planted, preset
from mjxrestore.degrade.core import skate_slide
from mjxrestore.degrade.noise import autocorrelation, correlated_noise, gaussian_kernel
from mjxrestore.humanoid.skeleton import Skeleton
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.kinematics import forward_kinematics

# Every continuous flaw off: what is left is set per test.
QUIET = dict(rot_jitter_deg=0.0, root_jitter_m=0.0, depth_drift_m=0.0, vertical_offset_m=0.0,
             skate_speed=0.0, burst_rate=0.0, kp_noise_px=0.0, kp_dropout=0.0)
# The standing clip's tests share one compiled program with a small image.
SMALL = dict(QUIET, image_width=64, image_height=48)


@pytest.fixture(scope="module")
def walk(motions_dir):
    return load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt")


@pytest.fixture(scope="module")
def still():
    """A person standing still in the rest pose on the floor for 160 frames at 30 fps."""
    T = 160
    root = np.tile([0.0, 0.0, Skeleton().rest_root_height()], (T, 1))
    return Clip(30.0, root, np.tile([1.0, 0, 0, 0], (T, 24, 1)))


def fk(clip):
    return forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))


def test_same_seed_same_output_and_seeds_differ(walk):
    a, ia = degrade(walk, preset("default"), jax.random.key(3))
    b, ib = degrade(walk, preset("default"), jax.random.key(3))
    c, _ = degrade(walk, preset("default"), jax.random.key(4))
    np.testing.assert_array_equal(np.asarray(a.local_rot), np.asarray(b.local_rot))
    np.testing.assert_array_equal(np.asarray(a.root_pos), np.asarray(b.root_pos))
    np.testing.assert_array_equal(np.asarray(ia["masks"]), np.asarray(ib["masks"]))
    np.testing.assert_array_equal(np.asarray(ia["keypoints"]), np.asarray(ib["keypoints"]))
    assert np.abs(np.asarray(a.root_pos) - np.asarray(c.root_pos)).max() > 1e-3
    assert a.num_frames == walk.num_frames and a.extras["cam_R"].shape == (walk.num_frames, 3, 3)


def test_strength_zero_is_identity_and_clean_signals_score_one(walk):
    bad, info = degrade(walk, DegradeConfig(strength=0.0), jax.random.key(0))
    np.testing.assert_allclose(np.asarray(bad.root_pos), walk.root_pos, atol=1e-6)
    np.testing.assert_allclose(np.asarray(bad.local_rot), walk.local_rot, atol=1e-6)
    assert not bool(jnp.any(info["flawed"]))
    pos, rot = fk(walk)
    K, Rc, t = info["cam_K"], info["cam_R"], info["cam_t"]
    masks = info["masks"]
    assert masks.shape == (walk.num_frames, 144, 192) and masks.dtype == jnp.bool_
    # The person is in view and covers a plausible part of the image.
    assert 0.01 < float(jnp.mean(masks)) < 0.2
    # Clean keypoints without noise or misses: OKS = 1 exactly; clean body points in clean masks.
    assert float(jnp.min(info["keypoints"][..., 2])) == 1.0
    uv, _ = M.project_coco(pos, rot, K, Rc, t)
    np.testing.assert_allclose(M.oks(uv, info["keypoints"]), 1.0, atol=1e-6)
    share = M.mask_share_per_frame(M.surface_points(pos, rot), masks, K, Rc, t)
    assert float(jnp.min(share)) > 0.99


def test_flagged_frames_are_exactly_the_burst_frames_and_lower_oks_mps(walk):
    cfg = DegradeConfig(**{**QUIET, "burst_rate": 6.0})
    key = jax.random.key(5)
    bad, info = degrade(walk, cfg, key)
    ref, _ = degrade(walk, cfg.replace(burst_rate=0.0), key)
    flawed = np.asarray(info["flawed"])
    d_rot = np.abs(np.asarray(bad.local_rot) - np.asarray(ref.local_rot)).max(axis=(1, 2))
    d_root = np.abs(np.asarray(bad.root_pos) - np.asarray(ref.root_pos)).max(axis=1)
    changed = (d_rot > 1e-4) | (d_root > 1e-4)
    assert flawed.sum() >= 6
    np.testing.assert_array_equal(changed, flawed)
    # Runs of flawed frames last burst_min..burst_max frames and never touch.
    edges = np.diff(np.concatenate([[0], flawed.astype(int), [0]]))
    lengths = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
    assert lengths.min() >= cfg.burst_min_frames and lengths.max() <= cfg.burst_max_frames
    kinds = np.asarray(info["burst_kind"])
    assert set(kinds[flawed]) <= set(range(len(BURST_KINDS))) and set(kinds[~flawed]) == {-1}
    # Scored against the clean video's signals, flawed frames fall below the clean ones.
    pos, rot = fk(bad)
    K, Rc, t = info["cam_K"], info["cam_R"], info["cam_t"]
    uv, _ = M.project_coco(pos, rot, K, Rc, t)
    oks, _ = M.oks_per_frame(uv, info["keypoints"])
    share = M.mask_share_per_frame(M.surface_points(pos, rot), info["masks"], K, Rc, t)
    oks, share = np.asarray(oks), np.asarray(share)
    np.testing.assert_allclose(oks[~flawed], 1.0, atol=1e-5)
    assert oks[flawed].max() < 0.999 and oks[flawed].mean() < 0.85
    assert share[~flawed].min() > 0.99 and share[flawed].mean() < share[~flawed].mean() - 0.05


def test_correlated_noise_statistics():
    k = gaussian_kernel(2.0)
    n = np.asarray(correlated_noise(jax.random.key(0), 4000, (8,), 2.0))
    assert abs(n.std() - 1.0) < 0.03  # unit L2 kernel keeps unit variance
    lag1 = np.mean(n[1:] * n[:-1])
    # rho(1) = sum_i k_i k_{i+1} ~ exp(-1/16) = 0.939 for sigma 2.
    assert abs(lag1 - autocorrelation(k, 1)) < 0.03 and abs(autocorrelation(k, 1) - 0.939) < 0.01


def test_root_jitter_acceleration_error_matches_theory(still):
    sigma = 0.01
    cfg = DegradeConfig(**{**SMALL, "root_jitter_m": sigma})
    bad, _ = degrade(still, cfg, jax.random.key(1))
    clean, _ = fk(still)
    noisy, _ = fk(bad)
    # Every joint moves with the root noise n_t (per-axis std sigma, correlation rho(k)). Its second
    # difference has per-axis variance sigma^2 (6 - 8 rho(1) + 2 rho(2)); the mean norm of a 3D
    # Gaussian with per-axis std s is s sqrt(8 / pi).
    k = gaussian_kernel(cfg.jitter_frames)
    s = sigma * np.sqrt(6 - 8 * autocorrelation(k, 1) + 2 * autocorrelation(k, 2))
    expected_mm = 1000 * s * np.sqrt(8 / np.pi)
    got = float(M.accel_error(noisy, clean, root=None))
    assert got == pytest.approx(expected_mm, rel=0.15)
    assert float(M.accel_error(noisy, clean)) < 1e-3  # root-relative: the root noise cancels


def test_rotation_jitter_acceleration_scales_with_amplitude(still):
    clean, _ = fk(still)
    acc = []
    for deg in (1.0, 2.0):
        bad, _ = degrade(still, DegradeConfig(**{**SMALL, "rot_jitter_deg": deg}),
                         jax.random.key(2))
        acc.append(float(M.accel_error(fk(bad)[0], clean, root=None)))
    # Small-angle noise: joint displacements are linear in the amplitude. Order of magnitude: 1 deg
    # on ~0.1-0.9 m levers is 2-15 mm, times the second-difference factor 0.35 of 1.5-frame noise.
    assert acc[1] / acc[0] == pytest.approx(2.0, rel=0.05)
    assert 0.3 < acc[0] < 10.0


def test_vertical_offset_and_foot_skate_move_only_the_root(still, walk):
    bad, info = degrade(still, DegradeConfig(**{**SMALL, "vertical_offset_m": 0.05}),
                        jax.random.key(3))
    d = np.asarray(bad.root_pos) - still.root_pos
    np.testing.assert_allclose(d[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(d[:, 2], np.asarray(info["vertical_offset"]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(bad.local_rot), still.local_rot, atol=1e-6)
    pos, _ = fk(bad)
    phys = M.physical_metrics(pos)
    assert float(phys["gp_rate"] + phys["float_rate"]) > 0.2  # the offset floats or sinks it
    # Skating: the root slides only while the clean walk has a planted foot.
    bad, info = degrade(walk, DegradeConfig(**{**QUIET, "skate_speed": 0.5}), jax.random.key(3))
    step = np.linalg.norm(np.diff(np.asarray(bad.root_pos) - walk.root_pos, axis=0), axis=-1)
    contact = np.asarray(info["contact"])
    assert contact.any() and np.all(step[~contact[:-1]] < 1e-6) and step[contact[:-1]].max() > 1e-4
    np.testing.assert_array_equal(contact, np.asarray(planted(fk(walk)[0], walk.fps, 0.03)))
    clean = M.to_host(M.foot_skate(*fk(walk)))
    skated = M.to_host(M.foot_skate(*fk(bad)))
    assert skated["fs"] > clean["fs"] + 1.0


def test_skate_slide_is_bounded_and_moves_only_in_contact():
    # 10 minutes always in contact at a constant 0.1 m/s: without decay the slide grows to 60 m;
    # with time constant tau it settles at v * tau (geometric sum of steps v/fps, decay
    # exp(-1/(tau fps))).
    fps, T, v, tau = 30.0, 18000, 0.1, 3.0
    step = jnp.tile(jnp.array([[v / fps, 0.0]]), (T, 1))
    always = jnp.ones(T, bool)
    walk_away = np.asarray(skate_slide(step, always, fps, 0.0))
    assert walk_away[-1, 0] == pytest.approx(v * (T - 1) / fps, rel=1e-3)
    held = np.asarray(skate_slide(step, always, fps, tau))
    limit = (v / fps) / (1.0 - np.exp(-1.0 / (tau * fps)))
    assert held[-1, 0] == pytest.approx(limit, rel=1e-3)
    assert limit == pytest.approx(v * tau, rel=0.02)
    assert np.all(np.diff(held[:, 0]) >= 0) and held[0, 0] == 0.0
    # Contact every other second: the offset changes only at frames after a planted one.
    contact = (jnp.arange(T) // 30) % 2 == 0
    part = np.asarray(skate_slide(step, contact, fps, tau))
    moved = np.abs(np.diff(part[:, 0])) > 0
    c = np.asarray(contact[:-1])
    assert not moved[~c].any() and moved[:300][c[:300]].all()  # (later: near the fixed point)
    assert part[:, 0].max() < limit + 1e-6


def test_keypoint_noise_and_dropout(still):
    cfg = DegradeConfig(**{**SMALL, "kp_noise_px": 2.0, "kp_dropout": 0.2})
    _, info = degrade(still, cfg, jax.random.key(4))
    kp = np.asarray(info["keypoints"])
    dropped = kp[..., 2] == 0
    assert abs(dropped.mean() - 0.2) < 0.03 and np.all(kp[dropped][:, :2] == 0)
    pos, rot = fk(still)
    uv, _ = M.project_coco(pos, rot, info["cam_K"], info["cam_R"], info["cam_t"])
    err = (kp[..., :2] - np.asarray(uv))[~dropped]
    assert abs(err.std() - 2.0) < 0.1
    # Confidence exp(-|e|^2 / (2 (3 sigma)^2)) follows the error.
    conf = np.exp(-np.sum(err ** 2, -1) / (2 * 6.0 ** 2))
    np.testing.assert_allclose(kp[..., 2][~dropped], conf, rtol=1e-4)


def test_keypoint_side_swaps_exchange_left_and_right_of_whole_frames(still):
    cfg = DegradeConfig(**{**SMALL, "kp_noise_px": 2.0, "kp_dropout": 0.2})
    _, plain = degrade(still, cfg, jax.random.key(4))
    _, swapped = degrade(still, cfg.replace(kp_side_swap=0.3), jax.random.key(4))
    a, b = np.asarray(plain["keypoints"]), np.asarray(swapped["keypoints"])
    same = np.all(a == b, axis=(1, 2))
    flipped = np.all(a[:, M.keypoints.COCO17_FLIP] == b, axis=(1, 2))
    # Every frame is either untouched (noise and misses as without the option) or flipped whole.
    assert np.all(same | flipped) and abs((~same).mean() - 0.3) < 0.06
    np.testing.assert_array_equal(np.asarray(plain["masks"]), np.asarray(swapped["masks"]))
    with pytest.raises(ValueError, match="kp_side_swap"):
        DegradeConfig(kp_side_swap=1.5)


def test_the_clean_preset_is_the_identity(walk):
    """`--degrade clean`: the benchmark's rows are then what restoration does to clean mocap."""
    from mjxrestore.cli import build_parser
    from mjxrestore.degrade.config import PRESETS

    bad, info = degrade(walk, preset("clean"), jax.random.key(5))
    np.testing.assert_array_equal(np.asarray(bad.root_pos), np.asarray(walk.root_pos))
    np.testing.assert_allclose(np.asarray(bad.local_rot), np.asarray(walk.local_rot), atol=1e-6)
    assert not np.asarray(info["flawed"]).any()
    choices = next(a.choices for a in build_parser()._subparsers._group_actions[0].choices[
        "benchmark"]._actions if a.dest == "degrade")
    assert list(choices) == list(PRESETS)


def test_presets_are_ordered_on_the_metrics(walk):
    pos, rot = fk(walk)
    rows = {}
    for name in ("mild", "default", "hard"):
        bad, info = degrade(walk, preset(name), jax.random.key(0))
        bpos, brot = fk(bad)
        m = {**M.camera_metrics(bpos, pos), **M.world_metrics(bpos, pos),
             **M.physical_metrics(bpos, brot)}
        m["offset"] = m["gp_all"] + m["float"]
        m["flawed"] = jnp.mean(info["flawed"])
        rows[name] = M.to_host(m)
    for key in ("mpjpe", "pa_mpjpe", "accel", "wa_mpjpe", "w_mpjpe", "offset"):
        assert rows["mild"][key] < rows["default"][key] < rows["hard"][key], key
    assert rows["mild"]["flawed"] <= rows["default"]["flawed"] <= rows["hard"]["flawed"]


def test_config_validation():
    with pytest.raises(ValueError, match="rot_jitter_deg"):
        DegradeConfig(rot_jitter_deg=-1.0)
    with pytest.raises(ValueError, match="burst_min_frames"):
        DegradeConfig(burst_min_frames=5, burst_max_frames=3)
    with pytest.raises(ValueError, match="kp_dropout"):
        DegradeConfig(kp_dropout=1.5)
    with pytest.raises(ValueError, match="mild"):
        preset("brutal")
    with pytest.raises(ValueError, match="DegradeConfig"):
        degrade(Clip(30.0, np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 24, 1))), {"x": 1})
