"""`load_clip`: one entry point for every supported motion format, chosen by content and extension.

| format      | files                         | reader                                        |
|-------------|-------------------------------|-----------------------------------------------|
| `clip`      | `.npz` written by `Clip.save` | `Clip.load`                                   |
| `amass`     | AMASS `.npz` (poses, trans)   | `formats.smpl.load_amass`                     |
| `gvhmr`     | `.pt` / `.npz` / `.pkl` with `smpl_params_global` | `formats.smpl.load_gvhmr` |
| `tram`      | `.npy` / `.npz` / `.pkl` with TRAM's SMPL keys | `formats.smpl.load_tram`     |
| `bvh`       | `.bvh` (CMU, Mixamo, LAFAN, SMPL-24 rigs; YAML map) | `formats.bvh.load_bvh`  |
| `deepmimic` | DeepMimic `.txt` / `.json` (`Frames`) | `formats.deepmimic.load_deepmimic`    |
"""

from __future__ import annotations

import importlib
import inspect
import json
import logging
import os
import pickle
import zipfile

import numpy as np

from mjxrestore.humanoid.skeleton import PARENTS, REST_OFFSETS
from mjxrestore.motion.clip import Clip, ClipError

log = logging.getLogger(__name__)

FORMATS = ("clip", "amass", "gvhmr", "tram", "bvh", "deepmimic")

_READERS = {
    "clip": ("mjxrestore.motion.clip", None),
    "amass": ("mjxrestore.motion.formats.smpl", "load_amass"),
    "gvhmr": ("mjxrestore.motion.formats.smpl", "load_gvhmr"),
    "tram": ("mjxrestore.motion.formats.smpl", "load_tram"),
    "bvh": ("mjxrestore.motion.formats.bvh", "load_bvh"),
    "deepmimic": ("mjxrestore.motion.formats.deepmimic", "load_deepmimic"),
}

_GVHMR_KEYS = {"smpl_params_global", "smpl_params_incam"}
_TRAM_KEYS = {"pred_rotmat", "pred_trans", "pred_pose"}


def _keys_format(keys, path) -> str:
    keys = set(keys)
    if "format" in keys:
        return "clip"
    if keys & _GVHMR_KEYS:
        return "gvhmr"
    if keys & _TRAM_KEYS:
        return "tram"
    if "poses" in keys and "trans" in keys:
        return "amass"
    raise ClipError(f"{path}: cannot tell the motion format from its keys {sorted(keys)}; "
                    f"expected an mjxrestore clip ('format'), AMASS ('poses', 'trans'), GVHMR "
                    f"('smpl_params_global') or TRAM ('pred_rotmat', 'pred_trans'); or pass "
                    f"format=... (one of {', '.join(FORMATS)})")


