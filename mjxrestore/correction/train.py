"""Training the in-betweener on windows of real motion, with masks rendered from the motion itself.

Each sample is a window of `window` frames of a library clip (30 fps) with one random segment of
`segment_min..segment_max` frames as the generation target (some touch a window end, as segments
at a clip end do). Its masks are the capsule body's silhouettes (`degrade.video`) seen by a random
camera (distance, height, field of view, azimuth, orbit), cropped like video masks
(`masks.render_crops`), and its 2D keypoints are the COCO-17 projections through the same camera
with detection noise and misses (`training_keypoints`). For `cond_dropout` of the samples the
keyframes and both video signals are dropped to the null condition (classifier-free guidance;
with `residual`, where the target is the difference to the keyframes' slerp fill, only the video
signals are); masks and keypoints are also dropped alone (`mask_dropout`, `kp_dropout`). AdamW
with warmup + cosine decay, gradient clipping, an EMA of the weights; orbax checkpoints under
`<out_dir>/checkpoints` (resumed when present) and the EMA model under `<out_dir>/model`
(`InbetweenModel.load`). Ctrl-C or SIGTERM stops after the running step with a checkpoint and
the model written.

Command line (the lead wires it as `mjxrestore train-inbetween`):
  python -c "from mjxrestore.correction.train import train_inbetween_main as m; m(['out_dir=runs/ib'])"
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import logging
import os
import pathlib
import time
import types
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
from flax import serialization

from mjxrestore.config import load_config, save_config
from mjxrestore.correction import diffusion as D
from mjxrestore.correction import features as F
from mjxrestore.correction.config import CorrectConfig, InbetweenConfig
from mjxrestore.correction.inbetween import InbetweenModel, keypoint_input, prepare_window
from mjxrestore.correction.keypoints2d import input_dim, keypoint_features
from mjxrestore.correction.masks import render_crops, view_directions
from mjxrestore.correction.model import Denoiser
from mjxrestore.degrade import video
from mjxrestore.motion import rotations as R
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.kinematics import forward_kinematics
from mjxrestore.motion.library import bucket_length
from mjxrestore.motion.processing import mirror as mirror_clip
from mjxrestore.motion.processing import resample
from mjxrestore.outputs import claim_run_dir
from mjxrestore.progress import bar
from mjxrestore.stopping import GracefulStop, note_early_stop

log = logging.getLogger(__name__)

REPO = pathlib.Path(__file__).resolve().parents[2]
TRAIN_IMAGE_PX = 256  # side of the training cameras' image (masks are rendered into crops)


class TrainData(NamedTuple):
    """Padded clips [N, T_pad, ...] at the model's fps."""

    root_pos: jax.Array  # [N, T, 3]
    local_rot: jax.Array  # [N, T, 24, 4]
    joint_pos: jax.Array  # [N, T, 24, 3]
    joint_rot: jax.Array  # [N, T, 24, 4]
    lengths: jax.Array  # [N] int32
    weights: jax.Array  # [N] sampling weights (sum 1)


class TrainState(NamedTuple):
    step: jax.Array
    params: dict
    ema: dict
    opt_state: optax.OptState


def find_clips(patterns: Sequence[str]) -> list[str]:
    """Files matching the glob patterns (relative to the working directory, else the repo)."""
    files: list[str] = []
    for p in patterns:
        hits = sorted(glob.glob(p)) or sorted(glob.glob(str(REPO / p)))
        files.extend(hits)
    if not files:
        raise FileNotFoundError(f"inbetween.clips: no motion files match {list(patterns)}")
    return files


def at_speeds(clips, fps: float, speeds: Sequence[float]):
    """Each clip once per playback speed s (time-warp augmentation): resampled to `fps` so that
    it plays s times as fast (s = 1: the clip itself). With 17 clips a net can learn their
    timing by heart; on the same clips played at 0.7x and 1.4x speed a model trained without
    this lost its lead over slerp (BENCHMARKS.md)."""
    out = []
    for s in speeds:
        for c in clips:
            if abs(s - 1.0) < 1e-9:
                out.append(c)
                continue
            warped = resample(c.replace(fps=c.fps * s), fps)
            if warped.num_frames >= 2:
                out.append(warped.replace(meta={**dict(c.meta), "name": f"{c.name}_x{s:g}"}))
    return out


