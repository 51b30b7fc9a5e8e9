"""The diffusion in-betweener: schedule and loss by hand, canonical features, mask crops matching
video crops, a tiny training run whose loss falls, sampling that keeps known frames exactly, the
regenerated clip valid and continuous, model files, configs."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.config import ConfigError, load_config
from mjxrestore.correction import diffusion as D
from mjxrestore.correction import features as F
from mjxrestore.correction import train as TR
from mjxrestore.correction.config import CorrectConfig, InbetweenConfig
from mjxrestore.correction.inbetween import (InbetweenModel, blend_weights, regenerate,
                                             regenerate_many, sample_windows)
from mjxrestore.correction.masks import crop_masks, render_crops
from mjxrestore.degrade import video
from mjxrestore.correction.keypoints2d import MIN_VISIBLE, keypoint_features
from mjxrestore.metrics import camera, keypoints
from mjxrestore.motion import rotations as R
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.kinematics import forward_kinematics

TINY = InbetweenConfig(window=16, base_channels=16, channel_mults=(1, 2), res_blocks=1, groups=4,
                       time_dim=16, mask_size=16, patch=8, vit_dim=16, vit_depth=1, vit_heads=2,
                       mask_dim=16, kp_hidden=16, kp_dim=16, num_timesteps=50, ddim_steps=5,
                       batch_size=8, steps=60, learning_rate=3e-3, warmup_steps=5, ema_decay=0.0,
                       segment_min=2, segment_max=8, log_every=20, w_fk=0.0)
# w_fk = 0: the tests below concern the diffusion objective; the joint-position term has its own.
NO_KP = (jnp.zeros((1, TINY.window, 51)), jnp.zeros((1, TINY.window), bool))  # no keypoints


@pytest.fixture(scope="module")
def clips(motions_dir):
    return [load_deepmimic(motions_dir / "deepmimic" / f"humanoid3d_{n}.txt")
            for n in ("walk", "run")]


@pytest.fixture(scope="module")
def trained(clips):
    """The tiny model before and after 60 steps, with the loss of one fixed batch for both."""
    data = TR.make_train_data(clips, TINY.fps, TINY.window)
    model, history = TR.train(TINY, clips, jax.random.key(0))
    init = TR.init_params(TINY, jax.random.split(jax.random.key(0), 3)[1])
    mean, std = jnp.asarray(model.mean), jnp.asarray(model.std)
    key = jax.random.key(123)
    before = TR.eval_loss(TINY, init, data, mean, std, key)
    after = TR.eval_loss(TINY, model.params, data, mean, std, key)
    return model, history, before, after


def test_schedules_by_hand():
    lin = D.make_schedule("linear", 1000)
    np.testing.assert_allclose(np.asarray(lin.betas)[[0, -1]], [1e-4, 0.02], rtol=1e-6)
    np.testing.assert_allclose(lin.abar[1], (1 - 1e-4) * (1 - lin.betas[1]), rtol=1e-6)
    cos = D.make_schedule("cosine", 100)
    # abar_t = f(t) / f(0), f(t) = cos^2(((t + 1) / N + s) / (1 + s) pi / 2), s = 0.008.
    f = lambda t: np.cos(((t / 100) + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    np.testing.assert_allclose(cos.abar[49], f(50) / f(0), rtol=1e-4)
    assert np.all(np.diff(np.asarray(cos.abar)) < 0) and cos.abar[-1] < 1e-3
    # The posterior at t = 0 is x0 itself: mean coefficient 1 on x0, 0 on x_t, no variance.
    np.testing.assert_allclose([cos.post_c0[0], cos.post_ct[0], cos.post_var[0]], [1, 0, 0],
                               atol=1e-6)
    x0, eps, t = jnp.ones((1, 2, 3)), 2 * jnp.ones((1, 2, 3)), jnp.array([10])
    xt = D.q_sample(cos, x0, t, eps)
    np.testing.assert_allclose(xt, cos.sqrt_abar[10] + 2 * cos.sqrt_1m_abar[10], rtol=1e-6)
    np.testing.assert_allclose(D.eps_from_x0(cos, x0, xt, t), eps, rtol=1e-4)
    np.testing.assert_allclose(D.x0_from_output(cos, eps, xt, t, "eps"), x0, rtol=1e-4)


def test_loss_terms_by_hand():
    dim = F.feature_dim(False)
    out = jnp.zeros((1, 4, dim))
    target = jnp.zeros((1, 4, dim)).at[0, 0, F.ROOT].set(3.0).at[0, 2, F.ROT].set(1.0)
    valid = jnp.array([[True, True, True, False]])
    generate = jnp.array([[False, False, True, False]])
    w = dict(w_root=1.0, w_rot=2.0, w_pos=1.0, w_target=1.0)
    total, terms = D.diffusion_loss(out, target, valid, generate, w, False)
    # Frame weights 1, 1, 2 (target), 0 (padding): sum 4.
    # root: frame 0 has 3 of 9 root channels at error 9 -> mean 3; weighted 3 * 1 / 4 = 0.75.
    # rot: frame 2 has every channel at error 1 -> mean 1; weighted 1 * 2 / 4 = 0.5.
    np.testing.assert_allclose([terms["root"], terms["rot"]], [0.75, 0.5], rtol=1e-6)
    np.testing.assert_allclose(total, 0.75 + 2.0 * 0.5, rtol=1e-6)
    np.testing.assert_allclose(terms["total"], total)


def test_features_round_trip_and_canonical_invariance(clips):
    clip = clips[0]
    root, local = jnp.asarray(clip.root_pos[:16]), jnp.asarray(clip.local_rot[:16])
    frame = F.canonical_frame(root, local[:, 0], 3)
    x = F.encode(root, local, frame, use_joint_pos=True)
    assert x.shape == (16, F.feature_dim(True))
    np.testing.assert_allclose(x[3, :2], 0.0, atol=1e-6)  # the reference sits at the origin
    r2, q2 = F.decode(x, frame)
    np.testing.assert_allclose(r2, root, atol=1e-5)
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(q2) * np.asarray(local), -1)), 1.0,
                               atol=1e-5)
    # Moving and turning the whole motion about z changes nothing in the canonical features.
    yaw = R.quat_from_axis(2, jnp.float32(1.1))
    root_w = R.quat_rotate(jnp.broadcast_to(yaw, (16, 4)), root) + jnp.array([3.0, -2.0, 0.0])
    local_w = local.at[:, 0].set(R.quat_mul(jnp.broadcast_to(yaw, (16, 4)), local[:, 0]))
    x_w = F.encode(root_w, local_w, F.canonical_frame(root_w, local_w[:, 0], 3), True)
    np.testing.assert_allclose(x_w, x, atol=1e-4)


def test_joint_position_loss_by_hand_and_from_features(clips):
    # The FK of canonical features is the joint-position block that encode computes with FK.
    clip = clips[0]
    root, local = jnp.asarray(clip.root_pos[:8]), jnp.asarray(clip.local_rot[:8])
    x = F.encode(root, local, F.canonical_frame(root, local[:, 0], 0), use_joint_pos=True)
    pos = F.canonical_joint_positions(x[None])
    assert pos.shape == (1, 8, 24, 3)
    np.testing.assert_allclose(pos[0].reshape(8, -1), x[:, F.POS], atol=1e-5)
    # By hand: frame 1 (a target, weight 2) has every joint 0.1 m off along x -> 0.01 m^2;
    # frame 0 (weight 1) exact, frame 2 padding (weight 0, error ignored): 0.01 * 2 / 3.
    p = jnp.zeros((1, 3, 24, 3))
    p_hat = p.at[0, 1, :, 0].set(0.1).at[0, 2].set(5.0)
    valid, gen = jnp.array([[True, True, False]]), jnp.array([[False, True, False]])
    np.testing.assert_allclose(D.joint_position_mse(p_hat, p, valid, gen, 1.0), 0.02 / 3,
                               rtol=1e-5)
    # In the training loss the term is on only when weighted, and adds w_fk times itself.
    data = TR.make_train_data(clips, TINY.fps, TINY.window)
    init = TR.init_params(TINY, jax.random.key(1))
    mean, std = TR.feature_stats(data, TINY, jax.random.key(2), num_windows=16)
    key = jax.random.key(3)
    off = TR.eval_loss(TINY, init, data, mean, std, key)
    with_fk = TINY.replace(w_fk=10.0)
    # The terms and the fk term's gradient in one program (each loss program takes a while to
    # compile here), evaluated again after the step below.
    fk_and_grad = jax.jit(jax.value_and_grad(
        lambda p: (lambda t: (t["fk"], t))(TR.eval_loss(with_fk, p, data, mean, std, key)),
        has_aux=True))
    (_, on), grad = fk_and_grad(init)
    assert "fk" not in off and float(on["fk"]) > 0
    np.testing.assert_allclose(on["total"], off["total"] + 10.0 * on["fk"], rtol=1e-5)
    # Its gradient reaches the network: a small step against it lowers the term.
    norm = float(jnp.sqrt(sum(jnp.sum(g ** 2) for g in jax.tree.leaves(grad))))
    assert np.isfinite(norm) and norm > 0
    stepped = jax.tree.map(lambda p, g: p - 0.01 / norm * g, init, grad)
    assert float(fk_and_grad(stepped)[0][0]) < float(on["fk"])


def test_rendered_crops_match_cropped_video_masks(clips):
    clip = clips[1]
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos[:6]), jnp.asarray(clip.local_rot[:6]))
    Rc, t = camera.look_at(jnp.tile(jnp.array([[3.0, 1.0, 1.3]]), (6, 1)), pos[:, 0])
    K = camera.intrinsics(160, 120, 55.0)
    full = np.asarray(video.render_masks(pos, rot, dict(K=K, R=Rc, t=t), 120, 160))
    video_crops, has = crop_masks(full, 32, 0.15)
    rendered = np.asarray(render_crops(pos, rot, K, Rc, t, 32, 0.15))
    assert has.all()
    inter = (video_crops * rendered).sum((1, 2))
    union = np.maximum(video_crops, rendered).sum((1, 2))
    assert np.all(inter / union > 0.8), inter / union
    assert np.all(rendered.mean((1, 2)) > 0.1)  # the body fills a good part of its square


def test_keypoint_features_keep_the_2d_pose_and_drop_place_and_size(clips):
    """The keypoint condition: the same pose anywhere in the image at any size gives the same
    features (numpy and jax alike); another pose does not; invisible keypoints are zeros and do
    not widen the box; a frame with too few visible keypoints has no feature."""
    clip = clips[0]
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    T = clip.num_frames
    Rc, t = camera.look_at(jnp.tile(jnp.array([[3.0, 1.0, 1.3]]), (T, 1)), pos[:, 0])
    uv, _ = keypoints.project_coco(pos, rot, camera.intrinsics(640, 480, 55.0), Rc, t)
    kp = np.concatenate([np.asarray(uv), np.full((T, 17, 1), 0.9)], -1).astype(np.float32)
    f, valid = keypoint_features(kp, 0.3, xp=np)
    assert f.shape == (T, 51) and valid.all()
    moved = kp.copy()
    moved[..., :2] = 1.7 * kp[..., :2] + np.float32([37.0, -12.0])
    np.testing.assert_allclose(keypoint_features(moved, 0.3, xp=np)[0], f, atol=1e-5)
    fj, vj = keypoint_features(jnp.asarray(kp), 0.3)
    np.testing.assert_allclose(np.asarray(fj), f, atol=1e-6)
    assert np.asarray(vj).all()
    # Offsets lie in [-1/2, 1/2] with the box's longer side exactly spanned; half a walk cycle
    # later (left and right legs exchanged) the features differ.
    off = f[:, :34].reshape(T, 17, 2)
    assert np.allclose(np.abs(off).max(axis=(1, 2)), 0.5, atol=1e-5)
    assert np.abs(f[0] - f[T // 2]).max() > 0.05
    # Hidden keypoints: zeros, visibility 0, the box from the others (ankles hidden: smaller box).
    hidden = kp.copy()
    hidden[:, 15:, 2] = 0.1
    fh, vh = keypoint_features(hidden, 0.3, xp=np)
    assert vh.all() and np.all(fh[:, 30:34] == 0) and np.all(fh[:, 34 + 15:] == 0)
    assert np.all(fh[:, 34:34 + 15] == 1)
    vis = hidden[0, :15, :2]
    side = (vis.max(0) - vis.min(0)).max()
    centre = 0.5 * (vis.max(0) + vis.min(0))
    np.testing.assert_allclose(fh[0, :2], (vis[0] - centre) / side, atol=1e-5)
    few = kp.copy()
    few[:, MIN_VISIBLE - 1:, 2] = 0.0
    ff, vf = keypoint_features(few, 0.3, xp=np)
    assert not vf.any() and np.all(ff == 0)


def test_keypoint_condition_reaches_the_samples_only_when_valid(trained, clips):
    """With the keypoint condition on, other keypoints give other samples; marked invalid, the
    keypoints given do not matter (the learned null feature is used)."""
    model, *_ = trained
    clip = clips[0]
    W = TINY.window
    root, local = jnp.asarray(clip.root_pos[None, :W]), jnp.asarray(clip.local_rot[None, :W])
    known = jnp.ones((1, W), bool).at[0, 5:11].set(False)
    base = (jnp.asarray(model.mean), jnp.asarray(model.std), root, local, known,
            jnp.zeros((1, W, TINY.mask_size, TINY.mask_size)), jnp.zeros((1, W), bool),
            jnp.tile(jnp.array([1.0, 0.0, 0.0]), (1, W, 1)))
    kp_a = jax.random.uniform(jax.random.key(1), (1, W, 51), minval=-0.5, maxval=0.5)
    kp_b = jax.random.uniform(jax.random.key(2), (1, W, 51), minval=-0.5, maxval=0.5)
    on, off = jnp.ones((1, W), bool), jnp.zeros((1, W), bool)
    key = jax.random.key(7)
    run = lambda kp, v: np.asarray(sample_windows(TINY, model.params, *base, kp, v, key)[0])  # noqa: E731
    a, b = run(kp_a, on), run(kp_b, on)
    assert np.abs(a - b)[0, 5:11].max() > 1e-4
    np.testing.assert_array_equal(run(kp_a, off), run(kp_b, off))


@pytest.mark.parametrize("video_channels", [False, True])
def test_video_channels_reach_the_unet_input_beside_film(video_channels):
    """With `video_channels` the keypoint feature also enters the UNet as input channels: with
    both FiLM projections zeroed, other keypoints still change the output, and invalid keypoints
    (the null feature) still do not; without the option nothing but FiLM carries them."""
    from flax.traverse_util import flatten_dict, unflatten_dict

    from mjxrestore.correction.model import Denoiser

    cfg = TINY.replace(video_channels=video_channels)
    net, W, D_ = Denoiser(cfg), cfg.window, F.feature_dim(cfg.use_joint_pos)
    masks, view = jnp.zeros((1, W, cfg.mask_size, cfg.mask_size)), jnp.ones((1, W, 3)) / 3**0.5
    x, c, known, t = jnp.ones((1, W, D_)), jnp.zeros((1, W)), jnp.zeros((1, W, D_)), jnp.array([3])
    kp_a = jax.random.uniform(jax.random.key(1), (1, W, 51), minval=-0.5, maxval=0.5)
    kp_b = jax.random.uniform(jax.random.key(2), (1, W, 51), minval=-0.5, maxval=0.5)
    on, off = jnp.ones((1, W), bool), jnp.zeros((1, W), bool)
    params = net.init(jax.random.key(0), x, c, known, t, masks, view, off, kp_a, on)
    flat = flatten_dict(params)
    for k, v in flat.items():  # the head starts at zero (output 0 for any input): perturb it
        if "head" in k or "mask_proj" in k or "kp_proj" in k:
            flat[k] = (jax.random.normal(jax.random.key(len(k)), v.shape) * 0.1
                       if "head" in k else jnp.zeros_like(v))
    params = unflatten_dict(flat)
    run = lambda kp, v: np.asarray(net.apply(params, x, c, known, t, masks, view, off, kp, v))  # noqa: E731
    cond = net.apply(params, masks, view, off, kp_a, on, method=Denoiser.encode)
    assert cond.shape[-1] == cfg.time_dim + (cfg.mask_dim + cfg.kp_dim) * video_channels
    gap = np.abs(run(kp_a, on) - run(kp_b, on)).max()
    assert (gap > 1e-4) if video_channels else (gap == 0.0)
    np.testing.assert_array_equal(run(kp_a, off), run(kp_b, off))


def test_fill_pose_matches_the_detections_where_the_fill_is_the_motion(clips):
    """`keypoint_input` with `kp_fill`: where every frame is known the slerp fill is the motion
    itself, so its orthographic 2D pose along the camera's axis is close to the box-normalised
    perspective detections of a camera 4 m away (and exactly 0 at invisible keypoints); inside a
    gap the fill's pose departs from the detections."""
    from mjxrestore.correction.inbetween import keypoint_input
    from mjxrestore.correction.masks import view_directions

    clip = clips[1]
    W = 24
    root, local = jnp.asarray(clip.root_pos[:W]), jnp.asarray(clip.local_rot[:W])
    pos, rot = forward_kinematics(root, local)
    eye = root + jnp.array([4.0, 1.0, 0.3])
    Rc, t = camera.look_at(eye, root)
    K = camera.intrinsics(640, 480, 50.0)
    uv, _ = keypoints.project_coco(pos, rot, K, Rc, t)
    det = jnp.concatenate([uv, jnp.ones(uv.shape[:-1] + (1,))], -1).at[:, 3, 2].set(0.0)
    kp, valid = keypoint_features(det)
    assert bool(valid.all())
    cfg = TINY.replace(kp_fill=True)
    view = view_directions(Rc)
    full = keypoint_input(cfg, kp, root, local, jnp.ones(W, bool), view)
    assert full.shape == (W, 51 + 34)
    np.testing.assert_array_equal(np.asarray(keypoint_input(TINY, kp, root, local,
                                                            jnp.ones(W, bool), view)), kp)
    obs, fill = np.asarray(full[:, :34]), np.asarray(full[:, 51:])
    assert np.abs(fill - obs).max() < 0.03  # 3.5 m against 4 m, box-normalised
    assert np.all(fill.reshape(W, 17, 2)[:, 3] == 0.0)
    known = jnp.ones(W, bool).at[6:18].set(False)
    gap = np.asarray(keypoint_input(cfg, kp, root, local, known, view)[:, 51:])
    np.testing.assert_allclose(gap[:6], fill[:6], atol=1e-6)
    assert np.abs(gap[6:18] - obs[6:18]).max() > 3 * np.abs(fill - obs).max()


