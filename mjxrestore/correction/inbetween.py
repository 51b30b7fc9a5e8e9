"""Regenerating flagged segments: the trained in-betweener (`InbetweenModel`), window sampling, the
slerp baseline, and the blend that makes the result continuous.

A segment [s, e) is widened by `blend_frames` on each side; the widened span is generated from the
window around it (known frames, and the masks and 2D keypoints of every frame, as conditions),
then the border frames are cross-faded from the original into the generated motion (slerp for
rotations, linear for the root) with weights rising linearly towards the segment, so the output is
continuous at both ends.
Segments longer than a window are generated piece by piece, each piece seeing the previous one as
known context. Segments touching a clip end have context on one side only: the model extrapolates
(`end_mode="generate"`) or the nearest clean frame is held (`end_mode="hold"`).

With `residual` (the default) the network generates the difference between the motion and the slerp
fill of the window's known frames (`features.interpolation_fill`, the baseline of
`interpolate_segments`), so it starts from the baseline and learns what interpolation misses.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import pathlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.correction import diffusion as D
from mjxrestore.correction import features as F
from mjxrestore.correction.config import CorrectConfig, InbetweenConfig
from mjxrestore.correction.keypoints2d import (FEATURE_DIM, NUM_KEYPOINTS, keypoint_features,
                                               pose_seen_along)
from mjxrestore.correction.model import Denoiser
from mjxrestore.metrics.keypoints import coco_keypoints_3d
from mjxrestore.motion.kinematics import forward_kinematics
from mjxrestore.motion import rotations as R
from mjxrestore.motion.processing import np_slerp
from mjxrestore.outputs import atomic_write_text

DEFAULT_MODEL_DIR = pathlib.Path(__file__).resolve().parents[1] / "data" / "models" / "inbetween"
MODEL_CONFIG = "inbetween_config.json"


@dataclasses.dataclass
class InbetweenModel:
    """A trained in-betweener: its config, network parameters and feature statistics [D]."""

    config: InbetweenConfig
    params: Any
    mean: np.ndarray
    std: np.ndarray

    def save(self, path: str | os.PathLike) -> pathlib.Path:
        """Write a model folder: `inbetween_config.json` and the orbax checkpoint `params/`."""
        import orbax.checkpoint as ocp  # local: see `load`

        path = pathlib.Path(path).resolve()
        path.mkdir(parents=True, exist_ok=True)
        tree = {"params": self.params, "mean": np.asarray(self.mean), "std": np.asarray(self.std)}
        with ocp.StandardCheckpointer() as ck:
            ck.save(path / "params", tree, force=True)
        atomic_write_text(str(path / MODEL_CONFIG), json.dumps(self.config.to_dict(), indent=1))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "InbetweenModel":
        """Read a folder written by `save` (or a training run's `model/` folder)."""
        # local: importing Orbax logs through absl-py, whose first line installs a handler on the
        # root logger (logging.basicConfig), which would then ignore the application's own
        # basicConfig; the config imports this package, so every user of the config would have it
        import orbax.checkpoint as ocp

        path = pathlib.Path(path).resolve()
        cfg_file = path / MODEL_CONFIG
        if not cfg_file.is_file() or not (path / "params").is_dir():
            raise FileNotFoundError(f"{path}: not an in-betweener model folder (expected "
                                    f"{MODEL_CONFIG} and params/)")
        saved = json.loads(cfg_file.read_text())
        saved.setdefault("residual", False)  # models written before the option generate motion
        saved.setdefault("use_keypoints", False)  # and had no keypoint condition
        saved.setdefault("w_fk", 0.0)  # nor a joint-position loss (a training setting only)
        saved.setdefault("video_channels", False)  # nor video features as input channels
        saved.setdefault("kp_fill", False)  # nor the fill's 2D pose beside the keypoints
        saved.setdefault("holdout", [])  # nor a held-out list (trained on every clip given)
        cfg = InbetweenConfig.from_dict(saved, str(cfg_file))
        with ocp.StandardCheckpointer() as ck:
            tree = ck.restore(path / "params")
        model = cls(cfg, tree["params"], np.asarray(tree["mean"]), np.asarray(tree["std"]))
        dim = F.feature_dim(cfg.use_joint_pos)
        if model.mean.shape != (dim,) or model.std.shape != (dim,):
            raise ValueError(f"{path}: field 'mean'/'std': expected [{dim}] feature statistics, "
                             f"got {list(model.mean.shape)}")
        return model


class Window(NamedTuple):
    """One window as the network sees it ([W, D], normalised by the feature statistics)."""

    x0: jax.Array       # the generation target: the features, or (`residual`) their difference
    #                     to the slerp fill of the known frames
    cond_x: jax.Array   # the keyframe input: the known frames (zeros elsewhere), or the fill
    fixed_x: jax.Array  # what the sampler keeps at the known frames (x0 there, zeros elsewhere)
    offset: jax.Array   # features = x * std + offset (the mean, or the fill's features)
    frame: F.Frame      # the canonical frame
    view_c: jax.Array   # [W, 3] canonical viewing directions


def prepare_window(root_pos, local_rot, known, view, cfg: InbetweenConfig, mean, std) -> Window:
    """A window's network inputs and target; the canonical frame's reference is the first known
    frame (frame 0 when none is)."""
    ref = jnp.argmax(known)
    frame = F.canonical_frame(root_pos, local_rot[:, 0], ref)
    feats = F.encode(root_pos, local_rot, frame, cfg.use_joint_pos)
    if cfg.residual:
        fill = F.encode(*F.interpolation_fill(root_pos, local_rot, known), frame,
                        cfg.use_joint_pos)
        x0, offset, cond_x = (feats - fill) / std, fill, (fill - mean) / std
    else:
        x0, offset = (feats - mean) / std, jnp.broadcast_to(mean, feats.shape)
        cond_x = jnp.where(known[:, None], x0, 0.0)
    fixed_x = jnp.where(known[:, None], x0, 0.0)
    view_c = R.quat_rotate(jnp.broadcast_to(R.quat_conj(frame.heading), view.shape[:-1] + (4,)),
                           view)
    return Window(x0, cond_x, fixed_x, offset, frame, view_c)


def keypoint_input(cfg: InbetweenConfig, kp, root_pos, local_rot, known, view):
    """The keypoint encoder's input [W, `keypoints2d.input_dim`] of one window: the detections'
    features kp [W, 51], and with `kp_fill` the 2D pose of the known frames' slerp fill seen
    along the world viewing directions view [W, 3], over the same visible keypoints."""
    if not cfg.kp_fill:
        return kp
    pos, rot = forward_kinematics(*F.interpolation_fill(root_pos, local_rot, known))
    visible = kp[:, 2 * NUM_KEYPOINTS:] > 0.5
    fill = pose_seen_along(coco_keypoints_3d(pos, rot), pos[:, 0], view, visible)
    return jnp.concatenate([kp, fill], axis=-1)


@functools.partial(jax.jit, static_argnames=("cfg",))
def sample_windows(cfg: InbetweenConfig, params, mean, std, root_pos, local_rot, known, crops,
                   mask_valid, view, kp, kp_valid, rng):
    """Generate the unknown frames of B windows.

    Args:
      root_pos [B, W, 3], local_rot [B, W, 24, 4]: the windows (any values where unknown);
      known [B, W] bool; crops [B, W, S, S] cropped masks; mask_valid [B, W]; view [B, W, 3]
      world viewing directions; kp [B, W, 51] keypoint features (`keypoints2d`); kp_valid
      [B, W]; rng: one key, or [B] keys (one per window: a window's sample then does not depend
      on the windows batched with it, `regenerate_many`).
    Returns:
      (root_pos [B, W, 3], local_rot [B, W, 24, 4]) with the known frames returned unchanged.
    """
    net = Denoiser(cfg)
    sched = D.make_schedule(cfg.schedule, cfg.num_timesteps)
    win = jax.vmap(lambda r, q, k, v: prepare_window(r, q, k, v, cfg, mean, std))(
        root_pos, local_rot, known, view)
    kp = jax.vmap(lambda k, r, q, m, v: keypoint_input(cfg, k, r, q, m, v))(
        kp, root_pos, local_rot, known, view)
    cond = net.apply(params, crops, win.view_c, mask_valid, kp, kp_valid, method=Denoiser.encode)
    null = net.apply(params, crops, win.view_c, jnp.zeros_like(mask_valid), kp,
                     jnp.zeros_like(kp_valid), method=Denoiser.encode)
    # The unconditional branch of guidance: no video signal, and no keyframes unless the target
    # needs them.
    known_u, cond_u = ((known, win.cond_x) if cfg.residual else
                       (jnp.zeros_like(known), jnp.zeros_like(win.cond_x)))
    # num_samples > 1: every window K times in one batch; the samples are averaged below.
    K = cfg.num_samples
    tile = (lambda a: a) if K == 1 else (lambda a: jnp.repeat(a, K, axis=0))
    known_k, cond_x, fixed_x = tile(known), tile(win.cond_x), tile(win.fixed_x)
    cond, null, known_u, cond_u = tile(cond), tile(null), tile(known_u), tile(cond_u)

    def predict_x0(x, t):
        out = net.apply(params, x, known_k, cond_x, t, cond, method=Denoiser.denoise)
        x0 = D.x0_from_output(sched, out, x, t, cfg.prediction)
        if cfg.guidance_scale != 1.0:
            out_u = net.apply(params, x, known_u, cond_u, t, null, method=Denoiser.denoise)
            x0_u = D.x0_from_output(sched, out_u, x, t, cfg.prediction)
            x0 = x0_u + cfg.guidance_scale * (x0 - x0_u)
        return x0

    if K > 1 and rng.shape != ():
        rng = jax.vmap(lambda k: jax.random.split(k, K))(rng).reshape(-1)
    x = D.sample(predict_x0, sched, fixed_x, known_k, rng, cfg.sampler, cfg.ddim_steps)
    x = x.reshape((-1, K) + x.shape[1:]).mean(axis=1)  # feature-space mean of the K samples
    root, local = jax.vmap(F.decode)(x * std + win.offset, win.frame)
    keep = known[..., None]
    return jnp.where(keep, root_pos, root), jnp.where(keep[..., None], local_rot, local)


def blend_weights(start: int, end: int, lo: int, hi: int) -> np.ndarray:
    """Weights [hi - lo] of the generated motion over the widened span [lo, hi) of segment
    [start, end): 1 inside the segment, rising linearly across the borders (never 0 inside)."""
    k = np.arange(lo, hi)
    w = np.ones(hi - lo)
    left = k < start
    w[left] = (k[left] - lo + 1) / (start - lo + 1)
    right = k >= end
    w[right] = (hi - k[right]) / (hi - end + 1)
    return w


def _normalize(q) -> np.ndarray:
    return (q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)).astype(np.float32)