def training_files(patterns: Sequence[str], holdout: Sequence[str] = ()) -> list[str]:
    """The motion files of `patterns` without those whose file stem is in `holdout`; a held-out
    name that matches no file is an error (a typo would otherwise train on the clip)."""
    files = find_clips(patterns)
    stems = {pathlib.Path(f).stem for f in files}
    unknown = sorted(set(holdout) - stems)
    if unknown:
        raise ValueError(f"inbetween.holdout: {unknown} match no clip of inbetween.clips "
                         f"{list(patterns)}; expected file stems of {sorted(stems)}")
    kept = [f for f in files if pathlib.Path(f).stem not in set(holdout)]
    if not kept:
        raise ValueError(f"inbetween.holdout: leaves no clip of {list(patterns)} to train on")
    return kept


def load_training_clips(patterns: Sequence[str], fps: float, mirror: bool,
                        speeds: Sequence[float] = (1.0,), holdout: Sequence[str] = ()):
    """Clips at `fps`, on the floor, at each playback speed of `speeds` (`at_speeds`), plus their
    mirror images when `mirror`; files named in `holdout` left out (`training_files`)."""
    clips = at_speeds([load_clip(f, fps=fps, ground_align=True)
                       for f in training_files(patterns, holdout)], fps, speeds)
    return clips + ([mirror_clip(c) for c in clips] if mirror else [])


_fk = jax.jit(forward_kinematics)


def make_train_data(clips, fps: float, window: int) -> TrainData:
    """Clips resampled to `fps`, padded like the motion library (`motion.library`: a multiple of
    `window` frames, the last frame repeated), with their forward kinematics; clips are sampled
    in proportion to their length."""
    prepared = [c if abs(c.fps - fps) < 1e-9 else resample(c, fps) for c in clips]
    lengths = np.array([c.num_frames for c in prepared], np.int32)
    T = bucket_length(int(lengths.max()), window)

    def pad(a):
        a = np.asarray(a, np.float32)
        return np.concatenate([a, np.repeat(a[-1:], T - len(a), 0)]) if len(a) < T else a

    root = jnp.asarray(np.stack([pad(c.root_pos) for c in prepared]))
    local = jnp.asarray(np.stack([pad(c.local_rot) for c in prepared]))
    pos, rot = _fk(root, local)
    w = (lengths - 1).astype(np.float64)
    return TrainData(root, local, pos, rot, jnp.asarray(lengths), jnp.asarray(w / w.sum(),
                                                                             jnp.float32))


@functools.partial(jax.jit, static_argnames=("cfg", "batch"))
def sample_train_windows(data: TrainData, cfg: InbetweenConfig, rng, batch: int):
    """B random windows with a generation target each: dict of [B, W, ...] arrays
    root_pos, local_rot, joint_pos, joint_rot, valid, generate, known."""
    W = cfg.window
    k_id, k_start, k_len, k_pos, k_end, k_side = jax.random.split(rng, 6)
    ids = jax.random.choice(k_id, data.lengths.shape[0], (batch,), p=data.weights)
    n = data.lengths[ids]
    start = jax.random.randint(k_start, (batch,), 0, jnp.maximum(n - W, 0) + 1)
    frames = start[:, None] + jnp.arange(W)[None]
    valid = frames < n[:, None]
    idx = jnp.minimum(frames, n[:, None] - 1)
    n_valid = jnp.minimum(n - start, W)
    seg_len = jax.random.randint(k_len, (batch,), cfg.segment_min, cfg.segment_max + 1)
    seg_len = jnp.minimum(seg_len, n_valid - 1)  # leave one known frame at least
    seg_start = (jax.random.uniform(k_pos, (batch,)) * (n_valid - seg_len + 1)).astype(jnp.int32)
    at_end = jax.random.uniform(k_end, (batch,)) < cfg.end_segment_prob
    right = jax.random.bernoulli(k_side, 0.5, (batch,))
    seg_start = jnp.where(at_end, jnp.where(right, n_valid - seg_len, 0), seg_start)
    t = jnp.arange(W)[None]
    generate = (t >= seg_start[:, None]) & (t < (seg_start + seg_len)[:, None]) & valid
    take = lambda x: x[ids[:, None], idx]  # noqa: E731
    return dict(root_pos=take(data.root_pos), local_rot=take(data.local_rot),
                joint_pos=take(data.joint_pos), joint_rot=take(data.joint_rot), valid=valid,
                generate=generate, known=valid & ~generate)