def test_ema_decay_warms_up_to_its_cap():
    steps = jnp.array([0, 1, 10, 1000, 100000])
    np.testing.assert_allclose(TR.ema_decay_at(steps, 0.999),
                               [0.1, 2 / 11, 11 / 20, 1001 / 1010, 0.999], rtol=1e-6)
    np.testing.assert_allclose(TR.ema_decay_at(steps, 0.0), 0.0)
    # After 2,000 steps the initial weights keep a negligible share (a fixed 0.999: 13.5 %).
    share = np.prod(np.asarray(TR.ema_decay_at(jnp.arange(2000), 0.999), np.float64))
    assert share < 1e-3 < 0.999 ** 2000 / 100


def test_tiny_training_run_lowers_the_loss(trained):
    model, history, before, after = trained
    assert history[-1][0] == TINY.steps
    assert all(np.isfinite(h["total"]) for _, h in history)
    assert float(after["total"]) < 0.7 * float(before["total"]), (before, after)


def test_samplers_keep_known_frames_exactly():
    sched = D.make_schedule("cosine", 50)
    known = jax.random.normal(jax.random.key(1), (2, 8, 5))
    c = jnp.zeros((2, 8), bool).at[:, :3].set(True).at[:, 6:].set(True)
    shrink = lambda x, t: 0.5 * x  # noqa: E731 - any x0 estimate will do
    for sampler in ("ddim", "ddpm"):
        x = D.sample(shrink, sched, known, c, jax.random.key(2), sampler, 5)
        assert np.all(np.isfinite(x))
        keep = np.asarray(c)
        np.testing.assert_array_equal(np.asarray(x)[keep], np.asarray(known)[keep])
        assert not np.allclose(x[:, 3:6], known[:, 3:6])


