"""The video signals the correction reads: human masks, COCO-17 2D keypoints and the camera.

Accepted layouts (every reader also takes the array itself instead of a path):

Masks [T, H, W] bool
  - a folder of per-frame images (.png, .jpg, .bmp), as segmentation tools such as SAM write them,
    one file per frame in natural filename order (frame_2 before frame_10); a pixel is human when
    its grey value (Pillow "L") exceeds 127, or for palette / 1-bit images when it is non-zero;
  - an .npz with key `masks` (or a single array) [T, H, W]: bool, integers (non-zero = human) or
    floats (> 0.5 = human).
Keypoints [T, 17, 3] (u, v, confidence), COCO-17 order (`metrics.keypoints.COCO17_NAMES`), pixels
  - an .npz with key `keypoints` (or a single array) [T, 17, 3];
  - COCO-style JSON: a list with one entry per frame, each entry a dict with "keypoints" (51 numbers
    x1, y1, v1, ...) or the 51 numbers themselves or null (nothing detected); or detector results
    (a list of dicts with "image_id", "keypoints", optional "score"; the best-scoring person of each
    image is kept, image ids sorted give the frame order, missing images are frames without
    keypoints); or a dict with "annotations" of that kind. COCO visibility flags 0/1/2 work as
    confidences.
Camera (OpenCV, `metrics.camera`: x_c = R X + t world-to-camera)
  - .npz or .json with `K` [3, 3] (or `fx`, `fy`, `cx`, `cy`), `R` [T, 3, 3] or [3, 3] and `t`
    [T, 3] or [3] (aliases cam_K, cam_R, cam_t), optional `width`, `height` of the image;
  - `in_camera: true` (or no R/t) for a clip expressed in the camera's own frame, as GVHMR's
    in-camera parameters are: the identity extrinsic of that camera, written in our axes (the
    fixed axis change `formats.smpl.CAMERA_TO_WORLD`, t = 0);
  - the clip's own extras cam_K, cam_R, cam_t (`camera_from_clip`).
Frame counts and image sizes are checked against the clip; errors name file and field.
"""

from __future__ import annotations

import json
import os
import re
from typing import NamedTuple

import numpy as np
from PIL import Image

from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.formats.smpl import CAMERA_TO_WORLD