def random_camera(root_pos, root_rot, fps: float, cfg: InbetweenConfig, rng):
    """A camera for one window (`degrade.video.camera_path`) at a random azimuth around the subject,
    distance, height, field of view and orbit: (K [3, 3], R [W, 3, 3], t [W, 3])."""
    k_az, k_d, k_h, k_f, k_o, k_path = jax.random.split(rng, 6)
    u = lambda k, lo_hi: jax.random.uniform(k, (), minval=lo_hi[0], maxval=lo_hi[1])  # noqa: E731
    ns = types.SimpleNamespace(camera_follow_seconds=1.0,
                               camera_distance_m=u(k_d, cfg.camera_distance),
                               camera_height_m=u(k_h, cfg.camera_height),
                               camera_orbit_deg=u(k_o, (0.0, 60.0)), image_width=TRAIN_IMAGE_PX,
                               image_height=TRAIN_IMAGE_PX, fov_deg=u(k_f, cfg.camera_fov_deg))
    yaw = R.quat_from_axis(2, jax.random.uniform(k_az, (), minval=-jnp.pi, maxval=jnp.pi))
    cam = video.camera_path(root_pos, R.quat_mul(yaw, root_rot), fps, ns, k_path)
    return cam["K"], cam["R"], cam["t"]


def training_keypoints(joint_pos, joint_rot, K, Rc, t, cfg: InbetweenConfig, rng):
    """Keypoint features [W, 51] and valid [W] of a window seen by its training camera: the
    COCO-17 projections with detection noise (std uniform in [0, kp_noise_px] pixels of the
    256 x 256 training image) and misses (`degrade.video.detect_keypoints`)."""
    k_s, k_d = jax.random.split(rng)
    noise = jax.random.uniform(k_s, (), maxval=cfg.kp_noise_px)
    kp = video.detect_keypoints(joint_pos, joint_rot, dict(K=K, R=Rc, t=t), TRAIN_IMAGE_PX,
                                TRAIN_IMAGE_PX, noise, cfg.kp_miss, k_d)
    return keypoint_features(kp, cfg.kp_vis_threshold)


def batch_inputs(win: dict, cfg: InbetweenConfig, mean, std, rng):
    """Network inputs of sampled windows: x0, cond_x [B, W, D] (`Window`), crops [B, W, S, S],
    view_c [B, W, 3] (canonical), keypoint features kp [B, W, 51] and kp_valid [B, W]."""
    B = win["root_pos"].shape[0]
    keys = jax.random.split(rng, B)

    def one(w, key):
        k_cam, k_kp = jax.random.split(key)
        K, Rc, t = random_camera(w["root_pos"], w["local_rot"][:, 0], cfg.fps, cfg, k_cam)
        crops = (render_crops(w["joint_pos"], w["joint_rot"], K, Rc, t, cfg.mask_size,
                              cfg.mask_margin) if cfg.use_masks else
                 jnp.zeros((cfg.window, cfg.mask_size, cfg.mask_size)))
        if cfg.use_keypoints:
            kp, kp_valid = training_keypoints(w["joint_pos"], w["joint_rot"], K, Rc, t, cfg, k_kp)
            kp = keypoint_input(cfg, kp, w["root_pos"], w["local_rot"], w["known"],
                                view_directions(Rc))
        else:
            kp, kp_valid = (jnp.zeros((cfg.window, input_dim(cfg.kp_fill))),
                            jnp.zeros(cfg.window, bool))
        win = prepare_window(w["root_pos"], w["local_rot"], w["known"], view_directions(Rc), cfg,
                             mean, std)
        return win.x0, win.cond_x, crops, win.view_c, kp, kp_valid

    fields = ("root_pos", "local_rot", "joint_pos", "joint_rot", "known")
    return jax.lax.map(lambda a: one(dict(zip(fields, a[:-1])), a[-1]),
                       tuple(win[f] for f in fields) + (keys,))


def feature_stats(data: TrainData, cfg: InbetweenConfig, rng, num_windows: int = 512,
                  min_std: float = 0.05):
    """Per-channel mean and std [D] of window features (std floored at `min_std` so that channels
    that never move, e.g. joints a rig lacks, stay well scaled)."""
    win = sample_train_windows(data, cfg, rng, num_windows)
    dim = F.feature_dim(cfg.use_joint_pos)

    def feats(r, q, k):
        frame = F.canonical_frame(r, q[:, 0], jnp.argmax(k))
        return F.encode(r, q, frame, cfg.use_joint_pos)

    x = jax.jit(jax.vmap(feats))(win["root_pos"], win["local_rot"], win["known"])
    w = win["valid"].astype(jnp.float32)[..., None]
    mean = jnp.sum(x * w, (0, 1)) / jnp.sum(w)
    std = jnp.sqrt(jnp.sum((x - mean) ** 2 * w, (0, 1)) / jnp.sum(w))
    assert mean.shape == (dim,)
    return np.asarray(mean, np.float32), np.maximum(np.asarray(std, np.float32), min_std)


