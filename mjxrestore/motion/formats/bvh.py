"""BVH motion files: a parser for any rig, the SMPL-24 retargeted import, and the SMPL-24 export.

BVH semantics used here (those of the format's common readers): a joint's CHANNELS apply in the order
listed, so "Zrotation Xrotation Yrotation" is the local rotation Rz Rx Ry (degrees); position channels
replace the joint's OFFSET as its translation from the parent (on the root they are its world position);
in the rest pose every joint frame is aligned with the file's world. An "End Site" is kept as a joint
named "<parent>_End" without channels: it carries the rest direction of a leaf bone.

`save_bvh` writes the SMPL-24 skeleton with its default rest offsets in metres, y up by default (the
SMPL model frame: x to the body's left, y up, z forward, which is what BVH tools expect; `up="z"` writes
our world frame instead). Its joint names are SMPL's, so `load_bvh` recognises it through the built-in
"smpl" map and reads back the same motion (no rescaling, no ground shift for that rig by default).
"""

from __future__ import annotations

import dataclasses
import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import plausibility
from mjxrestore.motion import retarget as RT
from mjxrestore.motion import rig as RIG
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.processing import np_joint_positions, np_quat_mul
from mjxrestore.outputs import atomic_write_text

_ROT = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}
_END_SUFFIX = "_End"
# A 'Frames:' count this far off the motion lines present is an exporter's miscount (a 100-fps
# take saying 3069 over 3,070 lines): warned about, the lines present are used. Further off, the
# file is taken as truncated.
FRAME_COUNT_SLACK = 10
FRAME_COUNT_SLACK_SHARE = 0.01


@dataclasses.dataclass(frozen=True)
class BVH:
    """A parsed BVH file.

    rig: the hierarchy (End Sites included as channel-less joints).
    channels: per joint, its channel names in file order (lower case).
    frame_time: seconds per frame.
    motion: [T, C] channel values in file column order.
    """

    rig: RIG.SourceRig
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray

    @property
    def fps(self) -> float:
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 1e-3 else fps

    def columns(self) -> list[int]:
        """First motion column of each joint."""
        out, c = [], 0
        for ch in self.channels:
            out.append(c)
            c += len(ch)
        return out

    def local_motion(self):
        """Per-frame local rotations [T, J, 4] (w, x, y, z) and translations [T, J, 3] (offsets where a
        joint has no position channels; the root's position channels give its world position)."""
        T, J = self.motion.shape[0], self.rig.num_joints
        trans = np.broadcast_to(self.rig.offsets, (T, J, 3)).copy()
        rots = []
        for j, (ch, c0) in enumerate(zip(self.channels, self.columns())):
            q = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
            for k, name in enumerate(ch):
                col = self.motion[:, c0 + k]
                if name in _ROT:
                    q = np_quat_mul(q, _axis_quat(_ROT[name], np.deg2rad(col)))
            pos_idx = [(k, _POS[n]) for k, n in enumerate(ch) if n in _POS]
            if pos_idx:
                for k, axis in pos_idx:
                    trans[:, j, axis] = self.motion[:, c0 + k]
            rots.append(q)
        rot = np.stack(rots, axis=1).astype(np.float32)
        return rot, trans