NUM_COCO = 17
_IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class Camera(NamedTuple):
    """A pinhole camera per frame. K [3, 3], R [T, 3, 3], t [T, 3] world-to-camera; width/height
    of the image in pixels (0 when unknown)."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int = 0
    height: int = 0


def _fail(source, field, msg):
    raise ClipError(f"{source}: field '{field}': {msg}")


def _natural_key(name: str):
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def _read_json(source: str, field: str):
    """The parsed JSON file `source`; a syntax error names the file and the input it was for."""
    try:
        with open(source) as f:
            return json.load(f)
    except ValueError as e:
        raise ClipError(f"{source}: field '{field}': invalid JSON: {e}") from e


def _npz_array(path: str, key: str) -> np.ndarray:
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - re-raised with the file named
        raise ClipError(f"{path}: cannot read as npz: {e}") from e
    with data:
        keys = list(data.keys())
        if key in keys:
            return np.asarray(data[key])
        if len(keys) == 1:
            return np.asarray(data[keys[0]])
        _fail(path, key, f"missing key (file has {sorted(keys)})")


def _check_frames(source, field, n, num_frames):
    if num_frames is not None and n != num_frames:
        _fail(source, field, f"has {n} frames but the clip has {num_frames}")


# --- masks ------------------------------------------------------------------------------------


def _read_image_mask(path: str) -> np.ndarray:
    try:
        with Image.open(path) as im:
            if im.mode in ("1", "P", "I", "I;16"):
                return np.asarray(im) != 0
            return np.asarray(im.convert("L")) > 127
    except OSError as e:
        raise ClipError(f"{path}: field 'mask': cannot read image: {e}") from e


def load_masks(masks, num_frames: int | None = None, size: tuple[int, int] | None = None,
               source: str = "<masks>") -> np.ndarray:
    """Human masks [T, H, W] bool from a folder of images, an npz, or an array.

    Args:
      masks: folder path, .npz path, or array [T, H, W].
      num_frames: the clip's T (checked when given).
      size: (height, width) the masks must have (e.g. the camera's image), checked when given.
      source: what errors about an array name (a path names itself).
    """
    if isinstance(masks, (str, os.PathLike)):
        source = os.fspath(masks)
        if os.path.isdir(source):
            files = sorted((f for f in os.listdir(source) if f.lower().endswith(_IMAGE_EXT)),
                           key=_natural_key)
            if not files:
                _fail(source, "masks", f"folder has no mask images ({', '.join(_IMAGE_EXT)})")
            frames = []
            for f in files:
                m = _read_image_mask(os.path.join(source, f))
                if frames and m.shape != frames[0].shape:
                    _fail(os.path.join(source, f), "mask", f"image is {m.shape[1]}x{m.shape[0]} "
                          f"but {files[0]} is {frames[0].shape[1]}x{frames[0].shape[0]} (W x H)")
                frames.append(m)
            arr = np.stack(frames)
        elif os.path.isfile(source):
            arr = _npz_array(source, "masks")
        else:
            raise ClipError(f"{source}: no such file or folder (masks)")
    else:
        arr = np.asarray(masks)
    if arr.ndim != 3:
        _fail(source, "masks", f"expected shape [T, H, W], got {list(arr.shape)}")
    if arr.dtype == bool:
        out = arr
    elif arr.dtype.kind in "iu":
        out = arr != 0
    elif arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)):
            _fail(source, "masks", "contains NaN/inf")
        out = arr > 0.5
    else:
        _fail(source, "masks", f"expected bool, integer or float values, got dtype {arr.dtype}")
    _check_frames(source, "masks", out.shape[0], num_frames)
    if size is not None and tuple(size) != tuple(out.shape[1:]) and all(size):
        _fail(source, "masks", f"masks are {out.shape[2]}x{out.shape[1]} pixels (W x H) but the "
              f"camera image is {size[1]}x{size[0]}")
    return out


# --- keypoints --------------------------------------------------------------------------------


def _kp_entry(e, source, i) -> np.ndarray:
    if e is None:
        return np.zeros((NUM_COCO, 3))
    if isinstance(e, dict):
        if "keypoints" not in e:
            _fail(source, f"[{i}].keypoints", "missing key")
        e = e["keypoints"]
    a = np.asarray(e, dtype=np.float64)
    if a.size != NUM_COCO * 3:
        _fail(source, f"[{i}].keypoints", f"expected {NUM_COCO * 3} numbers (COCO-17 x, y, v), "
              f"got {a.size}")
    return a.reshape(NUM_COCO, 3)


def _kp_from_json(data, source) -> tuple[np.ndarray, bool]:
    """(keypoints [T, 17, 3], whether the file holds detector results keyed by image id)."""
    if isinstance(data, dict):
        if "annotations" not in data:
            _fail(source, "annotations", "a JSON object must hold COCO 'annotations'")
        data = data["annotations"]
    if not isinstance(data, list):
        _fail(source, "keypoints", "expected a list with one entry per frame")
    if data and all(isinstance(e, dict) and "image_id" in e for e in data):
        best: dict = {}
        for i, e in enumerate(data):
            score = float(e.get("score", 1.0))
            key = e["image_id"]
            if key not in best or score > best[key][0]:
                best[key] = (score, _kp_entry(e, source, i))
        ids = sorted(best)
        if not all(isinstance(k, int) for k in ids):
            return np.stack([best[k][1] for k in ids]), True
        first = min(0, ids[0])
        out = np.zeros((ids[-1] - first + 1, NUM_COCO, 3))
        for k in ids:
            out[k - first] = best[k][1]
        return out, True
    if not data:
        return np.zeros((0, NUM_COCO, 3)), False
    return np.stack([_kp_entry(e, source, i) for i, e in enumerate(data)]), False


def load_keypoints(keypoints, num_frames: int | None = None) -> np.ndarray:
    """COCO-17 keypoints [T, 17, 3] (u, v, confidence) from npz, COCO-style JSON or an array.

    For detector results keyed by integer image ids, frame t is image id t (ids start at 0, or at
    the smallest id when negative); images after the last detection are frames without keypoints.
    """
    source, results = "<keypoints>", False
    if isinstance(keypoints, (str, os.PathLike)):
        source = os.fspath(keypoints)
        if not os.path.isfile(source):
            raise ClipError(f"{source}: no such file (keypoints)")
        if source.lower().endswith(".json"):
            arr, results = _kp_from_json(_read_json(source, "keypoints"), source)
        else:
            arr = _npz_array(source, "keypoints")
    else:
        arr = np.asarray(keypoints)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_COCO, 3):
        _fail(source, "keypoints", f"expected shape [T, 17, 3] (COCO-17 u, v, confidence), got "
              f"{list(arr.shape)}")
    arr = arr.astype(np.float32)
    if not np.all(np.isfinite(arr)):
        _fail(source, "keypoints", "contains NaN/inf")
    if np.any(arr[..., 2] < 0):
        _fail(source, "keypoints", "confidences (third value) must be >= 0")
    if results and num_frames is not None and arr.shape[0] < num_frames:
        arr = np.concatenate([arr, np.zeros((num_frames - arr.shape[0], NUM_COCO, 3), np.float32)])
    _check_frames(source, "keypoints", arr.shape[0], num_frames)
    return arr


# --- camera -----------------------------------------------------------------------------------


def in_camera_extrinsics(num_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(R [T, 3, 3], t [T, 3]) of a clip given in the camera's own frame (GVHMR in-camera): the
    identity extrinsic of OpenCV axes, written for our world axes (x_c = CAMERA_TO_WORLD^T X)."""
    return (np.tile(CAMERA_TO_WORLD.T, (num_frames, 1, 1)).astype(np.float32),
            np.zeros((num_frames, 3), np.float32))


def _get(data, names):
    for n in names:
        if n in data and data[n] is not None:
            return np.asarray(data[n], dtype=np.float64), n
    return None, names[0]


def make_camera(data, num_frames: int | None, source: str = "<camera>") -> Camera:
    """A `Camera` from a mapping (keys as in the module docstring), validated."""
    K, kname = _get(data, ("K", "cam_K", "intrinsics"))
    if K is None and all(k in data for k in ("fx", "fy", "cx", "cy")):
        K = np.array([[float(data["fx"]), 0.0, float(data["cx"])],
                      [0.0, float(data["fy"]), float(data["cy"])], [0.0, 0.0, 1.0]])
    if K is None:
        _fail(source, "K", "missing intrinsics (K [3, 3] or fx, fy, cx, cy)")
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        _fail(source, kname, f"expected a finite [3, 3] intrinsics matrix with fx, fy > 0, got "
              f"shape {list(K.shape)}")
    Rm, rname = _get(data, ("R", "cam_R"))
    t, tname = _get(data, ("t", "cam_t", "T"))
    in_cam = bool(np.asarray(data.get("in_camera", False)))
    if in_cam or (Rm is None and t is None):
        if num_frames is None:
            _fail(source, "in_camera", "needs the clip's frame count")
        Rm, t = in_camera_extrinsics(num_frames)
    if Rm is None or t is None:
        _fail(source, rname if Rm is None else tname, "missing extrinsics (give both R and t, or "
              "in_camera: true)")
    T = num_frames if num_frames is not None else (Rm.shape[0] if Rm.ndim == 3 else
                                                   t.shape[0] if t.ndim == 2 else 1)
    if Rm.shape == (3, 3):
        Rm = np.tile(Rm, (T, 1, 1))
    if t.shape == (3,):
        t = np.tile(t, (T, 1))
    if Rm.ndim != 3 or Rm.shape[1:] != (3, 3):
        _fail(source, rname, f"expected [T, 3, 3] or [3, 3], got {list(Rm.shape)}")
    if t.ndim != 2 or t.shape[1] != 3:
        _fail(source, tname, f"expected [T, 3] or [3], got {list(t.shape)}")
    _check_frames(source, rname, Rm.shape[0], T)
    _check_frames(source, tname, t.shape[0], T)
    if not (np.all(np.isfinite(Rm)) and np.all(np.isfinite(t))):
        _fail(source, rname, "extrinsics contain NaN/inf")
    ortho = np.abs(np.einsum("tij,tkj->tik", Rm, Rm) - np.eye(3)).max()
    if ortho > 1e-3 or np.any(np.linalg.det(Rm) < 0):
        _fail(source, rname, f"expected rotation matrices (orthonormal, det +1); deviation "
              f"{ortho:.3g}")
    w = int(np.asarray(data.get("width", 0)))
    h = int(np.asarray(data.get("height", 0)))
    return Camera(K.astype(np.float32), Rm.astype(np.float32), t.astype(np.float32), w, h)


def load_camera(camera, num_frames: int | None = None) -> Camera:
    """A `Camera` from an .npz / .json path, a mapping, or a `Camera` (re-validated)."""
    if isinstance(camera, Camera):
        return make_camera(camera._asdict(), num_frames, "<camera>")
    if isinstance(camera, dict):
        return make_camera(camera, num_frames, "<camera>")
    source = os.fspath(camera)
    if not os.path.isfile(source):
        raise ClipError(f"{source}: no such file (camera)")
    if source.lower().endswith(".json"):
        data = _read_json(source, "camera")
        if not isinstance(data, dict):
            _fail(source, "camera", "expected a JSON object with K, R, t")
    else:
        try:
            with np.load(source, allow_pickle=False) as z:
                data = {k: np.asarray(z[k]) for k in z.keys()}
        except Exception as e:  # noqa: BLE001 - re-raised with the file named
            raise ClipError(f"{source}: cannot read as npz: {e}") from e
    return make_camera(data, num_frames, source)


def camera_from_clip(clip) -> Camera | None:
    """The camera a clip carries as extras (cam_K, cam_R, cam_t), or None."""
    if "cam_K" not in clip.extras:
        return None
    data = {k: np.asarray(clip.extras[k]) for k in ("cam_K", "cam_R", "cam_t") if k in clip.extras}
    return make_camera(data, clip.num_frames, f"{clip.name} (extras)")