def blend(root_a, rot_a, root_b, rot_b, w):
    """Cross-fade from (root_a [N, 3], rot_a [N, 24, 4]) to b with weights w [N] (1 = b), numpy."""
    w = np.asarray(w, np.float32)
    root_a, root_b = np.asarray(root_a, np.float32), np.asarray(root_b, np.float32)
    root = root_a + w[:, None] * (root_b - root_a)
    rot = np_slerp(rot_a, rot_b, np.broadcast_to(w[:, None], np.shape(rot_a)[:-1]))
    return root, rot


def hold_segment(root, rot, start: int, end: int):
    """Fill a segment touching a clip end with the nearest clean frame (in place, numpy)."""
    T = root.shape[0]
    if start == 0 and end == T:
        return root, rot
    src = end if start == 0 else start - 1
    root[start:end] = root[src]
    rot[start:end] = rot[src]
    return root, rot


def interpolate_segments(clip, segments):
    """The baseline: slerp (rotations) and linear (root) interpolation across each segment between
    its clean neighbours; one-sided segments are held at the clean neighbour. Adjacent segments
    count as one gap."""
    known = np.ones(clip.num_frames, bool)
    for s, e in segments:
        known[s:e] = False
    root, rot = F.interpolation_fill(np.asarray(clip.root_pos, np.float32),
                                     np.asarray(clip.local_rot, np.float32), known, xp=np)
    return clip.replace(root_pos=root.astype(np.float32), local_rot=rot.astype(np.float32),
                        source=f"interpolate({clip.name})")