def _axis_quat(axis: int, angle):
    """Quaternions [T, 4] of rotations by `angle` [T] (radians) about coordinate axis 0/1/2."""
    q = np.zeros(np.shape(angle) + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis] = np.sin(0.5 * angle)
    return q


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their line numbers."""

    def __init__(self, path, lines):
        self.path = path
        self.items = []
        self.end_line = len(lines)
        for n, line in enumerate(lines, start=1):
            if line.strip().upper().startswith("MOTION"):
                self.items.append(("MOTION", n))
                self.end_line = n
                break
            for tok in line.replace("{", " { ").replace("}", " } ").split():
                self.items.append((tok, n))
        self.i = 0

    def fail(self, line, msg):
        raise ClipError(f"{self.path}: line {line}: {msg}")

    def peek(self):
        return self.items[self.i] if self.i < len(self.items) else ("<end of file>", self.end_line)

    def next(self, what):
        if self.i >= len(self.items):
            self.fail(self.end_line, f"unexpected end of file, expected {what}")
        tok = self.items[self.i]
        self.i += 1
        return tok

    def expect(self, word):
        tok, line = self.next(f"'{word}'")
        if tok.upper() != word.upper():
            self.fail(line, f"expected '{word}', got '{tok}'")
        return line

    def number(self, what):
        tok, line = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            self.fail(line, f"expected a number for {what}, got '{tok}'")
        if not np.isfinite(v):
            self.fail(line, f"{what} is not finite: '{tok}'")
        return v


def _parse_joint(tk: _Tokens, name, parent, names, parents, offsets, channels, is_end=False):
    tk.expect("{")
    j = len(names)
    names.append(name)
    parents.append(parent)
    line = tk.expect("OFFSET")
    offsets.append([tk.number(f"OFFSET of '{name}'") for _ in range(3)])
    ch: list[str] = []
    if not is_end:
        tok, line = tk.peek()
        if tok.upper() == "CHANNELS":
            tk.next("CHANNELS")
            n = tk.number(f"channel count of '{name}'")
            if n != int(n) or not 0 <= n <= 6:
                tk.fail(line, f"joint '{name}': CHANNELS count must be 0..6, got {n:g}")
            for _ in range(int(n)):
                c, cl = tk.next(f"a channel name of '{name}'")
                if c.lower() not in _ROT and c.lower() not in _POS:
                    tk.fail(cl, f"joint '{name}': unknown channel '{c}' (expected X/Y/Z position "
                            f"or rotation)")
                ch.append(c.lower())
            if len(set(ch)) != len(ch):
                tk.fail(line, f"joint '{name}': repeated channels {ch}")
    channels.append(tuple(ch))
    while True:
        tok, line = tk.next("JOINT, End Site or '}'")
        key = tok.upper()
        if key == "}":
            return j
        if is_end:
            tk.fail(line, f"End Site of '{names[parent]}': expected '}}', got '{tok}'")
        if key == "JOINT":
            child, _ = tk.next("a joint name")
            _parse_joint(tk, child, j, names, parents, offsets, channels)
        elif key in ("END", "ENDSITE", "END_SITE"):
            # "End Site", "End site", "EndSite", "End Site <name>", "End {": the words up to '{'.
            words = []
            while tk.peek()[0] != "{":
                words.append(tk.next("'{' after End Site")[0])
                if len(words) > 2 or (key == "END" and words[0].upper() != "SITE"):
                    tk.fail(line, f"expected 'End Site', got '{tok} {' '.join(words)}'")
            _parse_joint(tk, name + _END_SUFFIX, j, names, parents, offsets, channels, is_end=True)
        else:
            tk.fail(line, f"joint '{name}': expected JOINT, End Site or '}}', got '{tok}'")


def parse_bvh(path: str | os.PathLike) -> BVH:
    """Read a BVH file. Raises ClipError naming the file and line for malformed content."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise ClipError(f"{path}: cannot read BVH file: {e}") from None
    try:  # a UTF-8 byte order mark is dropped; names in other 8-bit encodings still read
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()  # LF, CRLF and CR line ends
    tk = _Tokens(path, lines)
    tok, line = tk.next("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        tk.fail(line, f"expected 'HIERARCHY' at the start of a BVH file, got '{tok}'")
    tok, line = tk.next("ROOT")
    if tok.upper() != "ROOT":
        tk.fail(line, f"expected 'ROOT', got '{tok}'")
    root, _ = tk.next("the root joint's name")
    names, parents, offsets, channels = [], [], [], []
    _parse_joint(tk, root, -1, names, parents, offsets, channels)
    tok, line = tk.next("MOTION")
    if tok != "MOTION":
        tk.fail(line, f"expected 'MOTION' after the root joint's closing brace (one ROOT per "
                f"file), got '{tok}'")
    n = tk.end_line  # 1-based line of MOTION; lines[n] is the next line
    frames, n = _header_value(path, lines, n, "Frames:")
    frames_line = n
    if frames != int(frames) or frames < 1:
        raise ClipError(f"{path}: line {n}: 'Frames:' must be a positive integer, got {frames:g}")
    frame_time, n = _header_value(path, lines, n, "Frame Time:")
    if not frame_time > 0.0:
        raise ClipError(f"{path}: line {n}: 'Frame Time:' must be positive, got {frame_time:g}")
    width = sum(len(c) for c in channels)
    rows = []
    for k in range(n, len(lines)):
        text = lines[k].strip()
        if not text:
            continue
        try:
            row = np.array(text.split(), dtype=np.float64)
        except ValueError:
            raise ClipError(f"{path}: line {k + 1}: motion data must be numbers, got "
                            f"'{text[:60]}'") from None
        if row.shape[0] != width:
            raise ClipError(f"{path}: line {k + 1}: motion frame {len(rows)} has {row.shape[0]} "
                            f"values, the hierarchy declares {width} channels")
        if not np.all(np.isfinite(row)):
            raise ClipError(f"{path}: line {k + 1}: motion frame {len(rows)} has NaN/inf values")
        rows.append(row)
    if len(rows) != int(frames):
        off = abs(len(rows) - int(frames))
        if not rows or off > max(FRAME_COUNT_SLACK, FRAME_COUNT_SLACK_SHARE * frames):
            raise ClipError(f"{path}: line {frames_line}: 'Frames: {int(frames)}' but the file has "
                            f"{len(rows)} motion lines (a truncated or damaged file?)")
        warnings.warn(f"{path}: line {frames_line}: 'Frames: {int(frames)}' but the file has "
                      f"{len(rows)} motion lines; using the {len(rows)} lines", stacklevel=2)
    rig = RIG.SourceRig(tuple(names), tuple(parents), np.array(offsets), source=path)
    motion = np.stack(rows) if width else np.zeros((len(rows), 0))
    return BVH(rig, tuple(channels), float(frame_time), motion)


def _header_value(path, lines, n, key):
    """The number after `key` on the first non-blank line at or after index n; (value, next index)."""
    while n < len(lines) and not lines[n].strip():
        n += 1
    if n >= len(lines):
        raise ClipError(f"{path}: line {n}: unexpected end of file, expected '{key}'")
    text = lines[n].strip()
    word = key.rstrip(":").lower()
    if not " ".join(text.lower().split()).startswith(word):
        raise ClipError(f"{path}: line {n + 1}: expected '{key} <number>', got '{text[:60]}'")
    value = text.split(":", 1)[1] if ":" in text else text.split()[-1]
    try:
        return float(value.strip().lstrip("=").strip()), n + 1
    except ValueError:
        raise ClipError(f"{path}: line {n + 1}: expected a number after '{key}', got "
                        f"'{value.strip()[:40]}'") from None


def calibration_frame(rot: np.ndarray, min_deg: float = 5.0, factor: float = 2.0) -> bool:
    """Whether frame 0 of local rotations [T, J, 4] is a calibration pose, not motion.

    Mocap conversions (the CMU BVH files among them) often put the rig's T-pose in frame 0: the
    motion then jumps from it to frame 1, which a simulated humanoid started at frame 0 cannot
    follow. Frame 0 counts as such when its joint rotation change to frame 1 (in degrees, averaged
    over the joints: single noisy joints such as the CMU thumbs flip by 180 degrees mid-clip)
    exceeds both `min_deg` and `factor` times the largest such change between later frames
    (CMU 01_01: 17.0 vs 1.6; 01_03: 19.4 vs 6.9).
    """
    if rot.shape[0] < 3:
        return False
    dot = np.abs(np.sum(rot[1:] * rot[:-1], axis=-1)).clip(0.0, 1.0)
    step_deg = np.rad2deg(2.0 * np.arccos(dot)).mean(axis=-1)  # [T-1] mean joint change
    return bool(step_deg[0] > min_deg and step_deg[0] > factor * step_deg[1:].max())


# File units -> metres. 'auto' picks the one that gives the rig's legs (hip -> knee -> ankle) a
# person's length (LEG_RANGE_M), nearest LEG_M: a leg of 87 reads as cm (0.87 m), of 34 as inches
# (0.86 m). A rig in none of them (the CMU conversions: 1 unit is about 5.4 cm)
# is read as legs of LEG_M.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
LEG_M = 0.8
LEG_RANGE_M = (0.4, 1.3)     # hip -> knee -> ankle of a person, child to very tall
LIMB_BONE_RANGE_M = (0.12, 0.7)  # thigh, shin, upper arm, forearm


def detect_units(leg: float) -> tuple[str, float]:
    """(name, metres per file unit) for a rig whose legs are `leg` file units long: the UNITS
    entry that gives a person's legs nearest LEG_M, else ('N m', LEG_M / leg)."""
    lo, hi = LEG_RANGE_M
    fits = [u for u in UNITS if lo <= leg * UNITS[u] <= hi]
    if fits:
        u = min(fits, key=lambda u: abs(np.log(leg * UNITS[u] / LEG_M)))
        return u, UNITS[u]
    f = LEG_M / max(leg, 1e-12)
    return f"{f:.4g} m", f


def _check_bones(rig: RIG.SourceRig, joint_map, units: str, f: float, path: str,
                 hint: str) -> None:
    """A person's leg and limb bone lengths in metres (`f` per file unit), or a ClipError
    naming the bone."""
    rest = rig.rest_positions()
    leg = RT.leg_length(rest, rig, joint_map) * f
    lo, hi = LEG_RANGE_M
    if not lo - 1e-9 <= leg <= hi + 1e-9:
        raise ClipError(f"{path}: the rig's legs are {leg:.3g} m long (hip -> knee -> ankle, read "
                        f"in {units}); a person's are {lo:g}-{hi:g} m. {hint}")
    lo, hi = LIMB_BONE_RANGE_M
    for a, b in (("Hip", "Knee"), ("Knee", "Ankle"), ("Shoulder", "Elbow"), ("Elbow", "Wrist")):
        for side in ("L_", "R_"):
            if side + a in joint_map and side + b in joint_map:
                d = np.linalg.norm(rest[rig.index(joint_map[side + b])]
                                   - rest[rig.index(joint_map[side + a])]) * f
                if not lo <= d <= hi:
                    raise ClipError(f"{path}: bone {joint_map[side + a]} -> {joint_map[side + b]} "
                                    f"(SMPL {side + a} -> {side + b}) is {d:.3g} m long; a "
                                    f"person's is {lo:g}-{hi:g} m: the joint map looks wrong. "
                                    f"{hint}")


def _hint(path) -> str:
    return (f"Try --up-axis=AXIS (the file's up axis: y, z, -y, ...), --units (m, cm, mm, "
            f"inch) or a joint map: `mjxrestore rig-map {path} > map.yaml` writes the one used, "
            f"to edit and pass as --rig-map map.yaml")


def load_bvh(path: str | os.PathLike, rig_map=None, fps: float | None = None, up=None, left=None,
             ground: bool | None = None, scale: float | None = None,
             first_frame: str = "auto", units: str = "auto", check: bool = True) -> Clip:
    """A BVH file of any humanoid rig as a SMPL-24 clip.

    Args:
      path: the .bvh file.
      rig_map: None (choose a built-in map by joint names: CMU, Mixamo, LAFAN, SMPL-24), a built-in
        name, a YAML file path or a dict {smpl_joint: source_joint}.
      fps: resample to this rate (None keeps the file's rate).
      up, left: the file's up and left axes ('y', '-z', ...); detected from the rest pose when None.
      ground: put the soles on the floor; default True except for the SMPL-24 rig (our own exports
        keep their heights, e.g. a floating video capture).
      scale: file units -> metres; default SMPL leg length / the rig's leg length.
      first_frame: 'auto' drops frame 0 when it is a calibration pose (`calibration_frame`: a
        T-pose the motion jumps away from, as in the CMU conversions); 'keep' or 'drop' force it.
      units: the file's length unit (UNITS: m, cm, mm, inch), or 'auto' (`detect_units`, from
        the legs' length). The clip is sized to the SMPL body either way (`scale`); the unit
        gives the rig's real size, which must be a person's.
      check: end with the plausibility check (`motion.plausibility`): a clip that does not look
        like a human body (lying for good, feet not lowest, pelvis 3 m up) is a ClipError.
    Returns:
      the clip; meta has name, rig (the map used), joint_map, units, height_m (the rig's hip ->
      head plus leg length, metres), source_fps, dropped_first_frame.

    Example:
      >>> clip = load_bvh("01_01.bvh", fps=30)
    """
    path = os.fspath(path)
    bvh = parse_bvh(path)
    map_name, joint_map = RIG.get_map(bvh.rig, rig_map)
    rest = bvh.rig.rest_positions()
    leg = RT.leg_length(rest, bvh.rig, joint_map)
    if units == "auto":
        units, unit_m = detect_units(leg)
    elif units in UNITS:
        unit_m = UNITS[units]
    else:
        raise ClipError(f"{path}: units {units!r}: expected 'auto' or one of {list(UNITS)}")
    if check:
        _check_bones(bvh.rig, joint_map, units, unit_m, path, _hint(path))
    if bvh.motion.shape[0] < 2:
        raise ClipError(f"{path}: field 'Frames': a clip needs at least 2 frames, got "
                        f"{bvh.motion.shape[0]}")
    rot, trans = bvh.local_motion()
    if first_frame not in ("auto", "keep", "drop"):
        raise ValueError(f"{path}: first_frame must be 'auto', 'keep' or 'drop', "
                         f"got {first_frame!r}")
    drop = first_frame == "drop" or (first_frame == "auto" and calibration_frame(rot))
    if drop:
        if rot.shape[0] < 3:
            raise ClipError(f"{path}: field 'Frames': dropping the first frame leaves fewer than 2")
        rot, trans = rot[1:], trans[1:]
    root_pos = trans[:, 0]
    has_pos = [any(c in _POS for c in ch) for ch in bvh.channels]
    local_pos = trans if any(has_pos[1:]) else None
    if map_name == "smpl" and scale is None:
        scale = 1.0
    root, local, info = RT.retarget(bvh.rig, root_pos, rot, joint_map, local_pos=local_pos,
                                    up=up, left=left, scale=scale)
    if ground is None:
        ground = map_name != "smpl"
    meta = {"name": os.path.splitext(os.path.basename(path))[0], "rig": map_name,
            "joint_map": tuple(f"{k}={v}" for k, v in joint_map.items()), "units": units,
            "height_m": round(float(leg + _torso_length(bvh.rig, joint_map)) * unit_m, 3),
            "source_fps": bvh.fps,
            "dropped_first_frame": drop}
    clip = RT.finish_clip(root, local, path, meta, fps=bvh.fps, out_fps=fps, ground=ground)
    if check:
        try:
            plausibility.check_clip(clip, path, grounded=ground, hint=_hint(path))
        except ClipError as e:
            if up is not None:
                raise
            used = _axis_name(info["C"][2])
            fits = [a for a in ("y", "z", "x", "-y", "-z", "-x") if a != used
                    and _plausible_with_up(bvh.rig, root_pos, rot, joint_map, local_pos, a,
                                           scale, bvh.fps, ground)]
            if not fits:
                raise
            raise ClipError(f"{e} The up axis read from the file was {used}; with "
                            f"{' or '.join(f'--up-axis={a}' for a in fits)} the motion passes "
                            f"the check.") from None
    return clip


def _axis_name(v) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def _plausible_with_up(rig, root_pos, rot, joint_map, local_pos, up, scale, fps, ground) -> bool:
    """Whether the motion retargeted with this up axis passes the plausibility check."""
    try:
        root, local, _ = RT.retarget(rig, root_pos, rot, joint_map, local_pos=local_pos, up=up,
                                     scale=scale)
        clip = RT.finish_clip(root, local, rig.source, {}, fps=fps, ground=ground)
        pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                                 S.REST_OFFSETS)
    except ClipError:
        return False
    return not plausibility.body_problems(pos, grounded=ground)