def make_optimizer(cfg: InbetweenConfig):
    lr = optax.warmup_cosine_decay_schedule(0.0, cfg.learning_rate, max(cfg.warmup_steps, 1),
                                            max(cfg.steps, cfg.warmup_steps + 1),
                                            end_value=0.1 * cfg.learning_rate)
    return optax.chain(optax.clip_by_global_norm(cfg.grad_clip) if cfg.grad_clip > 0
                       else optax.identity(), optax.adamw(lr, weight_decay=cfg.weight_decay))


def init_params(cfg: InbetweenConfig, rng):
    """Network parameters; the mask encoder's from `mask_encoder_weights` when given."""
    W, S, dim = cfg.window, cfg.mask_size, F.feature_dim(cfg.use_joint_pos)
    params = jax.jit(Denoiser(cfg).init)(rng, jnp.zeros((1, W, dim)), jnp.zeros((1, W), bool),
                                jnp.zeros((1, W, dim)), jnp.zeros((1,), jnp.int32),
                                jnp.zeros((1, W, S, S)), jnp.zeros((1, W, 3)),
                                jnp.zeros((1, W), bool), jnp.zeros((1, W, input_dim(cfg.kp_fill))),
                                jnp.zeros((1, W), bool))
    if cfg.mask_encoder_weights and cfg.use_masks:
        params = load_mask_encoder(params, cfg.mask_encoder_weights)
    return params


def load_mask_encoder(params, path: str):
    """Replace the mask encoder's parameters with a flax msgpack file of the same structure (as
    written by `flax.serialization.to_bytes(params['params']['mask_encoder'])`)."""
    target = params["params"]["mask_encoder"]
    try:
        with open(path, "rb") as f:
            loaded = serialization.from_bytes(target, f.read())
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"{path}: field 'mask_encoder_weights': cannot load ViT parameters "
                         f"matching the configured encoder: {e}") from e
    for a, b in zip(jax.tree_util.tree_leaves(target), jax.tree_util.tree_leaves(loaded)):
        if np.shape(a) != np.shape(b):
            raise ValueError(f"{path}: field 'mask_encoder_weights': parameter shape "
                             f"{np.shape(b)} does not match the configured {np.shape(a)}")
    inner = dict(params["params"])
    inner["mask_encoder"] = loaded
    return {**params, "params": inner}


def loss_fn(params, cfg: InbetweenConfig, win: dict, inputs, mean, std, rng):
    """Diffusion loss of one batch (x0 or eps target, masked terms; see `diffusion_loss`)."""
    x0, cond_x, crops, view_c, kp, kp_frames = inputs
    B = x0.shape[0]
    sched = D.make_schedule(cfg.schedule, cfg.num_timesteps)
    k_t, k_n, k_d, k_m, k_k = jax.random.split(rng, 5)
    t = jax.random.randint(k_t, (B,), 0, cfg.num_timesteps)
    noise = jax.random.normal(k_n, x0.shape)
    x_t = D.q_sample(sched, x0, t, noise)
    drop = jax.random.uniform(k_d, (B,)) < cfg.cond_dropout
    # Masks and keypoints are also dropped on their own (independently), so that keyframes with
    # masks only, keypoints only or neither (a video without segmentation or without a keypoint
    # detector, and the ablations) are inputs the model has seen.
    drop_mask = drop | (jax.random.uniform(k_m, (B,)) < cfg.mask_dropout)
    drop_kp = drop | (jax.random.uniform(k_k, (B,)) < cfg.kp_dropout)
    if cfg.residual:  # the target is defined by the keyframes: only the masks are dropped
        c, kx = win["known"], cond_x
    else:
        c = win["known"] & ~drop[:, None]
        kx = jnp.where(drop[:, None, None], 0.0, cond_x)
    mask_valid = win["valid"] & ~drop_mask[:, None]
    kp_valid = win["valid"] & kp_frames & ~drop_kp[:, None]
    out = Denoiser(cfg).apply(params, x_t, c, kx, t, crops, view_c, mask_valid, kp, kp_valid)
    target = x0 if cfg.prediction == "x0" else noise
    weights = dict(w_root=cfg.w_root, w_rot=cfg.w_rot, w_pos=cfg.w_pos, w_target=cfg.w_target)
    total, terms = D.diffusion_loss(out, target, win["valid"], win["generate"], weights,
                                    cfg.use_joint_pos)
    if cfg.w_fk > 0:
        x0_hat = D.x0_from_output(sched, out, x_t, t, cfg.prediction)
        # features = x * std + offset (`Window.offset`): the fill's features in residual mode,
        # whose normalised form is cond_x; the mean otherwise.
        offset = cond_x * std + mean if cfg.residual else mean
        terms["fk"] = D.joint_position_mse(F.canonical_joint_positions(x0_hat * std + offset),
                                           F.canonical_joint_positions(x0 * std + offset),
                                           win["valid"], win["generate"], cfg.w_target)
        total = total + cfg.w_fk * terms["fk"]
        terms["total"] = total
    return total, terms