def test_model_sampling_and_regenerated_clip(trained, clips):
    model, *_ = trained
    clip = clips[0]
    W = TINY.window
    root, local = jnp.asarray(clip.root_pos[None, :W]), jnp.asarray(clip.local_rot[None, :W])
    known = jnp.ones((1, W), bool).at[0, 5:10].set(False)
    crops = jnp.zeros((1, W, TINY.mask_size, TINY.mask_size))
    view = jnp.tile(jnp.array([1.0, 0.0, 0.0]), (1, W, 1))
    r2, q2 = sample_windows(TINY, model.params, jnp.asarray(model.mean), jnp.asarray(model.std),
                            root, local, known, crops, jnp.zeros((1, W), bool), view,
                            *NO_KP, jax.random.key(0))
    k = np.asarray(known[0])
    np.testing.assert_array_equal(np.asarray(r2[0])[k], np.asarray(root[0])[k])
    np.testing.assert_array_equal(np.asarray(q2[0])[k], np.asarray(local[0])[k])
    assert np.all(np.isfinite(np.asarray(q2)))
    # The whole clip: a middle segment and one at the end; everything outside the widened
    # segments is untouched, the result is a valid clip, and the border frames blend.
    segs = [(12, 16), (clip.num_frames - 3, clip.num_frames)]
    cfg = CorrectConfig(blend_frames=2)
    out = regenerate(clip, segs, model, config=cfg)
    assert out.num_frames == clip.num_frames
    q = np.asarray(out.local_rot)
    assert np.all(np.isfinite(q)) and np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    touched = np.zeros(clip.num_frames, bool)
    touched[10:18] = True
    touched[clip.num_frames - 5:] = True
    np.testing.assert_array_equal(q[~touched], np.asarray(clip.local_rot)[~touched])
    assert not np.allclose(q[12:16], clip.local_rot[12:16], atol=1e-3)
    np.testing.assert_allclose(blend_weights(12, 16, 10, 18), [1 / 3, 2 / 3, 1, 1, 1, 1, 2 / 3,
                                                               1 / 3])