def _torso_length(rig: RIG.SourceRig, joint_map) -> float:
    """Bone lengths along the rig's chain from the pelvis to the head (or highest torso joint)."""
    top = next((joint_map[j] for j in ("Head", "Neck", "Spine3", "Spine2", "Spine1")
                if j in joint_map), None)
    if top is None:
        return 0.0
    j, stop, total = rig.index(top), rig.index(joint_map["Pelvis"]), 0.0
    while j > 0 and j != stop:
        total += float(np.linalg.norm(rig.offsets[j]))
        j = rig.parents[j]
    return total


# --- export -----------------------------------------------------------------------------------------

# End Sites of the SMPL leaves, in our world frame (m): top of the head, finger tips, toe tips.
_LEAF_ENDS = {"Head": (0.0, 0.0, 0.10), "L_Hand": (0.0, 0.08, 0.0), "R_Hand": (0.0, -0.08, 0.0),
              "L_Foot": (0.05, 0.0, 0.0), "R_Foot": (0.05, 0.0, 0.0)}


def _axes(up: str) -> np.ndarray:
    """Rotation taking our world frame to the written file's frame."""
    if up == "y":
        return S.SMPL_TO_WORLD.T
    if up == "z":
        return np.eye(3)
    raise ValueError(f"save_bvh: up must be 'y' or 'z', got {up!r}")