def ema_decay_at(step, decay: float):
    """The EMA's decay at optimiser step `step` (0-based): (1 + step) / (10 + step), capped at
    `decay`. Warming it up keeps a short run's EMA from holding on to the random initial weights
    (a fixed 0.999 still weighs them 13 % after 2,000 steps)."""
    return jnp.minimum(decay, (1.0 + step) / (10.0 + step))


@functools.partial(jax.jit, static_argnames=("cfg",), donate_argnames=("state",))
def train_step(cfg: InbetweenConfig, state: TrainState, data: TrainData, mean, std, rng):
    """One optimiser step on a fresh batch: (new state, loss terms)."""
    k_win, k_in, k_loss = jax.random.split(jax.random.fold_in(rng, state.step), 3)
    win = sample_train_windows(data, cfg, k_win, cfg.batch_size)
    inputs = batch_inputs(win, cfg, mean, std, k_in)
    (_, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.params, cfg, win, inputs, mean, std, k_loss)
    updates, opt_state = make_optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    ema = optax.incremental_update(params, state.ema, 1.0 - ema_decay_at(state.step,
                                                                          cfg.ema_decay))
    terms = dict(terms, grad_norm=optax.tree.norm(grads))
    return TrainState(state.step + 1, params, ema, opt_state), terms


@functools.partial(jax.jit, static_argnames=("cfg",))
def eval_loss(cfg: InbetweenConfig, params, data: TrainData, mean, std, rng):
    """Loss terms of `params` on the batch that `rng` draws (the same rng, the same batch)."""
    k_win, k_in, k_loss = jax.random.split(rng, 3)
    win = sample_train_windows(data, cfg, k_win, cfg.batch_size)
    inputs = batch_inputs(win, cfg, mean, std, k_in)
    return loss_fn(params, cfg, win, inputs, mean, std, k_loss)[1]


