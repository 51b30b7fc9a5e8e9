"""The mask encoder's input: the human mask cropped to its bounding square and resized to S x S.

Video masks (`crop_masks`) and training masks rendered from a motion (`render_crops`) go through the
same crop: the square of side max(w, h) * (1 + margin) centred on the silhouette's bounding box
(edges of its pixels), sampled at S x S. Training renders the capsule body (the silhouette renderer
of `degrade.video`) straight into that square through shifted, scaled intrinsics, which is the same
image as rendering the full frame and cropping, without paying for the full frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.degrade.video import capsule_mask
from mjxrestore.metrics import body, camera


def crop_masks(masks, size: int, margin: float, supersample: int = 2):
    """Crops [T, S, S] float32 in {0, 1} and has_mask [T] bool of video masks [T, H, W] bool.

    Each crop pixel is the majority of `supersample`^2 nearest-neighbour samples inside it; an
    empty frame gives a zero crop and has_mask False.
    """
    masks = np.asarray(masks, bool)
    T, H, W = masks.shape
    out = np.zeros((T, size, size), np.float32)
    has = masks.reshape(T, -1).any(axis=1)
    sub = (np.arange(size * supersample) + 0.5) / supersample  # crop pixel units
    for k in np.nonzero(has)[0]:
        rows = np.nonzero(masks[k].any(axis=1))[0]
        cols = np.nonzero(masks[k].any(axis=0))[0]
        top, bottom = rows[0] - 0.5, rows[-1] + 0.5
        left, right = cols[0] - 0.5, cols[-1] + 0.5
        side = max(bottom - top, right - left) * (1.0 + margin)
        cu, cv = 0.5 * (left + right), 0.5 * (top + bottom)
        u = cu - 0.5 * side + sub * side / size
        v = cv - 0.5 * side + sub * side / size
        j = np.round(u).astype(int)
        i = np.round(v).astype(int)
        okj, oki = (j >= 0) & (j < W), (i >= 0) & (i < H)
        samp = masks[k][np.clip(i, 0, H - 1)[:, None], np.clip(j, 0, W - 1)[None, :]]
        samp &= oki[:, None] & okj[None, :]
        frac = samp.reshape(size, supersample, size, supersample).mean(axis=(1, 3))
        out[k] = (frac >= 0.5).astype(np.float32)
    return out, has


def crop_intrinsics(K, box, size: int, margin: float):
    """Intrinsics [3, 3] that map the crop square of pixel box (left, top, right, bottom) (pixel
    edges) onto an S x S image with pixel centres at integers."""
    left, top, right, bottom = box[0], box[1], box[2], box[3]
    side = jnp.maximum(jnp.maximum(right - left, bottom - top), 1e-3) * (1.0 + margin)
    s = size / side
    L = 0.5 * (left + right) - 0.5 * side
    Tp = 0.5 * (top + bottom) - 0.5 * side
    A = jnp.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    A = A.at[0, 0].set(s).at[1, 1].set(s).at[0, 2].set(-L * s - 0.5).at[1, 2].set(-Tp * s - 0.5)
    return A @ K


# A video mask marks every pixel the silhouette touches (`degrade.video.capsule_mask`): its
# outline is this many pixels outside the projected body.
COVER_PX = 0.71


def silhouette_box(a, b, radius, K, Rc, t, min_depth: float = 0.05):
    """Pixel box (left, top, right, bottom) [4] of the projected capsules a, b [K, 3] (world),
    widened by COVER_PX like a video mask's bounding box."""
    uv, z = camera.project(jnp.concatenate([a, b], 0), K, Rc, t)
    r = K[0, 0] * jnp.concatenate([radius, radius]) / jnp.maximum(z, min_depth) + COVER_PX
    lo = jnp.min(uv - r[:, None], axis=0)
    hi = jnp.max(uv + r[:, None], axis=0)
    return jnp.stack([lo[0], lo[1], hi[0], hi[1]])


def render_crops(joint_pos, joint_rot, K, Rc, t, size: int, margin: float):
    """Cropped silhouettes [T, S, S] float32 of the capsule body of joint_pos [T, 24, 3],
    joint_rot [T, 24, 4], camera K [3, 3], Rc [T, 3, 3], t [T, 3] (vmapped over frames)."""
    caps = body.capsules(joint_pos, joint_rot)
    radius = jnp.asarray(caps.radius, caps.a.dtype)

    def frame(a, b, R1, t1):
        Kc = crop_intrinsics(K, silhouette_box(a, b, radius, K, R1, t1), size, margin)
        # The video mask's COVER_PX outline, in crop pixels; a crop pixel is then on when its
        # centre is inside, i.e. about half of it is covered (the majority rule of crop_masks).
        cover = COVER_PX * Kc[0, 0] / K[0, 0]
        return capsule_mask(a, b, radius, Kc, R1, t1, size, size, cover_px=cover)

    return jax.vmap(frame)(caps.a, caps.b, Rc, t).astype(jnp.float32)


def view_directions(Rc):
    """The camera's optical axis in world coordinates [T, 3] (third row of R world-to-camera);
    numpy in, numpy out (no per-length compile on the host path), else jnp."""
    if isinstance(Rc, np.ndarray):
        return Rc[..., 2, :]
    return jnp.asarray(Rc)[..., 2, :]
