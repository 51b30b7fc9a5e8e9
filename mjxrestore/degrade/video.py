"""Video signals made from a clean motion: a tracking camera, human masks and COCO-17 detections.

These stand in for what a video gives the restoration (the frames themselves are not needed): the
camera orbits the subject while following it, the masks are the silhouettes of the capsule body
(`metrics.body`), the keypoints the projected COCO-17 points with detector noise and misses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjxrestore.degrade.noise import smooth
from mjxrestore.metrics import body, camera, keypoints
from mjxrestore.motion import rotations as R


def camera_path(root_pos, root_rot, fps: float, cfg, rng):
    """A camera orbiting and following the subject.

    The camera stays `camera_distance_m` from the smoothed pelvis track at `camera_height_m`,
    starts in front of the subject (its initial heading, +-30 degrees at random) and sweeps
    `camera_orbit_deg` of azimuth (random direction) over the clip, always looking at the pelvis.
    Returns dict(K [3, 3], R [T, 3, 3], t [T, 3]) world-to-camera (`metrics.camera`).
    """
    T = root_pos.shape[0]
    k_off, k_dir = jax.random.split(rng)
    centre = smooth(root_pos, cfg.camera_follow_seconds * fps)
    offset = jnp.deg2rad(30.0) * jax.random.uniform(k_off, (), minval=-1.0, maxval=1.0)
    az0 = R.heading_angle(root_rot[0]) + offset
    direction = jnp.where(jax.random.bernoulli(k_dir), 1.0, -1.0)
    frac = jnp.arange(T) / max(T - 1, 1)
    az = az0 + direction * jnp.deg2rad(cfg.camera_orbit_deg) * frac
    eye = jnp.stack([centre[:, 0] + cfg.camera_distance_m * jnp.cos(az),
                     centre[:, 1] + cfg.camera_distance_m * jnp.sin(az),
                     jnp.full((T,), cfg.camera_height_m)], axis=-1)
    Rc, t = camera.look_at(eye, centre)
    K = camera.intrinsics(cfg.image_width, cfg.image_height, cfg.fov_deg)
    return dict(K=K, R=Rc, t=t)


def capsule_mask(a, b, radius, K, Rc, t, height: int, width: int, min_depth: float = 0.05,
                 cover_px: float = 0.71):
    """Silhouette [H, W] bool of capsules a, b [K, 3] (world) with radii [K] in one frame.

    Each capsule is drawn as its projected 2D capsule: a pixel belongs to the mask when its centre
    is within the projected radius f r / z (interpolated between the ends) plus `cover_px` of the
    projected axis, i.e. when the silhouette touches the pixel's square (half diagonal 0.71), as a
    segmenter marks boundary pixels. Capsules reaching behind `min_depth` are left out.
    """
    uv, z = camera.project(jnp.concatenate([a, b], 0), K, Rc, t)
    n = a.shape[0]
    ua, ub, za, zb = uv[:n], uv[n:], z[:n], z[n:]
    f = K[0, 0]
    ra = f * radius / jnp.maximum(za, min_depth)
    rb = f * radius / jnp.maximum(zb, min_depth)
    ok = (za > min_depth) & (zb > min_depth)
    jj, ii = jnp.meshgrid(jnp.arange(width, dtype=uv.dtype), jnp.arange(height, dtype=uv.dtype))
    p = jnp.stack([jj, ii], -1)[:, :, None, :]  # [H, W, 1, 2]
    d = ub - ua
    L2 = jnp.sum(d * d, -1)
    s = jnp.clip(jnp.sum((p - ua) * d, -1) / jnp.maximum(L2, 1e-9), 0.0, 1.0)  # [H, W, K]
    dist = jnp.linalg.norm(p - (ua + s[..., None] * d), axis=-1)
    inside = (dist <= ra + s * (rb - ra) + cover_px) & ok
    return jnp.any(inside, axis=-1)


def render_masks(joint_pos, joint_rot, cam, height: int, width: int):
    """Human masks [T, H, W] bool: the capsule body of each frame seen by the camera."""
    caps = body.capsules(joint_pos, joint_rot)
    radius = jnp.asarray(caps.radius, caps.a.dtype)

    def frame(args):
        a, b, Rc, t = args
        return capsule_mask(a, b, radius, cam["K"], Rc, t, height, width)

    return jax.lax.map(frame, (caps.a, caps.b, cam["R"], cam["t"]))


def detect_keypoints(joint_pos, joint_rot, cam, width: int, height: int, noise_px: float,
                     dropout: float, rng, side_swap: float = 0.0):
    """Synthetic 2D detections [T, 17, 3] = (u, v, confidence) of the COCO-17 keypoints.

    Gaussian pixel noise of std `noise_px`; confidence exp(-|e|^2 / (2 (3 noise_px)^2)) falls with
    the error e (1 without noise); a keypoint is missed (u = v = confidence = 0) with probability
    `dropout`, or when it lies behind the camera or outside the image. With probability
    `side_swap` a frame's detections have left and right exchanged (a 2D detector's typical
    confusion, seen from behind or side-on), confidences kept.
    """
    uv, z = keypoints.project_coco(joint_pos, joint_rot, cam["K"], cam["R"], cam["t"])
    k_noise, k_drop = jax.random.split(rng)
    err = noise_px * jax.random.normal(k_noise, uv.shape, uv.dtype)
    conf = jnp.exp(-jnp.sum(err ** 2, -1) / (2.0 * (3.0 * noise_px) ** 2 + 1e-12))
    uv = uv + err
    seen = ((z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] <= width - 0.5)
            & (uv[..., 1] >= -0.5) & (uv[..., 1] <= height - 0.5))
    kept = seen & ~(jax.random.uniform(k_drop, conf.shape) < dropout)
    det = jnp.where(kept[..., None], jnp.concatenate([uv, conf[..., None]], -1), 0.0)
    # Its own key (folded, not split), so the other streams do not change with the option.
    swap = jax.random.uniform(jax.random.fold_in(rng, 1), det.shape[:-2]) < side_swap
    return jnp.where(swap[..., None, None], det[..., keypoints.COCO17_FLIP, :], det)