def train(cfg: InbetweenConfig, clips, rng=None, out_dir: str | None = None,
          log: Callable[[int, dict], None] | None = None):
    """Train an in-betweener on `clips` for `cfg.steps` steps (or until `cfg.max_minutes` pass;
    a later call with the same out_dir resumes from the last checkpoint).

    Args:
      cfg: model and training config.
      clips: training clips (any fps; resampled to cfg.fps).
      rng: key (default key 0).
      out_dir: folder for orbax checkpoints (resumed when present) and the final model; None keeps
        everything in memory.
      log: called as log(step, terms) every `log_every` steps (host floats).
    Returns:
      (InbetweenModel with the EMA weights, history: list of (step, terms)).
    """
    rng = jax.random.key(0) if rng is None else rng
    k_stats, k_init, k_train = jax.random.split(rng, 3)
    data = make_train_data(clips, cfg.fps, cfg.window)
    mean, std = feature_stats(data, cfg, k_stats)
    params = init_params(cfg, k_init)
    ema = jax.tree_util.tree_map(jnp.copy, params)  # own buffers: the step donates the state
    state = TrainState(jnp.int32(0), params, ema, make_optimizer(cfg).init(params))
    manager = None
    if out_dir is not None:
        ckpt_dir = pathlib.Path(out_dir).resolve() / "checkpoints"
        manager = ocp.CheckpointManager(ckpt_dir, options=ocp.CheckpointManagerOptions(
            max_to_keep=cfg.keep_checkpoints))
        if manager.latest_step() is not None:
            restored = manager.restore(manager.latest_step(), args=ocp.args.StandardRestore(
                {"state": state._asdict(), "mean": mean, "std": std}))
            state = TrainState(**restored["state"])
            mean, std = np.asarray(restored["mean"]), np.asarray(restored["std"])
    mean_j, std_j = jnp.asarray(mean), jnp.asarray(std)
    history = []
    t0 = time.time()
    budget_s = cfg.max_minutes * 60.0 if cfg.max_minutes > 0 else float("inf")
    with (GracefulStop("train-inbetween") as stop,  # Ctrl-C: checkpoint, save, stop
          bar(total=cfg.steps, initial=int(state.step), desc="train-inbetween",
              unit="step") as shown):
        while int(state.step) < cfg.steps:
            state, terms = train_step(cfg, state, data, mean_j, std_j, k_train)
            step = int(state.step)
            shown.update(1)
            last = time.time() - t0 >= budget_s or stop.requested
            if step % cfg.log_every == 0 or step == cfg.steps or step == 1 or last:
                host = {k: float(v) for k, v in terms.items()}
                host["seconds"] = time.time() - t0
                history.append((step, host))
                if log is not None:
                    log(step, host)
            if manager is not None and (step % cfg.checkpoint_every == 0 or step == cfg.steps
                                        or last):
                manager.save(step, args=ocp.args.StandardSave(
                    {"state": state._asdict(), "mean": mean, "std": std}))
            if last:
                break
    if manager is not None:
        manager.wait_until_finished()
    model = InbetweenModel(cfg, jax.device_get(state.ema), mean, std)
    if out_dir is not None:
        model.save(pathlib.Path(out_dir) / "model")
    if stop.requested and int(state.step) < cfg.steps:  # the command line exits 130 / 143
        where = f"saved in {out_dir} (checkpoints/, model/)" if out_dir is not None else "kept"
        note_early_stop(stop, f"step {int(state.step)} of {cfg.steps} {where}; go on with the "
                        f"same command and resume=true")
    return model, history


@dataclasses.dataclass
class InbetweenRunConfig:
    """Root schema of `train-inbetween`: the sections of configs/inbetween.yaml."""

    seed: int = 0
    out_dir: str = "runs/inbetween"
    resume: bool = False  # go on from out_dir's checkpoints; without it a run there is refused
    inbetween: InbetweenConfig = dataclasses.field(default_factory=InbetweenConfig)
    correct: CorrectConfig = dataclasses.field(default_factory=CorrectConfig)


INBETWEEN_RUN_FILES = ("checkpoints", "model", "config.yaml")


def train_inbetween_main(overrides: Sequence[str] = (), config_files: Sequence[str] = ("inbetween",),
                         force: bool = False) -> int:
    """`mjxrestore train-inbetween [key=value ...]`: train on `inbetween.clips`, write
    `<out_dir>/config.yaml`, checkpoints and `<out_dir>/model`. Returns an exit code.

    As `pretrain` does: an out_dir that holds a run is refused before anything compiles unless
    `resume=true` (go on from its checkpoints) or `force` (its run is deleted first)."""
    run = load_config(*config_files, overrides=list(overrides), schema=InbetweenRunConfig)
    claim_run_dir(run.out_dir, run.resume, force,
                  lambda d: [d / n for n in INBETWEEN_RUN_FILES if (d / n).exists()], "resume")
    cfg = run.inbetween
    os.makedirs(run.out_dir, exist_ok=True)
    save_config(run, run.out_dir)
    clips = load_training_clips(cfg.clips, cfg.fps, cfg.mirror, cfg.speeds, cfg.holdout)
    frames = sum(c.num_frames for c in clips)
    held = f" ({', '.join(cfg.holdout)} held out)" if cfg.holdout else ""
    log.info(f"train-inbetween: {len(clips)} clips{held}, {frames} frames at {cfg.fps:g} fps, "
             f"{cfg.steps} steps of {cfg.batch_size} windows x {cfg.window} frames on "
             f"{jax.devices()[0].device_kind}")

    def show(step, terms):
        text = " ".join(f"{k}={v:.4g}" for k, v in terms.items())
        log.info(f"step {step}: {text}")

    _, history = train(cfg, clips, jax.random.key(run.seed), run.out_dir, show)
    log.info(f"train-inbetween: done in {history[-1][1]['seconds']:.0f} s; model in "
             f"{pathlib.Path(run.out_dir) / 'model'}")
    return 0