def detect_format(path: str | os.PathLike) -> str:
    """The format of a motion file, from its extension and, where that is ambiguous, its keys."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ClipError(f"{path}: no such file")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".bvh":
        return "bvh"
    if ext in (".txt", ".json"):
        try:
            with open(path) as f:
                head = json.load(f)
        except (OSError, ValueError) as e:
            raise ClipError(f"{path}: not a DeepMimic motion (JSON with 'Frames'): {e}") from None
        if isinstance(head, dict) and "Frames" in head:
            return "deepmimic"
        raise ClipError(f"{path}: JSON without a 'Frames' key is not a known motion format")
    if ext == ".npz":
        try:
            with zipfile.ZipFile(path) as z:
                keys = [n[:-4] if n.endswith(".npy") else n for n in z.namelist()]
        except zipfile.BadZipFile as e:
            raise ClipError(f"{path}: not a valid npz file: {e}") from None
        return _keys_format(keys, path)
    if ext == ".pt":
        return "gvhmr"
    if ext == ".npy":  # TRAM writes hps_track_*.npy: a saved dict
        try:
            data = np.load(path, allow_pickle=True)
            data = data.item() if data.dtype == object and data.shape == () else None
        except Exception as e:  # noqa: BLE001 - re-raised with the file named
            raise ClipError(f"{path}: cannot read as npy: {e}") from None
        if not isinstance(data, dict):
            raise ClipError(f"{path}: expected a saved dict of arrays (TRAM's hps_track_*.npy)")
        return _keys_format(data.keys(), path)
    if ext in (".pkl", ".pickle"):
        try:
            with open(path, "rb") as f:
                data = pickle.load(f)
        except Exception as e:  # noqa: BLE001 - re-raised with the file named
            raise ClipError(f"{path}: cannot unpickle: {e}") from None
        if not isinstance(data, dict):
            raise ClipError(f"{path}: expected a pickled dict of arrays, got {type(data).__name__}")
        return _keys_format(data.keys(), path)
    raise ClipError(f"{path}: unknown motion file extension '{ext}' (supported: .npz, .npy, .pt, "
                    f".pkl, .bvh, .txt/.json for DeepMimic)")


def load_clip(path: str | os.PathLike, format: str | None = None, fps: float | None = None,
              ground_align: bool = False, **fmt) -> Clip:
    """Load a motion file of any supported format as a SMPL-24 `Clip`.

    Args:
      path: the file.
      format: one of FORMATS; detected from the file when None.
      fps: resample to this rate (None or 0 keeps the file's rate).
      ground_align: shift vertically so that the soles touch the floor at contact.
      **fmt: passed to the format's reader (e.g. `rig_map=` for BVH, `which="incam"` for GVHMR).
    Returns:
      the clip, with meta `source` (the path) and `source_format`.

    Example:
      >>> clip = mjxrestore.load_clip("walk.bvh", fps=30)
    """
    path = os.fspath(path)
    fmt_name = format or detect_format(path)
    if fmt_name not in _READERS:
        raise ClipError(f"{path}: unknown format '{fmt_name}' (supported: {', '.join(FORMATS)})")
    module, func = _READERS[fmt_name]
    if fmt_name == "clip":
        if fmt:
            raise ClipError(f"{path}: options {sorted(fmt)} do not apply to mjxrestore clip files")
        clip = Clip.load(path)
    else:
        reader = getattr(importlib.import_module(module), func)
        if fmt.get("check") is False and "check" not in inspect.signature(reader).parameters:
            fmt = {k: v for k, v in fmt.items() if k != "check"}  # a format with no check to skip
        if fps:  # readers resample themselves (once, before their own ground alignment)
            fmt = {**fmt, "fps": fps}
        clip = reader(path, **fmt)
    log.debug(f"{path}: read as {fmt_name}: {clip.num_frames} frames at {clip.fps:g} fps")
    # local: `import mjxrestore` imports this module, and processing imports jaxlie and with it
    # Flax (0.3 s, +15 % on its import time); the readers import it anyway
    from mjxrestore.motion import processing

    if fps and abs(clip.fps - fps) > 1e-9:
        clip = processing.resample(clip, fps)
    if ground_align:
        clip = processing.ground_align(clip)
    meta = dict(clip.meta)
    meta.setdefault("name", os.path.splitext(os.path.basename(path))[0])
    meta.setdefault("source", path)
    meta["source_format"] = fmt_name
    return clip.replace(meta=meta, source=path)


def clip_summary(clip: Clip) -> dict:
    """What `mjxrestore info` prints: sizes, root path length, lowest sole height, finiteness,
    and the spans the floor cannot carry (`motion.support`)."""
    # local: import time, as in `load_clip`
    from mjxrestore.motion.processing import lowest_sole_height, np_joint_positions
    from mjxrestore.motion.support import in_seconds, off_floor_spans

    pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot), REST_OFFSETS)
    root = np.asarray(clip.root_pos)
    path_len = float(np.linalg.norm(np.diff(root[:, :2], axis=0), axis=-1).sum())
    sole = np.asarray(lowest_sole_height(pos))
    bones = np.linalg.norm(pos[:, 1:] - pos[:, list(PARENTS[1:])], axis=-1)
    return {
        "name": clip.name,
        "source_format": clip.meta.get("source_format", "clip"),
        "fps": clip.fps,
        "frames": clip.num_frames,
        "duration_s": clip.duration,
        "joints": len(clip.joint_names),
        "root_path_length_m": path_len,
        "root_height_range_m": [float(root[:, 2].min()), float(root[:, 2].max())],
        "min_foot_height_m": float(sole.min()),
        "bone_length_spread_m": float((bones.max(axis=0) - bones.min(axis=0)).max()),
        "finite": bool(np.isfinite(pos).all() and np.isfinite(np.asarray(clip.local_rot)).all()),
        "elevated_spans_s": in_seconds(off_floor_spans(pos[..., 2].min(axis=-1), clip.fps),
                                       clip.fps),
    }

