"""Metrics on constructed cases with hand-derived values (derivations in the comments)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore import metrics as M
from mjxrestore.humanoid.skeleton import JOINT_INDEX, SOLE_BELOW_ANKLE, Skeleton
from mjxrestore.metrics import body, physical
from mjxrestore.motion import rotations as R
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.kinematics import forward_kinematics

J = JOINT_INDEX


def standing(heights):
    """Rest-pose joint positions [T, 24, 3] with the soles at the given heights (m)."""
    sk = Skeleton()
    rest = sk.rest_positions()
    rest[:, 2] += sk.rest_root_height()
    return np.stack([rest + np.array([0.0, 0.0, h]) for h in heights]).astype(np.float32)


# --- body proxy -------------------------------------------------------------------------------


def test_body_proxy_rest_pose_stands_on_floor():
    pos = standing([0.0, 0.25])
    # rest_root_height puts the soles (SOLE_BELOW_ANKLE under the ankles) at z = 0.
    np.testing.assert_allclose(body.lowest_point_height(pos), [0.0, 0.25], atol=1e-6)
    soles = np.asarray(body.sole_points(pos))
    np.testing.assert_allclose(soles[0, :, 2], 0.0, atol=1e-6)
    np.testing.assert_allclose(soles[0, 0], pos[0, J["L_Ankle"]] - [0, 0, SOLE_BELOW_ANKLE],
                               atol=1e-6)


def test_sole_points_follow_the_foot_rotation():
    pos = standing([0.0])
    rot = np.tile(np.array([1.0, 0, 0, 0], np.float32), (1, 24, 1))
    # Ankle turned +90 deg about y: its down axis (0,0,-1) becomes (-1,0,0); the heel point moves
    # 0.08 m behind the ankle instead of below it.
    rot[0, J["L_Ankle"]] = np.asarray(R.quat_from_axis(1, np.pi / 2))
    heel = np.asarray(body.sole_points(pos, rot))[0, 0]
    np.testing.assert_allclose(heel, pos[0, J["L_Ankle"]] + [-SOLE_BELOW_ANKLE, 0, 0], atol=1e-6)


def test_surface_points_lie_on_capsule_surfaces():
    pos = standing([0.0])
    pts = np.asarray(body.surface_points(pos, n_along=3, n_around=5))[0]
    caps = body.capsules(pos)
    per = 3 * 5 + 2
    assert pts.shape == (body.NUM_CAPSULES * per, 3)
    owner = np.repeat(np.arange(body.NUM_CAPSULES), per)  # capsule of each point
    d = physical.segment_distance(pts, pts, caps.a[0, owner], caps.b[0, owner])
    np.testing.assert_allclose(d, body.CAPSULE_RADIUS[owner], atol=1e-5)


def test_capsules_have_finite_gradients_in_the_pose():
    """The pelvis' capsule direction comes from a zero-length bone; its gradient must stay finite
    so that fits can move the root through the body proxy (a translation moves every capsule
    end by the same amount)."""
    pos = jnp.asarray(standing([0.0]))

    def ends(shift):
        c = body.capsules(pos + shift)
        return jnp.sum(c.a[..., 0]) + jnp.sum(c.b[..., 0])

    g = jax.grad(ends)(jnp.zeros(3))
    np.testing.assert_allclose(g, [2 * body.NUM_CAPSULES, 0.0, 0.0], atol=1e-4)


# --- physical ---------------------------------------------------------------------------------


def test_ground_penetration_and_floating_hand_values():
    # Lowest points at 0, -20, -40, +10 mm: penetrating frames 1 and 2, depths 20 and 40 mm.
    gp = physical.ground_penetration(standing([0.0, -0.02, -0.04, 0.01]))
    np.testing.assert_allclose(gp["gp"], 30.0, rtol=1e-4)  # (20 + 40) / 2
    np.testing.assert_allclose(gp["gp_all"], 15.0, rtol=1e-4)  # (0 + 20 + 40 + 0) / 4
    np.testing.assert_allclose(gp["gp_rate"], 0.5)
    # Mask out frame 2: only the 20 mm frame penetrates, 1 of 3 valid frames.
    gp = physical.ground_penetration(standing([0.0, -0.02, -0.04, 0.01]),
                                     mask=np.array([1, 1, 0, 1], bool))
    np.testing.assert_allclose([gp["gp"], gp["gp_rate"]], [20.0, 1 / 3], rtol=1e-4)
    # Heights 0, 50, 100, 10 mm with threshold 30 mm: floating frames 50 and 100 -> mean 75 mm.
    fl = physical.floating(standing([0.0, 0.05, 0.10, 0.01]), threshold=0.03)
    np.testing.assert_allclose([fl["float"], fl["float_rate"]], [75.0, 0.5], rtol=1e-4)


def test_foot_skate_counts_sliding_planted_soles_only():
    pos = standing([0.0] * 4)
    pos = pos + np.arange(4, dtype=np.float32)[:, None, None] * np.array([0.006, 0.008, 0.0],
                                                                         np.float32)
    # All four soles on the floor slide 10 mm per frame (6-8-10 triangle).
    fs = physical.foot_skate(pos)
    np.testing.assert_allclose([fs["fs"], fs["fs_contact"]], [10.0, 1.0], rtol=1e-4)
    # Lift the body in frame 3 (0.2 m > threshold): only pairs (0,1) and (1,2) count; the lift's
    # large horizontal step would otherwise be included.
    pos[3, :, :2] += 0.5
    pos[3, :, 2] += 0.2
    fs = physical.foot_skate(pos)
    np.testing.assert_allclose([fs["fs"], fs["fs_contact"]], [10.0, 2 / 3], rtol=1e-4)


def test_segment_distance_hand_cases_and_brute_force():
    f = lambda *s: float(physical.segment_distance(*map(jnp.asarray, s)))
    # Skew perpendicular segments crossing over each other 1 m apart.
    assert f([-1, 0, 0.], [1, 0, 0.], [0, -1, 1.], [0, 1, 1.]) == pytest.approx(1.0)
    # Collinear, gap of 0.5 between end points.
    assert f([0, 0, 0.], [1, 0, 0.], [1.5, 0, 0.], [3, 0, 0.]) == pytest.approx(0.5)
    # Parallel, overlapping in x, 0.3 apart.
    assert f([0, 0, 0.], [2, 0, 0.], [1, 0.3, 0.], [3, 0.3, 0.]) == pytest.approx(0.3)
    # Point (degenerate segment) against a segment: distance to the nearer end (3-4-5).
    assert f([4, 3, 0.], [4, 3, 0.], [-1, 0, 0.], [0, 0, 0.]) == pytest.approx(5.0)
    # Random segments against a dense brute-force search.
    rng = np.random.default_rng(0)
    s = np.linspace(0, 1, 401)
    for _ in range(20):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        A = p1 + s[:, None] * (q1 - p1)
        Bp = p2 + s[:, None] * (q2 - p2)
        brute = np.min(np.linalg.norm(A[:, None] - Bp[None], axis=-1))
        assert f(p1, q1, p2, q2) == pytest.approx(brute, abs=2e-3)
        assert f(p1, q1, p2, q2) <= brute + 1e-6


def legs_apart(d):
    """Standing pose with both legs straight down, d metres apart (left at +d/2)."""
    pos = standing([0.0])[0].copy()
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        y = sgn * d / 2
        pos[J[f"{side}_Hip"]] = [0.0, y, pos[0, 2] - 0.09]
        pos[J[f"{side}_Knee"]] = [0.0, y, pos[0, 2] - 0.49]
        pos[J[f"{side}_Ankle"]] = [0.0, y, pos[0, 2] - 0.89]
        pos[J[f"{side}_Foot"]] = [0.12, y, pos[0, 2] - 0.94]
    return pos[None]


def test_self_penetration_hand_value():
    assert float(physical.self_penetration(standing([0.0, 0.3]))["sp"]) == 0.0
    # Legs parallel 0.1 m apart. Thighs (r 0.065) are siblings of the pelvis (excluded); the deepest
    # non-adjacent pair is a thigh against the other leg's shin (r 0.05, 3 bones apart), whose axes
    # meet at knee height 0.1 apart: 0.065 + 0.05 - 0.1 = 15 mm. (Shins: 0.1 - 0.1 = 0; feet:
    # 0.08 - 0.1 < 0.)
    sp = physical.self_penetration(legs_apart(0.10))
    np.testing.assert_allclose([sp["sp"], sp["sp_rate"]], [15.0, 1.0], rtol=1e-4)
    # 0.06 m apart: shins overlap 0.1 - 0.06 = 40 mm, thigh-shin 0.115 - 0.06 = 55 mm (deepest).
    np.testing.assert_allclose(physical.self_penetration(legs_apart(0.06))["sp"], 55.0, rtol=1e-4)


def test_physical_metrics_on_real_walk_and_jit_vmap(motions_dir):
    clip = load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    pos, rot = forward_kinematics(clip.root_pos, clip.local_rot)
    m = M.to_host(physical.physical_metrics(pos, rot))
    # A grounded mocap walk: no penetration, no floating, no self-penetration, a few mm of
    # skating per frame (the sole proxy is not the mocap foot).
    assert m["gp"] == 0.0 and m["float"] == 0.0 and m["sp"] == 0.0
    assert 0.0 < m["fs"] < 15.0 and 0.2 < m["fs_contact"] < 0.9
    # Batched over two clips (the second lifted 0.1 m: all frames float) under jit.
    both = jnp.stack([pos, pos + jnp.array([0.0, 0.0, 0.1])])
    out = jax.jit(jax.vmap(physical.physical_metrics))(both, jnp.stack([rot, rot]))
    host = M.to_host(out)
    assert host["float_rate"] == [0.0, 1.0]
    np.testing.assert_allclose(host["fs"][0], m["fs"], rtol=1e-5)


# --- camera and 2D ---------------------------------------------------------------------------


def test_projection_and_look_at():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    uv, z = M.project(np.array([[0.2, -0.1, 2.0]]), K, np.eye(3), np.zeros(3))
    np.testing.assert_allclose(uv, [[60.0, 35.0]], atol=1e-5)  # 50 + 100*0.1, 40 - 100*0.05
    np.testing.assert_allclose(z, [2.0])
    # Camera 4 m behind the origin on -x looking along +x: right = -y, down = -z.
    Rc, t = M.look_at(np.array([-4.0, 0, 0]), np.zeros(3))
    uv, z = M.project(np.array([[0.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), K, Rc, t)
    np.testing.assert_allclose(z, [4.0, 4.0, 4.0], atol=1e-6)
    np.testing.assert_allclose(uv, [[50, 40], [25, 40], [50, 15]], atol=1e-4)
    np.testing.assert_allclose(M.intrinsics(100, 80, 90.0)[0, 0], 50.0, rtol=1e-6)


def test_coco_map_and_face_offsets_rotate_with_the_head():
    pos = standing([0.0])
    rot = np.tile(np.array([1.0, 0, 0, 0], np.float32), (1, 24, 1))
    kp = np.asarray(M.coco_keypoints_3d(pos, rot))[0]
    assert M.COCO17_NAMES[5] == "left_shoulder" and M.COCO17_NAMES[16] == "right_ankle"
    np.testing.assert_allclose(kp[5], pos[0, J["L_Shoulder"]])
    np.testing.assert_allclose(kp[16], pos[0, J["R_Ankle"]])
    np.testing.assert_allclose(kp[0], pos[0, J["Head"]] + [0.105, 0, 0.045], atol=1e-6)
    # Head turned 90 deg left (about z): the nose's forward offset points along +y.
    rot[0, J["Head"]] = np.asarray(R.quat_from_axis(2, np.pi / 2))
    kp = np.asarray(M.coco_keypoints_3d(pos, rot))[0]
    np.testing.assert_allclose(kp[0], pos[0, J["Head"]] + [0.0, 0.105, 0.045], atol=1e-6)


def test_oks_hand_value():
    rng = np.random.default_rng(1)
    target = np.zeros((1, 17, 3), np.float32)
    target[0, :, :2] = rng.uniform(10, 110, size=(17, 2))
    target[0, 0, :2], target[0, 1, :2] = (10, 10), (110, 110)  # bbox exactly 100 x 100
    target[0, :, 2] = 1.0
    np.testing.assert_allclose(M.oks(target[..., :2], target), 1.0)
    # Move left_hip (index 11, sigma 0.107, k = 0.214) by d with d^2 = 2 * area * k^2, so that its
    # term is exp(-1): OKS = (16 + e^-1) / 17.
    d = np.sqrt(2 * 100 * 100 * 0.214 ** 2)
    pred = target[..., :2].copy()
    pred[0, 11, 0] += d
    np.testing.assert_allclose(M.oks(pred, target), (16 + np.exp(-1)) / 17, rtol=1e-5)
    # The same keypoint missed by the detector (confidence 0) is not scored.
    target[0, 11, 2] = 0.0
    np.testing.assert_allclose(M.oks(pred, target), 1.0, rtol=1e-6)
    # A frame without visible keypoints is left out of the mean.
    two = np.concatenate([target, np.zeros_like(target)])
    per, has = M.oks_per_frame(np.concatenate([pred, pred]), two)
    assert has.tolist() == [True, False]
    np.testing.assert_allclose(M.oks(np.concatenate([pred, pred]), two), 1.0, rtol=1e-6)


def test_mask_share_hand_value():
    K = np.array([[10.0, 0, 4.5], [0, 10.0, 4.5], [0, 0, 1]])
    # Points at depth 1 projecting to columns 0.5, 2.5, 6.5, 8.5 of row 4.5 (pixel centres at
    # integers: columns 0/1, 2/3, 6/7, 8/9 by rounding), plus one point behind the camera.
    pts = np.array([[[-0.4, 0, 1.0], [-0.2, 0, 1.0], [0.2, 0, 1.0], [0.41, 0, 1.0],
                     [0.0, 0, -1.0]]])
    masks = np.zeros((1, 10, 10), bool)
    masks[0, :, :5] = True  # left half
    share = M.mask_share_per_frame(pts, masks, K, np.eye(3), np.zeros(3))
    np.testing.assert_allclose(share, [2 / 5])
    np.testing.assert_allclose(M.mask_pose_similarity(pts, ~masks, K, np.eye(3), np.zeros(3)),
                               2 / 5)  # the two right-half points; the one behind never counts


# --- camera-frame pose errors ----------------------------------------------------------------


def test_mpjpe_pa_pve_accel_hand_values():
    rng = np.random.default_rng(2)
    g = rng.normal(size=(5, 24, 3)).astype(np.float32)
    shift = np.array([0.003, 0.004, 0.0], np.float32)  # 5 mm
    np.testing.assert_allclose(M.mpjpe(g + shift, g, root=None), 5.0, rtol=1e-4)
    np.testing.assert_allclose(M.mpjpe(g + shift, g), 0.0, atol=1e-3)  # root-relative
    # A similarity of the target: PA-MPJPE 0; root-relative MPJPE of 2x scale = mean |g - g_root|.
    rot = np.asarray(R.quat_to_matrix(R.axis_angle_to_quat(np.array([0.3, -0.2, 0.5]))))
    pred = 2.0 * g @ rot.T + np.array([1.0, 2.0, 3.0])
    assert float(M.pa_mpjpe(pred, g)) < 1e-2
    scaled = 2.0 * g
    expect = 1000 * np.mean(np.linalg.norm(g - g[:, :1], axis=-1))
    np.testing.assert_allclose(M.mpjpe(scaled, g), expect, rtol=1e-4)
    # PVE with roots subtracted.
    np.testing.assert_allclose(M.pve(g + shift, g, pred_root=np.tile(shift, (5, 1)),
                                     target_root=np.zeros((5, 3))), 0.0, atol=1e-3)
    # Acceleration: pred = g + a t^2 x_hat has second difference 2a every frame -> 2a in mm.
    t = np.arange(5, dtype=np.float32)[:, None, None]
    a = 0.001
    acc = M.accel_error(g + a * t ** 2 * np.array([1.0, 0, 0]), g, root=None)
    np.testing.assert_allclose(acc, 2.0, rtol=1e-3)
    # A 10 mm spike at frame 4 touches only the second difference centred at 3, which the mask
    # (frame 4 invalid) removes; unmasked it adds 10 mm to one of the three interior frames.
    spiked = g.copy()
    spiked[4] += np.array([0.01, 0, 0])
    np.testing.assert_allclose(M.accel_error(spiked, g, root=None), 10 / 3, rtol=1e-3)
    np.testing.assert_allclose(M.accel_error(spiked, g, mask=np.array([1, 1, 1, 1, 0]),
                                             root=None), 0.0, atol=1e-4)


# --- world frame -----------------------------------------------------------------------------


def test_world_mpjpe_segments_and_first_two_frame_alignment():
    rng = np.random.default_rng(3)
    T, Jn = 200, 6
    g = rng.normal(size=(T, Jn, 3)).astype(np.float32)
    # A different constant offset per 100-frame segment: both alignments remove it exactly.
    seg_off = np.where(np.arange(T)[:, None, None] < 100, 0.5, -0.7).astype(np.float32)
    np.testing.assert_allclose(M.wa_mpjpe(g + seg_off, g), 0.0, atol=1e-2)
    np.testing.assert_allclose(M.w_mpjpe(g + seg_off, g), 0.0, atol=1e-2)
    # Exact in each segment's first two frames, off by 0.1 m afterwards: the first-two-frame fit is
    # the identity, so W-MPJPE = 0.1 m x 98/100 = 98 mm; WA fits everything and does better.
    late = np.where((np.arange(T) % 100 >= 2)[:, None, None], np.array([0.1, 0, 0]), 0.0)
    w = float(M.w_mpjpe(g + late.astype(np.float32), g))
    assert w == pytest.approx(98.0, rel=1e-3)
    assert float(M.wa_mpjpe(g + late.astype(np.float32), g)) < w


def test_rte_hand_value():
    g = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], np.float32)
    rot = np.asarray(R.quat_to_matrix(R.axis_angle_to_quat(np.array([0.0, 0.0, 1.0]))))
    assert float(M.rte(g @ rot.T + 5.0, g)) < 1e-3  # rigid motion of the track: no error
    # Twice as fast: the rigid fit can only shift, by the mean difference -0.1 m, leaving errors
    # 0.1, 0, 0.1 (mean 0.0667) over a 0.2 m path: 33.3 %.
    np.testing.assert_allclose(M.rte(2 * g, g), 100 * (0.2 / 3) / 0.2, rtol=1e-3)
    assert np.isnan(float(M.rte(g, np.zeros_like(g))))  # a still target has no path length


# --- imitation and host ----------------------------------------------------------------------


def test_imitation_metrics_and_to_host():
    rng = np.random.default_rng(4)
    ref = rng.normal(size=(6, 24, 3)).astype(np.float32)
    ok = M.to_host(M.imitation_metrics(ref + np.array([0.3, 0, 0], np.float32), ref))
    assert ok["success"] == 1.0 and ok["fail_frame"] == 6.0
    assert ok["mpjpe_g"] == pytest.approx(300.0, rel=1e-4) and ok["mpjpe"] < 1e-3
    assert ok["pa_mpjpe"] < 1e-2
    bad_sim = ref.copy()
    bad_sim[4] += np.array([0.0, 0.6, 0.0])  # mean joint error 0.6 m > 0.5 at frame 4
    bad = M.to_host(M.imitation_metrics(bad_sim, ref))
    assert bad["success"] == 0.0 and bad["fail_frame"] == 4.0
    masked = M.to_host(M.imitation_metrics(bad_sim, ref, mask=np.arange(6) != 4))
    assert masked["success"] == 1.0
    assert all(type(v) is float for v in ok.values())
    # Tracked share of the simulated frames 1..5: frames 1-3 before the failure at 4 -> 3/5;
    # failing at the last frame is not the whole clip; no failure is.
    from mjxrestore.metrics.imitation import tracked_share

    assert tracked_share(int(bad["fail_frame"]), 6) == pytest.approx(3 / 5)
    assert tracked_share(5, 6) == pytest.approx(4 / 5) and tracked_share(1, 6) == 0.0
    assert tracked_share(int(ok["fail_frame"]), 6) == 1.0 and tracked_share(64, 6) == 1.0
    batched = M.to_host(jax.vmap(M.imitation_metrics)(jnp.stack([ref, bad_sim]),
                                                      jnp.stack([ref, ref])))
    assert batched["success"] == [1.0, 0.0]
    with pytest.raises(ValueError, match="'name'"):
        M.to_host({"name": np.array("x")})