def _window_start(lo: int, hi: int, T: int, W: int) -> int:
    centre = (lo + hi) // 2
    return int(np.clip(centre - W // 2, 0, max(T - W, 0)))


def _clip_inputs(clip, mc: InbetweenConfig, crops, has_mask, view, keypoints):
    """One clip's per-frame conditions as the sampler takes them, with its inputs checked:
    (crops [T, S, S], has_mask [T], view [T, 3], kp [T, 51], has_kp [T])."""
    T, S = clip.num_frames, mc.mask_size
    if abs(clip.fps - mc.fps) > 1e-6:
        raise ValueError(f"{clip.name}: field 'fps': the in-betweener works at {mc.fps:g} fps but "
                         f"the clip has {clip.fps:g}; resample it (load_clip(path, fps={mc.fps:g}) "
                         "or motion.processing.resample)")
    crops = np.zeros((T, S, S), np.float32) if crops is None else np.asarray(crops, np.float32)
    has_mask = np.zeros(T, bool) if has_mask is None else np.asarray(has_mask, bool)
    view = np.tile([1.0, 0.0, 0.0], (T, 1)) if view is None else np.asarray(view, np.float32)
    if keypoints is not None and mc.use_keypoints:
        kp_np = np.asarray(keypoints, np.float32)
        if kp_np.shape != (T, 17, 3):
            raise ValueError(f"{clip.name}: field 'keypoints': expected [{T}, 17, 3] (one COCO-17 "
                             f"detection per frame), got {list(kp_np.shape)}")
        kp, has_kp = keypoint_features(kp_np, mc.kp_vis_threshold, xp=np)
    else:
        kp, has_kp = np.zeros((T, FEATURE_DIM), np.float32), np.zeros(T, bool)
    return crops, has_mask, view, kp, has_kp


def border_frames(mc: InbetweenConfig, cfg: CorrectConfig) -> int:
    """Frames a segment is widened by on each side for the cross-fade. A residual model's output
    is continuous by construction (the slerp fill of the neighbours plus a generated difference
    that vanishes at known frames), so its segments are not widened into the clean frames around
    them: a model that generates no difference gives exactly the `interpolate_segments`
    baseline."""
    return 0 if mc.residual else cfg.blend_frames


def piece_length(mc: InbetweenConfig, cfg: CorrectConfig) -> int:
    """Frames generated per window: what a window leaves after context on both sides and the
    cross-fade borders; longer segments are generated in pieces of this length."""
    W = mc.window
    return max(1, W - 2 * max(2, min(cfg.context_frames, W // 4)) - 2 * border_frames(mc, cfg))


def _regeneration(clip, segments, mc: InbetweenConfig, cfg: CorrectConfig, conditions):
    """One clip's regeneration, piece by piece, as a generator: it yields each piece's window
    inputs (a tuple of the `sample_windows` arrays without the batch axis) and is sent the
    generated (root [W, 3], rot [W, 24, 4]); it returns the regenerated (root, rot). Pieces run
    in order because each sees the pieces before it as known context."""
    crops, has_mask, view, kp, has_kp = conditions
    W, T = mc.window, clip.num_frames
    root = np.array(clip.root_pos, np.float32)
    rot = np.array(clip.local_rot, np.float32)
    b, piece = border_frames(mc, cfg), piece_length(mc, cfg)
    # Frames of segments not yet regenerated are never context: a long segment's later pieces
    # and a neighbouring segment inside the same window are unknown to the model, not "known".
    pending = np.zeros(T, bool)
    for s, e in segments:
        if not 0 <= s < e <= T:
            raise ValueError(f"{clip.name}: field 'segments': ({s}, {e}) is not a [start, end) "
                             f"range of frames within the clip's {T}")
        pending[s:e] = True
    for s, e in segments:
        if (s == 0 or e == T) and cfg.end_mode == "hold":
            hold_segment(root, rot, s, e)
            pending[s:e] = False
            continue
        for ps in range(s, e, piece):
            pe = min(ps + piece, e)
            lo, hi = max(ps - b, 0), min(pe + b, T)
            # Keep the widened span's outer border only at real segment borders.
            lo = lo if ps == s else ps
            hi = hi if pe == e else pe
            ws = _window_start(lo, hi, T, W)
            idx = np.minimum(np.arange(ws, ws + W), T - 1)
            valid = np.arange(ws, ws + W) < T
            known = valid & ~((idx >= lo) & (idx < hi)) & ~pending[idx]
            gen_root, gen_rot = yield (root[idx], rot[idx], known, crops[idx],
                                       has_mask[idx] & valid, view[idx], kp[idx],
                                       has_kp[idx] & valid)
            sel = np.arange(lo, hi) - ws
            w = blend_weights(ps if ps == s else lo, pe if pe == e else hi, lo, hi)
            new_root, new_rot = blend(root[lo:hi], rot[lo:hi], gen_root[sel], gen_rot[sel], w)
            root[lo:hi] = new_root
            rot[lo:hi] = _normalize(new_rot)
            pending[lo:hi] = False
    return root, rot


def _as_typed_key(rng):
    """A typed key from None (key 0), a typed key, or raw uint32 key data (`PRNGKey`)."""
    if rng is None:
        return jax.random.key(0)
    rng = jnp.asarray(rng)
    return rng if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key) else jax.random.wrap_key_data(rng)


def regenerate_many(clips, segments, model: InbetweenModel, crops=None, has_mask=None,
                    view=None, config: CorrectConfig | None = None, rng=None, keypoints=None):
    """`regenerate` for many clips at once: the k-th piece of every clip is sampled in one
    batched `sample_windows` call (the batch padded to a power of two so that batch sizes share
    compiles), so a GPU regenerates a dataset in as many sampler calls as its longest clip has
    pieces. Each piece gets the key it gets in `regenerate` (fold_in(rng, piece number)), so a
    clip's result does not depend on the clips beside it.

    Args: lists with one entry per clip (crops, has_mask, view, keypoints: None, or lists whose
    entries may be None), as for `regenerate`. Returns: [Clip] in input order.
    """
    cfg = config or CorrectConfig()
    mc = model.config
    n = len(clips)
    per_clip = {"segments": segments, "crops": crops, "has_mask": has_mask, "view": view,
                "keypoints": keypoints}
    for name, v in per_clip.items():
        if v is not None and len(v) != n:
            raise ValueError(f"regenerate_many: field '{name}': expected one entry per clip "
                             f"({n}), got {len(v)}")
    crops, has_mask, view, keypoints = ([None] * n if v is None else list(v) for v in
                                        (crops, has_mask, view, keypoints))
    conditions = [_clip_inputs(c, mc, crops[i], has_mask[i], view[i], keypoints[i])
                  for i, c in enumerate(clips)]
    rng = _as_typed_key(rng)
    mean, std = jnp.asarray(model.mean), jnp.asarray(model.std)
    gens = [_regeneration(c, segments[i], mc, cfg, conditions[i]) for i, c in enumerate(clips)]
    results: list[Any] = [None] * n
    requests: dict[int, tuple] = {}
    count = [0] * n

    def advance(i, sent=None):
        try:
            requests[i] = gens[i].send(sent)
        except StopIteration as stop:
            requests.pop(i, None)
            results[i] = stop.value

    for i in range(n):
        advance(i)
    while requests:
        order = sorted(requests)
        B = 1 << (len(order) - 1).bit_length()
        rows = [requests[i] for i in order] + [requests[order[0]]] * (B - len(order))
        keys = [jax.random.fold_in(rng, count[i]) for i in order]
        keys += [keys[0]] * (B - len(order))
        batch = [jnp.asarray(np.stack(a)) for a in zip(*rows)]
        gen_root, gen_rot = sample_windows(mc, model.params, mean, std, *batch,
                                           jnp.stack(keys))
        gen_root, gen_rot = np.asarray(gen_root), np.asarray(gen_rot)
        for j, i in enumerate(order):
            count[i] += 1
            advance(i, (gen_root[j], gen_rot[j]))
    return [c.replace(root_pos=results[i][0], local_rot=results[i][1],
                      source=f"inbetween({c.name})") for i, c in enumerate(clips)]


def regenerate(clip, segments, model: InbetweenModel, crops=None, has_mask=None, view=None,
               config: CorrectConfig | None = None, rng=None, keypoints=None):
    """The clip with every segment [(start, end)] regenerated by the in-betweener and blended in.

    Args:
      crops: [T, S, S] cropped masks (`masks.crop_masks`) or None; has_mask: [T] bool;
      view: [T, 3] world viewing directions of the camera (`masks.view_directions`);
      keypoints: [T, 17, 3] COCO-17 detections (u, v, confidence) or None (used when the model
        was trained with the keypoint condition, ignored otherwise).
    """
    return regenerate_many([clip], [segments], model, [crops], [has_mask], [view], config, rng,
                           [keypoints])[0]