def save_bvh(clip: Clip, path: str | os.PathLike, offsets=S.REST_OFFSETS, up: str = "y") -> str:
    """Write a clip as a SMPL-24 BVH (metres, `up` = 'y' (SMPL model frame) or 'z' (ours)).

    Rotations are written as "Xrotation Yrotation Zrotation" (R = Rx Ry Rz, degrees), the root with
    "Xposition Yposition Zposition" first. The decomposition runs in float64 so that angles near
    gimbal lock keep their precision. Atomic: a failure leaves no partial file.
    """
    path = os.fspath(path)
    M = _axes(up)
    off = np.asarray(offsets, dtype=np.float64) @ M.T
    kids = S.children()
    out = ["HIERARCHY"]

    def fmt(v):
        return " ".join(f"{x:.6f}" for x in v)

    def write(j, depth):
        pad = "\t" * depth
        name = S.JOINT_NAMES[j]
        if j == 0:
            out.append(f"ROOT {name}")
        else:
            out.append(f"{pad}JOINT {name}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET {fmt(off[j] if j else np.zeros(3))}")
        pos = "Xposition Yposition Zposition " if j == 0 else ""
        out.append(f"{pad}\tCHANNELS {6 if j == 0 else 3} {pos}Xrotation Yrotation Zrotation")
        for c in kids[j]:
            write(c, depth + 1)
        if not kids[j]:
            out.append(f"{pad}\tEnd Site")
            out.append(pad + "\t{")
            out.append(f"{pad}\t\tOFFSET {fmt(M @ np.array(_LEAF_ENDS[name]))}")
            out.append(pad + "\t}")
        out.append(pad + "}")

    write(0, 0)
    order = S.depth_first_order()
    with jax.enable_x64(True):
        m = jnp.asarray(M, dtype=jnp.float64)
        rot = R.quat_normalize(jnp.asarray(np.asarray(clip.local_rot), dtype=jnp.float64))
        mat = jnp.einsum("ij,tkjl,ml->tkim", m, R.quat_to_matrix(rot), m)  # M R M^T
        angles = np.degrees(np.asarray(R.quat_to_hinge_xyz(R.matrix_to_quat(mat))))
    root = np.asarray(clip.root_pos, dtype=np.float64) @ M.T
    T = clip.num_frames
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {1.0 / clip.fps:.8f}")
    body = np.concatenate([root[:, None, :], angles[:, list(order)]], axis=1).reshape(T, -1)
    out.extend(" ".join(f"{x:.6f}" for x in row) for row in body)
    atomic_write_text(path, "\n".join(out) + "\n")
    return path