def test_regenerate_many_gives_each_clip_what_regenerate_gives_it(trained, clips):
    """Batched over clips (the k-th pieces of all clips in one sampler call, batch padded to a
    power of two), every clip gets the result it gets alone, whatever sits beside it; a
    window's sample depends on its own key only."""
    model, *_ = trained
    walk, run = clips
    # run: two segments, the second longer than a piece, so the clips have different numbers of
    # pieces (later rounds batch fewer clips).
    segs = [[(12, 16), (25, 28)], [(3, 5), (8, 20)], [(20, 24)]]
    group = [walk, run, walk.slice(0, 30)]
    key = jax.random.key(7)
    many = regenerate_many(group, segs, model, config=CorrectConfig(), rng=key)
    for clip, seg, out in zip(group, segs, many):
        alone = regenerate(clip, seg, model, config=CorrectConfig(), rng=key)
        np.testing.assert_allclose(np.asarray(out.local_rot), np.asarray(alone.local_rot),
                                   atol=2e-5)
        np.testing.assert_allclose(np.asarray(out.root_pos), np.asarray(alone.root_pos),
                                   atol=2e-5)
        assert not np.allclose(out.local_rot[seg[0][0]:seg[0][1]],
                               clip.local_rot[seg[0][0]:seg[0][1]], atol=1e-3)
    W = TINY.window
    windows = [(jnp.asarray(c.root_pos[:W]), jnp.asarray(c.local_rot[:W])) for c in clips]
    known = jnp.ones((2, W), bool).at[:, 4:11].set(False)
    stats = (jnp.asarray(model.mean), jnp.asarray(model.std))
    batch = (jnp.stack([w[0] for w in windows]), jnp.stack([w[1] for w in windows]), known,
             jnp.zeros((2, W, TINY.mask_size, TINY.mask_size)), jnp.zeros((2, W), bool),
             jnp.tile(jnp.array([1.0, 0.0, 0.0]), (2, W, 1)), jnp.zeros((2, W, 51)),
             jnp.zeros((2, W), bool))
    keys = jnp.stack([jax.random.key(1), jax.random.key(2)])
    first = tuple(a[:1] for a in batch)
    r2, _ = sample_windows(TINY, model.params, *stats, *batch, keys)
    r1, _ = sample_windows(TINY, model.params, *stats, *first, keys[:1])
    r1b, _ = sample_windows(TINY, model.params, *stats, *first, jax.random.key(1))
    np.testing.assert_allclose(np.asarray(r2[0]), np.asarray(r1[0]), atol=2e-5)
    np.testing.assert_array_equal(np.asarray(r1), np.asarray(r1b))  # [1] keys = one key
    r_other, _ = sample_windows(TINY, model.params, *stats, *first, jax.random.key(3))
    assert not np.allclose(np.asarray(r_other[0]), np.asarray(r1[0]), atol=1e-4)
    with pytest.raises(ValueError, match="regenerate_many: field 'segments': expected one entry"):
        regenerate_many(group, segs[:2], model)
    with pytest.raises(ValueError, match="field 'segments': .*30, 44.*within"):
        regenerate(walk, [(30, 44)], model)


