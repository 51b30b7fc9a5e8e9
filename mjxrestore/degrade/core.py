"""`degrade(clip, config, rng)`: a clean motion turned into what a video-capture tool would output.

Flaws, in order: flawed-frame bursts (`bursts`), high-frequency jitter of every joint rotation
(axis-angle noise right-multiplied onto the local rotation) and of the root, a slow drift of the
root along the camera ray (depth ambiguity), a slow vertical offset (floating / ground penetration)
and foot skating (the root slides while a foot of the clean clip is planted). Each flaw has its own
random stream, so changing one setting never changes the others' noise, and every flaw but the
bursts acts the same on every frame: frames outside bursts do not depend on the burst settings.
The video signals (camera, masks, keypoints) are made from the clean clip.
"""

from __future__ import annotations

import functools
import types

import jax
import jax.numpy as jnp

from mjxrestore.degrade import bursts as B
from mjxrestore.degrade import video
from mjxrestore.degrade.config import DegradeConfig
from mjxrestore.degrade.noise import correlated_noise
from mjxrestore.metrics import body
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import forward_kinematics

_STREAMS = ("camera", "keypoints", "bursts", "rot_jitter", "root_jitter", "depth", "vertical",
            "skate")


def planted(joint_pos, fps: float, height: float):
    """[T] bool: a sole point is within `height` of the clip's lowest sole height and moves
    horizontally slower than 1 m/s (a foot standing on the ground)."""
    soles = body.sole_points(joint_pos)  # [T, 4, 3]
    h = soles[..., 2] - jnp.min(soles[..., 2])
    v = jnp.linalg.norm(jnp.diff(soles[..., :2], axis=0), axis=-1) * fps
    v = jnp.concatenate([v, v[-1:]], 0)
    return jnp.any((h < height) & (v < 1.0), axis=-1)


def skate_slide(step, contact, fps: float, leak_seconds):
    """Horizontal root offset [T, 2] of foot skating: while a foot is planted at frame t the offset
    moves by step[t] (seen from frame t + 1 on), and the offset made so far decays with time
    constant `leak_seconds` (0: no decay), so that it stays bounded on long clips (a plain sum of
    slowly varying velocities is a random walk that drifts without bound). Outside contact the
    offset is held: the root moves only while the clean clip has a planted foot."""
    leak = jnp.asarray(leak_seconds, jnp.float32)
    decay = jnp.where(leak > 0, jnp.exp(-1.0 / jnp.maximum(leak * fps, 1e-6)), 1.0)

    def advance(offset, x):
        s, c = x
        return jnp.where(c, offset * decay + s, offset), offset

    _, slide = jax.lax.scan(advance, jnp.zeros(step.shape[1:], step.dtype), (step, contact))
    return slide


@functools.partial(jax.jit, static_argnames=("fps", "static"))
def degrade_arrays(root_pos, local_rot, rng, params, fps: float, static):
    """Array core of `degrade`, jitted: (root_pos [T,3], local_rot [T,24,4], info).

    `static, params = config.split()`: only `static` (kernel lengths, image size) and the shapes
    recompile; `params` (amplitudes, rates, camera) are traced.
    """
    cfg = types.SimpleNamespace(**dict(static), **params)
    T = root_pos.shape[0]
    keys = dict(zip(_STREAMS, jax.random.split(rng, len(_STREAMS))))
    a = cfg.strength
    pos, rot = forward_kinematics(root_pos, local_rot)

    cam = video.camera_path(root_pos, local_rot[:, 0], fps, cfg, keys["camera"])
    masks = video.render_masks(pos, rot, cam, cfg.image_height, cfg.image_width)
    kps = video.detect_keypoints(pos, rot, cam, cfg.image_width, cfg.image_height,
                                 a * cfg.kp_noise_px, jnp.minimum(a * cfg.kp_dropout, 1.0),
                                 keys["keypoints"], jnp.minimum(a * cfg.kp_side_swap, 1.0))

    schedule = B.sample_bursts(keys["bursts"], T, fps, cfg)
    root, local = B.apply_bursts(root_pos, local_rot, schedule, cfg)

    rot_noise = correlated_noise(keys["rot_jitter"], T, (24, 3), cfg.jitter_frames)
    local = R.quat_normalize(R.quat_mul(local, R.axis_angle_to_quat(
        (a * jnp.deg2rad(cfg.rot_jitter_deg)) * rot_noise)))
    root = root + a * cfg.root_jitter_m * correlated_noise(keys["root_jitter"], T, (3,),
                                                           cfg.jitter_frames)
    slow = cfg.drift_seconds * fps
    eye = -jnp.einsum("tji,tj->ti", cam["R"], cam["t"])  # camera centres
    ray = root_pos - eye
    ray = ray / jnp.maximum(jnp.linalg.norm(ray, axis=-1, keepdims=True), 1e-9)
    root = root + (a * cfg.depth_drift_m) * correlated_noise(keys["depth"], T, (1,), slow) * ray
    vertical = (a * cfg.vertical_offset_m) * correlated_noise(keys["vertical"], T, (1,), slow)
    root = root + vertical * jnp.array([0.0, 0.0, 1.0])
    contact = planted(pos, fps, cfg.contact_height_m)
    velocity = (a * cfg.skate_speed) * correlated_noise(keys["skate"], T, (2,), slow)
    slide = skate_slide(velocity / fps, contact, fps, cfg.skate_leak_seconds)
    root = root + jnp.concatenate([slide, jnp.zeros((T, 1))], -1)

    info = dict(flawed=schedule["kind"] != B.NO_BURST, burst_kind=schedule["kind"],
                burst_side=schedule["side"], masks=masks, keypoints=kps, cam_K=cam["K"],
                cam_R=cam["R"], cam_t=cam["t"], contact=contact, vertical_offset=vertical[:, 0])
    return root, local, info


def degrade(clip: Clip, config: DegradeConfig | None = None, rng=None):
    """Degrade a clean clip like a monocular video-capture tool would.

    Args:
      clip: the clean motion.
      config: `DegradeConfig` (default: `preset("default")`).
      rng: a `jax.random` key (default: key 0); the same key gives the same output.
    Returns:
      (degraded Clip carrying the camera as extras cam_K [3,3], cam_R [T,3,3], cam_t [T,3],
       info dict: flawed [T] bool (frames of a burst), burst_kind [T] (index into
       bursts.BURST_KINDS, -1 outside), burst_side [T], masks [T,H,W] bool, keypoints [T,17,3]
       (u, v, confidence), cam_K/cam_R/cam_t, contact [T] (planted foot in the clean clip),
       vertical_offset [T] m). Arrays in info are JAX arrays.
    Example:
      bad, info = degrade(clip, preset("hard"), jax.random.key(1))
    """
    cfg = config if config is not None else DegradeConfig()
    if not isinstance(cfg, DegradeConfig):
        raise ValueError(f"degrade: config must be a DegradeConfig, got {type(cfg).__name__}")
    rng = jax.random.key(0) if rng is None else rng
    static, params = cfg.split()
    root, local, info = degrade_arrays(jnp.asarray(clip.root_pos), jnp.asarray(clip.local_rot),
                                       rng, params, float(clip.fps), static)
    extras = dict(clip.extras)
    extras.update(cam_K=info["cam_K"], cam_R=info["cam_R"], cam_t=info["cam_t"])
    out = clip.replace(source=f"degrade({clip.name})", root_pos=root, local_rot=local,
                       extras=extras, meta={"degraded": 1, "degrade_strength": cfg.strength})
    return out, info
