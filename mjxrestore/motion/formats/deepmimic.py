"""DeepMimic humanoid3d motion files (.txt JSON with "Loop" and "Frames") as SMPL-24 clips.

Each frame row is [duration, root position (3), root quaternion (4), chest, neck, right hip (4 each),
right knee (1 angle), right ankle (4), right shoulder (4), right elbow (1), left hip (4), left knee (1),
left ankle (4), left shoulder (4), left elbow (1)]: 44 numbers, quaternions w first, y up, metres. The
character faces +x with its right side at +z and its arms hanging down in the rest pose; knees and
elbows are hinges about the character's local z axis. The duration of a row is the time to the next
row, and differs between clips (0.0625 s in the backflip), so clips are resampled to a fixed rate.

The rest skeleton below is the humanoid3d character of DeepMimic (`data/characters/humanoid3d.txt`):
joint attachment points relative to the parent joint, metres. It has no toes; a virtual toe point
ahead of each ankle lets the retargeter align the flat DeepMimic foot box with SMPL's flat rest foot
(its direction is SMPL's ankle -> toe rest direction, so the foot alignment is the identity).
"""

from __future__ import annotations

import json
import os

import numpy as np

from mjxrestore.motion import plausibility
from mjxrestore.motion import retarget as RT
from mjxrestore.motion import rig as RIG
from mjxrestore.motion.clip import Clip, ClipError

# (name, parent, offset from the parent in DeepMimic's frame: x forward, y up, z to the right).
_JOINTS = (
    ("root", None, (0.0, 0.0, 0.0)),
    ("chest", "root", (0.0, 0.236151, 0.0)),
    ("neck", "chest", (0.0, 0.223894, 0.0)),
    ("right_hip", "root", (0.0, 0.0, 0.084887)),
    ("right_knee", "right_hip", (0.0, -0.421546, 0.0)),
    ("right_ankle", "right_knee", (0.0, -0.409870, 0.0)),
    ("right_toe", "right_ankle", (0.12, -0.055, 0.02)),
    ("right_shoulder", "chest", (-0.02405, 0.24350, 0.18311)),
    ("right_elbow", "right_shoulder", (0.0, -0.274788, 0.0)),
    ("right_wrist", "right_elbow", (0.0, -0.258947, 0.0)),
    ("left_hip", "root", (0.0, 0.0, -0.084887)),
    ("left_knee", "left_hip", (0.0, -0.421546, 0.0)),
    ("left_ankle", "left_knee", (0.0, -0.409870, 0.0)),
    ("left_toe", "left_ankle", (0.12, -0.055, -0.02)),
    ("left_shoulder", "chest", (-0.02405, 0.24350, -0.18311)),
    ("left_elbow", "left_shoulder", (0.0, -0.274788, 0.0)),
    ("left_wrist", "left_elbow", (0.0, -0.258947, 0.0)),
)
_NAMES = tuple(j[0] for j in _JOINTS)
RIG = RIG.SourceRig(_NAMES, tuple(-1 if p is None else _NAMES.index(p) for _, p, _ in _JOINTS),
                   np.array([o for _, _, o in _JOINTS]), source="DeepMimic humanoid3d")

# The frame row, in order: (joint, number of values: 4 = quaternion, 1 = hinge about local z).
_LAYOUT = (("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
           ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1),
           ("left_ankle", 4), ("left_shoulder", 4), ("left_elbow", 1))
FRAME_WIDTH = 1 + 3 + 4 + sum(n for _, n in _LAYOUT)  # 44
_MIN_QUAT_NORM = 0.1

# SMPL joint -> DeepMimic joint. The one chest becomes Spine2 (its height above the pelvis, 0.24 m,
# matches SMPL's Spine2); Spine1/3, collars, head and hands follow their parents.
JOINT_MAP = {
    "Pelvis": "root", "Spine2": "chest", "Neck": "neck",
    "R_Hip": "right_hip", "R_Knee": "right_knee", "R_Ankle": "right_ankle", "R_Foot": "right_toe",
    "R_Shoulder": "right_shoulder", "R_Elbow": "right_elbow", "R_Wrist": "right_wrist",
    "L_Hip": "left_hip", "L_Knee": "left_knee", "L_Ankle": "left_ankle", "L_Foot": "left_toe",
    "L_Shoulder": "left_shoulder", "L_Elbow": "left_elbow", "L_Wrist": "left_wrist",
}