def test_interpolation_fill_is_the_slerp_baseline(clips):
    """Inside a window: linear root and slerp between the neighbours of a middle gap, the one
    known side held at the window ends, known frames untouched (`interpolate_segments` is this
    fill over a whole clip)."""
    from mjxrestore.correction.inbetween import interpolate_segments
    from mjxrestore.motion.processing import np_slerp

    clip = clips[1].slice(0, 24)
    root0 = np.asarray(clip.root_pos, np.float32)
    rot0 = np.asarray(clip.local_rot, np.float32)
    known = np.ones(24, bool)
    known[[0, 1]] = False      # a gap at the window start: held from frame 2
    known[8:15] = False        # a middle gap: slerp between frames 7 and 15
    known[21:] = False         # a gap at the end: held from frame 20
    root, rot = F.interpolation_fill(root0, rot0, jnp.asarray(known))
    root, rot = np.asarray(root), np.asarray(rot)
    a = (np.arange(8, 15) - 7) / 8.0
    np.testing.assert_allclose(root[8:15], root0[7] + a[:, None] * (root0[15] - root0[7]),
                               atol=1e-5)
    expect = np_slerp(np.broadcast_to(rot0[7], (7, 24, 4)), np.broadcast_to(rot0[15], (7, 24, 4)),
                      np.broadcast_to(a[:, None], (7, 24)))
    np.testing.assert_allclose(np.abs(np.sum(rot[8:15] * expect, -1)), 1.0, atol=1e-5)
    np.testing.assert_array_equal(rot[:2], np.repeat(rot0[2:3], 2, 0))
    np.testing.assert_array_equal(root[21:], np.repeat(root0[20:21], 3, 0))
    np.testing.assert_array_equal(rot[known], rot0[known])
    assert not np.allclose(root[8:15], root0[8:15], atol=1e-4)  # the gap really changed
    ref = interpolate_segments(clip, [(0, 2), (8, 15), (21, 24)])
    # The whole-clip baseline is the same fill, computed on the host (numpy: nothing to compile
    # per clip length); numpy and jax agree to float rounding.
    host_root, host_rot = F.interpolation_fill(root0, rot0, known, xp=np)
    np.testing.assert_array_equal(ref.local_rot, host_rot)
    np.testing.assert_array_equal(ref.root_pos, host_root)
    np.testing.assert_allclose(host_rot, rot, atol=1e-6)
    np.testing.assert_allclose(host_root, root, atol=1e-6)


def test_residual_model_that_predicts_zero_samples_the_slerp_fill(trained, clips):
    """With `residual`, x0 = 0 everywhere (here: every parameter zero, so the denoiser's output
    is 0) decodes to the slerp fill of the known frames, whatever the sampler's noise."""
    model, *_ = trained
    assert TINY.residual
    zero = jax.tree_util.tree_map(jnp.zeros_like, model.params)
    W = TINY.window
    clip = clips[0]
    root, local = jnp.asarray(clip.root_pos[None, :W]), jnp.asarray(clip.local_rot[None, :W])
    known = jnp.ones((1, W), bool).at[0, 4:11].set(False)
    crops = jnp.zeros((1, W, TINY.mask_size, TINY.mask_size))
    view = jnp.tile(jnp.array([1.0, 0.0, 0.0]), (1, W, 1))
    r2, q2 = sample_windows(TINY, zero, jnp.asarray(model.mean), jnp.asarray(model.std), root,
                            local, known, crops, jnp.zeros((1, W), bool), view, *NO_KP,
                            jax.random.key(3))
    fr, fq = F.interpolation_fill(root[0], local[0], known[0])
    np.testing.assert_allclose(r2[0], fr, atol=1e-4)
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(q2[0]) * np.asarray(fq), -1)), 1.0,
                               atol=1e-4)


def test_residual_model_that_predicts_zero_regenerates_the_slerp_baseline(trained, clips):
    """`regenerate` with a residual model that generates no difference is exactly
    `interpolate_segments` (segments are not widened; the other segment is not context)."""
    from mjxrestore.correction.inbetween import interpolate_segments

    model, *_ = trained
    zero = dataclasses.replace(model, params=jax.tree_util.tree_map(jnp.zeros_like,
                                                                    model.params))
    clip = clips[1]
    segs = [(5, 9), (11, 14), (clip.num_frames - 3, clip.num_frames)]
    for end_mode in ("generate", "hold"):
        out = regenerate(clip, segs, zero, config=CorrectConfig(end_mode=end_mode))
        ref = interpolate_segments(clip, segs)
        np.testing.assert_allclose(out.root_pos, ref.root_pos, atol=1e-4)
        np.testing.assert_allclose(np.abs(np.sum(np.asarray(out.local_rot)
                                                 * np.asarray(ref.local_rot), -1)), 1.0, atol=1e-4)


def test_averaged_samples_keep_known_frames_and_lie_between_single_samples(trained, clips):
    """num_samples=K draws K samples of each window in one batch and averages them: known frames
    stay exact, and the average is closer to the mean of single draws than a single draw is."""
    model, *_ = trained
    W = TINY.window
    clip = clips[0]
    root, local = jnp.asarray(clip.root_pos[None, :W]), jnp.asarray(clip.local_rot[None, :W])
    known = jnp.ones((1, W), bool).at[0, 4:11].set(False)
    args = (jnp.asarray(model.mean), jnp.asarray(model.std), root, local, known,
            jnp.zeros((1, W, TINY.mask_size, TINY.mask_size)), jnp.zeros((1, W), bool),
            jnp.tile(jnp.array([1.0, 0.0, 0.0]), (1, W, 1)), *NO_KP)
    singles = np.stack([np.asarray(sample_windows(TINY, model.params, *args,
                                                  jax.random.key(s))[0][0]) for s in range(8)])
    avg_cfg = dataclasses.replace(TINY, num_samples=8)
    r8, q8 = sample_windows(avg_cfg, model.params, *args, jax.random.key(100))
    k = np.asarray(known[0])
    np.testing.assert_array_equal(np.asarray(r8[0])[k], np.asarray(root[0])[k])
    np.testing.assert_array_equal(np.asarray(q8[0])[k], np.asarray(local[0])[k])
    centre = singles.mean(0)[~k]
    spread_one = np.abs(singles[:, ~k] - centre).mean()
    assert np.abs(np.asarray(r8[0])[~k] - centre).mean() < 0.75 * spread_one
    with pytest.raises(ConfigError, match="num_samples"):
        load_config(overrides=["inbetween.num_samples=0"], schema=TR.InbetweenRunConfig)