def read_frames(path: str | os.PathLike):
    """(frames [T, 44], loop) from a DeepMimic motion file, validated."""
    path = os.fspath(path)
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as e:
        raise ClipError(f"{path}: cannot read DeepMimic motion: {e}") from None
    except ValueError as e:
        raise ClipError(f"{path}: not valid JSON (DeepMimic motions are JSON with 'Frames'): "
                        f"{e}") from None
    if not isinstance(data, dict) or "Frames" not in data:
        raise ClipError(f"{path}: field 'Frames': missing (expected a JSON object with 'Loop' "
                        f"and 'Frames')")
    rows = data["Frames"]
    if not isinstance(rows, list) or len(rows) < 2:
        raise ClipError(f"{path}: field 'Frames': expected a list of at least 2 frames")
    for t, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != FRAME_WIDTH:
            n = len(row) if isinstance(row, list) else type(row).__name__
            raise ClipError(f"{path}: field 'Frames': frame {t} has {n} values, expected "
                            f"{FRAME_WIDTH} (duration, root pos 3, root quat 4, 8 quaternions, "
                            f"4 hinge angles)")
    try:
        frames = np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ClipError(f"{path}: field 'Frames': values must be numbers: {e}") from None
    if not np.all(np.isfinite(frames)):
        t = int(np.nonzero(~np.isfinite(frames))[0][0])
        raise ClipError(f"{path}: field 'Frames': NaN/inf in frame {t}")
    dur = frames[:-1, 0]
    if np.any(dur <= 0.0):
        t = int(np.nonzero(dur <= 0.0)[0][0])
        raise ClipError(f"{path}: field 'Frames': frame {t} has duration {dur[t]:g}; expected "
                        f"a positive time to the next frame")
    loop = data.get("Loop", "none")
    if not isinstance(loop, str):
        raise ClipError(f"{path}: field 'Loop': expected a string ('wrap' or 'none'), got {loop!r}")
    return frames, loop


def _local_rotations(frames: np.ndarray, path: str):
    """Per-frame local rotations [T, 17, 4] of the rig (root global) from the rows."""
    T = frames.shape[0]
    rot = {"root": frames[:, 4:8]}
    c = 8
    for name, n in _LAYOUT:
        if n == 4:
            rot[name] = frames[:, c:c + 4]
        else:
            half = 0.5 * frames[:, c]  # one angle about DeepMimic's z axis
            rot[name] = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=-1)
        c += n
    # Rows are not always unit quaternions (the shipped kick has norms down to 0.58): DeepMimic
    # normalises them when loading, and so do we; only a (near) zero one has no rotation.
    for name, q in rot.items():
        norm = np.linalg.norm(q, axis=-1)
        if np.any(norm < _MIN_QUAT_NORM):
            t = int(np.argmin(norm))
            raise ClipError(f"{path}: field 'Frames': frame {t} joint '{name}' quaternion has norm "
                            f"{norm[t]:.4f}, expected a (near) unit quaternion (w, x, y, z)")
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    out = np.stack([rot.get(n, ident) for n in _NAMES], axis=1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def load_deepmimic(path: str | os.PathLike, fps: float = 30.0, ground: bool = True,
                   check: bool = True) -> Clip:
    """A DeepMimic humanoid3d motion as a SMPL-24 clip resampled to `fps`.

    Args:
      path: the .txt (JSON) motion file.
      fps: output frame rate (the rows' own durations give the source times).
      ground: put the soles on the floor at contact.
      check: end with the plausibility check (`motion.plausibility`), as every retargeted import.
    Returns:
      the clip; meta has name, loop ('wrap' for cyclic clips, 'none' otherwise).

    Example:
      >>> clip = load_deepmimic("humanoid3d_walk.txt")
    """
    path = os.fspath(path)
    frames, loop = read_frames(path)
    if fps is None or not float(fps) > 0.0:
        raise ClipError(f"{path}: fps: expected a positive frame rate, got {fps!r}")
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    local = _local_rotations(frames, path)
    root, rot, _ = RT.retarget(RIG, frames[:, 1:4], local, JOINT_MAP, up="y", left="-z")
    meta = {"name": os.path.splitext(os.path.basename(path))[0], "loop": loop,
            "source_duration": float(times[-1])}
    clip = RT.finish_clip(root, rot, path, meta, times=times, out_fps=float(fps), ground=ground)
    if check:
        plausibility.check_clip(clip, path, grounded=ground,
                                hint="The DeepMimic humanoid3d format is y up, in metres.")
    return clip