def test_model_save_load_round_trip(trained, tmp_path):
    model, *_ = trained
    path = model.save(tmp_path / "model")
    back = InbetweenModel.load(path)
    assert back.config == model.config
    np.testing.assert_array_equal(back.mean, model.mean)
    leaves = jax.tree_util.tree_leaves
    for a, b in zip(leaves(model.params), leaves(back.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(FileNotFoundError, match="not an in-betweener model folder"):
        InbetweenModel.load(tmp_path)
    # A model folder written before `residual` existed generated the motion itself.
    import json

    cfg_file = path / "inbetween_config.json"
    saved = json.loads(cfg_file.read_text())
    del saved["residual"]
    cfg_file.write_text(json.dumps(saved))
    assert InbetweenModel.load(path).config.residual is False


def test_configs_validate_and_yaml_loads():
    with pytest.raises(ValueError, match="field 'window'.*multiple of 4"):
        InbetweenConfig(window=30)
    with pytest.raises(ValueError, match="field 'sampler'"):
        InbetweenConfig(sampler="euler")
    with pytest.raises(ValueError, match="field 'end_mode'"):
        CorrectConfig(end_mode="extrapolate")
    with pytest.raises(ValueError, match="field 'speeds'"):
        InbetweenConfig(speeds=(1.0, 0.0))
    run = load_config("inbetween", overrides=["inbetween.ddim_steps=8", "correct.dilate=1"],
                      schema=TR.InbetweenRunConfig)
    assert run.inbetween.ddim_steps == 8 and run.correct.dilate == 1
    assert run.inbetween == InbetweenConfig(ddim_steps=8)  # the YAML writes out the defaults
    with pytest.raises(ConfigError, match="inbetween.wndow"):
        load_config("inbetween", overrides=["inbetween.wndow=8"], schema=TR.InbetweenRunConfig)


def test_training_clips_at_several_playback_speeds(clips):
    walk = clips[0]  # 39 frames at 30 fps
    same, fast, slow = TR.at_speeds([walk], 30.0, (1.0, 1.25, 0.8))
    assert same is walk and fast.name == "humanoid3d_walk_x1.25" and slow.num_frames > 39
    # 1.25x as fast: 38 / 1.25 s of motion at 30 fps; frame 4 of it is frame 5 of the clip.
    assert fast.fps == 30.0 and fast.num_frames == int(38 / 1.25) + 1
    np.testing.assert_allclose(np.asarray(fast.local_rot[4]), np.asarray(walk.local_rot[5]),
                               atol=1e-5)
    np.testing.assert_allclose(np.asarray(fast.root_pos[8]), np.asarray(walk.root_pos[10]),
                               atol=1e-5)
    # 0.8x: frame 5 of it is frame 4 of the clip.
    np.testing.assert_allclose(np.asarray(slow.local_rot[5]), np.asarray(walk.local_rot[4]),
                               atol=1e-5)


def tipped_pelvis(clip, start: int, stop: int, width: int, height: int):
    """(clip with its pelvis tipped over by 90 degrees on frames [start, stop), masks of the clean
    clip seen by a fixed camera, that Camera, the clean clip's COCO-17 keypoints [T, 17, 3]
    through it): a burst that the masks and keypoints contradict."""
    from mjxrestore.correction.inputs import Camera

    T = clip.num_frames
    pos, rot = forward_kinematics(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot))
    eye = jnp.tile(jnp.array([[4.0, 0.5, 1.2]]), (T, 1))
    Rc, t = camera.look_at(eye, jnp.tile(pos[T // 2, 0][None], (T, 1)))
    K = camera.intrinsics(width, height, 60.0)
    masks = np.asarray(video.render_masks(pos, rot, dict(K=K, R=Rc, t=t), height, width))
    tip = R.quat_from_axis(0, jnp.float32(np.pi / 2))
    local = np.array(clip.local_rot)
    n = stop - start
    local[start:stop, 0] = np.asarray(R.quat_mul(jnp.broadcast_to(tip, (n, 4)),
                                                 local[start:stop, 0]))
    cam = Camera(np.asarray(K), np.asarray(Rc), np.asarray(t), width, height)
    uv, _ = keypoints.project_coco(pos, rot, K, Rc, t)
    kp = np.concatenate([np.asarray(uv), np.ones((T, 17, 1))], -1)
    return clip.replace(local_rot=local), masks, cam, kp


def test_correct_end_to_end_with_masks_and_the_model(trained, clips):
    """A clip whose pelvis tips over for 6 frames, seen through masks and keypoints of the clean
    clip: `correct` flags those frames, regenerates them with the model (both conditions) and
    leaves the rest alone."""
    from mjxrestore.correction import correct_with_report

    model, *_ = trained
    assert model.config.use_masks and model.config.use_keypoints
    bad, masks, cam, kp = tipped_pelvis(clips[0], 15, 21, 64, 48)
    local = np.asarray(bad.local_rot)
    T = bad.num_frames
    cfg = CorrectConfig(align_window=0, blend_frames=2)
    out, report = correct_with_report(bad, masks=masks, keypoints=kp, camera=cam, model=model,
                                      config=cfg)
    flags = report.detection.flags
    assert report.method == "diffusion" and flags[15:21].all() and flags.sum() <= 6 + 2 * 2 + 2
    q = np.asarray(out.local_rot)
    assert out.num_frames == T and np.all(np.isfinite(q))
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    far = ~np.convolve(flags, np.ones(2 * cfg.blend_frames + 1), "same").astype(bool)
    np.testing.assert_array_equal(q[far], local[far])
    assert out.meta["corrected_segments"] == ",".join(f"{s}-{e}" for s, e in
                                                      report.detection.segments)


def test_a_stop_signal_checkpoints_saves_and_resumes(trained, clips, tmp_path):
    """Ctrl-C (or SIGTERM) during train-inbetween: the step finishes, a checkpoint and the model
    are written, the signal handlers are put back, and a second run resumes from that step.
    (TINY itself, so the step `trained` compiled is reused: the config is a static argument.)"""
    import os
    import signal

    assert TINY.checkpoint_every > TINY.steps and TINY.log_every > 2
    handler = signal.getsignal(signal.SIGINT)

    def interrupt_at_first_step(step, terms):
        if step == 1:
            os.kill(os.getpid(), signal.SIGINT)

    _, history = TR.train(TINY, clips, jax.random.key(0), str(tmp_path), interrupt_at_first_step)
    assert history[-1][0] == 2  # step 2 ran (the signal arrived during step 1's log)
    assert signal.getsignal(signal.SIGINT) is handler
    assert (tmp_path / "model").is_dir()
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir() if p.name.isdigit()) == ["2"]
    _, history = TR.train(TINY, clips, jax.random.key(0), str(tmp_path))
    # Resumed at step 3: a fresh run would also log step 1.
    steps = [s for s, _ in history]
    assert steps == list(range(TINY.log_every, TINY.steps + 1, TINY.log_every)), steps


def test_shipped_model_repairs_a_tipped_pelvis(clips):
    """The in-betweener shipped in the package (trained on the real clips) loads by default, stays
    under the 16 MiB budget and repairs a 6-frame burst better than leaving it: the regenerated
    frames are close to the clean clip, the others untouched."""
    import pathlib

    from mjxrestore.correction import correct_with_report
    from mjxrestore.correction.inbetween import DEFAULT_MODEL_DIR
    from mjxrestore.motion.kinematics import joint_positions

    files = [p for p in pathlib.Path(DEFAULT_MODEL_DIR).rglob("*") if p.is_file()]
    assert sum(p.stat().st_size for p in files) < 16 * 2**20
    # Written before the keypoint condition existed: it loads as a masks-only model.
    assert not InbetweenModel.load(DEFAULT_MODEL_DIR).config.use_keypoints
    clip = clips[1]  # the run: 25 frames
    bad, masks, cam, _ = tipped_pelvis(clip, 9, 15, 128, 96)
    local = np.asarray(bad.local_rot)
    # The fit to the masks off: this is about the model (the fit has its own tests).
    no_fit = dict(align_window=0, blend_frames=2, fit_mask_weight=0.0)
    out, report = correct_with_report(bad, masks=masks, camera=cam, config=CorrectConfig(
        **no_fit, method="diffusion", guard=False))
    assert report.method == "diffusion" and report.detection.flags[9:15].all()
    ref, before, after = (np.asarray(joint_positions(c)) for c in (clip, bad, out))
    err = lambda p: np.linalg.norm(p[9:15] - ref[9:15], axis=-1).mean()  # noqa: E731
    slerp, _ = correct_with_report(bad, masks=masks, camera=cam,
                                   config=CorrectConfig(**no_fit, method="interpolate"))
    # The tipped pelvis puts the joints 0.53 m off; the repair brings them to 69 mm, on par with
    # slerp across the gap (71 mm: this 25-frame run cycle is fast).
    assert err(before) > 0.3 and err(after) < 0.2 * err(before)
    assert err(after) < 1.2 * err(np.asarray(joint_positions(slerp)))
    flags = report.detection.flags
    far = ~np.convolve(flags, np.ones(5), "same").astype(bool)
    np.testing.assert_array_equal(np.asarray(out.local_rot)[far], local[far])


def test_guard_keeps_per_segment_the_fill_the_video_prefers(clips):
    """Two tipped-pelvis bursts seen through masks and keypoints of the clean clip, and a
    'regenerated' clip that is the clean motion on the first and the tipped one on the second:
    the guard keeps it on the first, the slerp fill on the second, the input elsewhere; a
    regenerated segment with a root jump is refused whatever the video says."""
    from mjxrestore.correction import choose_segments, detect, interpolate_segments

    clean = clips[0]  # the walk, 39 frames
    bad, masks, cam, kp = tipped_pelvis(clean, 6, 11, 64, 48)
    tipped, *_ = tipped_pelvis(clean, 24, 30, 64, 48)
    local = np.array(bad.local_rot)
    local[24:30] = np.asarray(tipped.local_rot)[24:30]
    bad = bad.replace(local_rot=local)
    cfg = CorrectConfig(align_window=0)
    segs = detect(bad, masks, kp, cam, cfg).segments
    assert len(segs) == 2 and segs[0][0] <= 6 < 11 <= segs[0][1] and segs[1][0] <= 24
    slerp = interpolate_segments(bad, segs)
    regen_local = np.array(bad.local_rot)
    (s0, e0), (s1, e1) = segs
    regen_local[s0:e0] = np.asarray(clean.local_rot)[s0:e0]  # right on the first, tipped on the
    regen = bad.replace(local_rot=regen_local)                # second
    out, picked = choose_segments(slerp, regen, segs, 0, masks, kp, cam, cfg)
    assert [c.method for c in picked] == ["diffusion", "interpolate"], picked
    assert picked[0].agreement_diffusion > picked[0].agreement_interpolate
    assert picked[1].agreement_diffusion < picked[1].agreement_interpolate
    q = np.asarray(out.local_rot)
    np.testing.assert_array_equal(q[s0:e0], regen_local[s0:e0])
    np.testing.assert_array_equal(q[s1:e1], np.asarray(slerp.local_rot)[s1:e1])
    keep = np.ones(bad.num_frames, bool)
    keep[s0:e0] = keep[s1:e1] = False
    np.testing.assert_array_equal(q[keep], np.asarray(bad.local_rot)[keep])

    jump = np.array(regen.root_pos)
    jump[s0 + 1:e0 - 1] += [0.0, 0.5, 0.0]  # 0.5 m sideways for a few frames: 15 m/s at 30 fps
    _, picked = choose_segments(slerp, regen.replace(root_pos=jump), segs, 0, masks, kp, cam, cfg)
    assert picked[0].method == "interpolate" and "guard_max_root_speed" in picked[0].reason


def test_guard_falls_back_to_slerp_for_a_deliberately_bad_model(trained, clips):
    """The tiny model with its weights scrambled regenerates a tipped-pelvis burst into frames the
    keypoints contradict (lower OKS than slerp across the gap): `correct` with it keeps the slerp
    fill on that segment, says so in the report and the clip's meta, and the output is exactly
    the slerp baseline (fit off)."""
    import dataclasses

    from mjxrestore.correction import correct_with_report, interpolate_segments

    model, *_ = trained
    leaves, tree = jax.tree_util.tree_flatten(model.params)
    keys = jax.random.split(jax.random.key(7), len(leaves))
    noisy = [x + 2.0 * jax.random.normal(k, x.shape, x.dtype) for x, k in zip(leaves, keys)]
    broken = dataclasses.replace(model, params=jax.tree_util.tree_unflatten(tree, noisy))
    bad, masks, cam, kp = tipped_pelvis(clips[0], 15, 21, 64, 48)
    cfg = CorrectConfig(align_window=0, fit_steps=0)
    raw, _ = correct_with_report(bad, masks=masks, keypoints=kp, camera=cam, model=broken,
                                 config=dataclasses.replace(cfg, guard=False))
    out, report = correct_with_report(bad, masks=masks, keypoints=kp, camera=cam, model=broken,
                                      config=cfg)
    segs = report.detection.segments
    slerp = interpolate_segments(bad, segs)
    (choice,) = report.segments
    assert report.method == "diffusion" and choice.method == "interpolate"
    assert choice.agreement_diffusion < choice.agreement_interpolate, choice
    assert not np.allclose(np.asarray(raw.local_rot), np.asarray(slerp.local_rot), atol=1e-3)
    np.testing.assert_array_equal(np.asarray(out.local_rot), np.asarray(slerp.local_rot))
    assert out.meta["segment_methods"] == "interpolate" and out.meta["correct_method"] == "diffusion"


def test_correct_repairs_with_slerp_unless_a_model_is_asked_for(clips):
    """The default repair is slerp (the in-betweener loses to it on unseen motion): no model is
    loaded and the output is the slerp baseline; a `model_path` selects the in-betweener."""
    from mjxrestore.correction import correct_with_report, interpolate_segments

    bad, masks, cam, kp = tipped_pelvis(clips[0], 15, 21, 64, 48)
    cfg = CorrectConfig(align_window=0, fit_steps=0)
    out, report = correct_with_report(bad, masks=masks, keypoints=kp, camera=cam, config=cfg)
    assert CorrectConfig().method == "interpolate" and report.method == "interpolate"
    assert report.segments == () and "segment_methods" not in out.meta
    np.testing.assert_array_equal(np.asarray(out.local_rot), np.asarray(
        interpolate_segments(bad, report.detection.segments).local_rot))
    with pytest.raises(FileNotFoundError, match="no in-betweener model at /nonexistent"):
        correct_with_report(bad, masks=masks, keypoints=kp, camera=cam,
                            config=CorrectConfig(align_window=0, model_path="/nonexistent"))


def test_training_leaves_the_held_out_clips_out():
    """inbetween.holdout drops those files (and so their mirrors and speeds) from training; a
    name matching no clip is an error, not a silent training on it."""
    cfg = InbetweenConfig(holdout=["01_01", "humanoid3d_run"])
    assert cfg.holdout == ("01_01", "humanoid3d_run")
    every = TR.training_files(cfg.clips)
    kept = TR.training_files(cfg.clips, cfg.holdout)
    stems = lambda files: {f.rsplit("/", 1)[-1].rsplit(".", 1)[0] for f in files}  # noqa: E731
    assert {"01_01", "humanoid3d_run"} <= stems(every)
    assert stems(kept) == stems(every) - {"01_01", "humanoid3d_run"}
    with pytest.raises(ValueError, match=r"inbetween.holdout: \['humanoid3d_rn'\] match no clip"):
        TR.training_files(cfg.clips, ("humanoid3d_rn",))
