"""Retargeting any humanoid rig's motion onto the SMPL-24 skeleton.

A source rig (a BVH hierarchy, the DeepMimic character, ...) has its own joints, units, axes and rest
pose (T-pose, A-pose, arms down). Its motion reaches SMPL-24 in four steps:

1. Axes: the source world is turned into ours (x forward, y left, z up) by one rotation `C` whose rows
   are the source's forward, left and up directions. Up and left are read from the rest pose when
   not given (hips -> head, right hip -> left hip, each snapped to the nearest axis); forward =
   left x up.
2. Rest alignment: for each mapped SMPL limb joint j, `Q_j` is the rotation taking SMPL's rest bone
   (j -> its next mapped joint down the limb) onto the source's rest bone (same joints, source
   skeleton). The SMPL joint's world rotation is then `G_t = G_s Q_j`: at the source's rest pose the
   SMPL bones point where the source's bones point, so an arms-down rest gives arms down. Torso
   joints (pelvis, spine, neck, head) rest upright in every rig and take `Q_j = I`.
3. Unmapped SMPL joints (the two extra spine joints of a one-chest rig, collars, hands) keep the
   identity local rotation: they follow their parent. Local rotations are `G_parent^-1 G`.
   A rig whose zero pose is not a standing body (LAFAN1 and many MotionBuilder exports put every
   bone along its joint's local x, so the zero pose is a straight line: legs along the spine) is
   "posed": its up axis cannot be read from the rest pose, so `motion_to_world` reads it from the
   motion (the mean pelvis -> head direction over the clip, or the floor where the take lies on
   it), and `posed_rest_alignment` first turns SMPL's standing body onto the rig's rest body frame
   (rest spine = up, rest hip axis = left, for every joint: in the zero pose all joint frames are
   the same), then aligns each bone down its limb as above, a leg laid along the spine folded
   down about the body's forward axis (LAFAN1) or its left axis, whichever bends SMPL's knees
   forwards over the clip (`knee_flexion`). A standing rest given axes other than its own (the
   root turning the whole take) is aligned the same way.
4. The pelvis position is scaled by SMPL leg length / source leg length, so inches, centimetres and
   metres all come out in metres; no recentring (the horizontal start stays where the source's,
   scaled, is). Callers then resample and put the soles on the floor (`finish_clip`).

The rig (`rig.SourceRig`) and its joint map onto SMPL-24 (`rig.get_map`: a built-in map chosen by
joint names, a user's, or one read off the rig's tree) come from `mjxrestore.motion.rig`.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import processing
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.rig import SourceRig

# The torso of every humanoid rig rests upright (the axes are read from that rest), so its rest bones
# differ only in where each rig puts its joints: aligning them would, e.g., tilt SMPL's pelvis forward
# by SMPL's own 10 degree pelvis -> spine slant. These joints take the source rotation as it is (Q = I).
# Limbs rest differently from rig to rig (T-pose, A-pose, arms down, CMU's splayed legs): they are
# aligned; a mapped limb joint with no mapped joint below it (hands, toes) continues its limb and takes
# the alignment of its nearest mapped ancestor.
UPRIGHT_JOINTS: tuple[str, ...] = ("Pelvis", "Spine1", "Spine2", "Spine3", "Neck", "Head")
_DEGENERATE = 1e-6  # a rest bone shorter than this fraction of the leg length has no direction
_AXES = {"x": 0, "y": 1, "z": 2}


# --- axes ---------------------------------------------------------------------------------------


def _axis_vector(spec, what: str, source: str) -> np.ndarray:
    if isinstance(spec, str):
        s = spec.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        s = s.lstrip("+-")
        if s not in _AXES:
            raise ClipError(f"{source}: {what} axis {spec!r}: expected one of x, y, z, -x, -y, -z")
        v = np.zeros(3)
        v[_AXES[s]] = sign
        return v
    v = np.asarray(spec, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise ClipError(f"{source}: {what} axis: expected an axis name or a non-zero 3-vector, "
                        f"got {spec!r}")
    return v / np.linalg.norm(v)


def _snap(v: np.ndarray) -> np.ndarray:
    k = int(np.argmax(np.abs(v)))
    out = np.zeros(3)
    out[k] = np.sign(v[k])
    return out


def source_to_world(rig: SourceRig, joint_map: Mapping[str, str], up=None, left=None) -> np.ndarray:
    """The rotation C [3, 3] taking source-world vectors to ours (rows: source forward, left, up).

    Up defaults to the rest direction pelvis -> head (or the highest mapped spine/neck joint), left to
    right hip -> left hip, both snapped to the nearest coordinate axis.
    """
    rest = rig.rest_positions()
    pos = {k: rest[rig.index(v)] for k, v in joint_map.items()}
    if up is None:
        top = next((j for j in ("Head", "Neck", "Spine3", "Spine2", "Spine1") if j in pos), None)
        if top is None or np.linalg.norm(pos[top] - pos["Pelvis"]) < 1e-9:
            raise ClipError(f"{rig.source}: cannot find the up axis (no mapped head, neck or spine "
                            f"joint above the pelvis); pass up='y' (or 'z', ...)")
        u = _snap(pos[top] - pos["Pelvis"])
    else:
        u = _axis_vector(up, "up", rig.source)
    if left is None:
        d = pos["L_Hip"] - pos["R_Hip"]
        if np.linalg.norm(d) < 1e-9:
            raise ClipError(f"{rig.source}: cannot find the left axis: the hips coincide in the "
                            f"rest pose; pass left='x' (or '-z', ...)")
        d = d - np.dot(d, u) * u  # the hips' lateral direction, ignoring any height difference
        if np.linalg.norm(d) < 1e-9:
            raise ClipError(f"{rig.source}: cannot find the left axis: the hips line up with the "
                            f"up axis; pass left='x' (or '-z', ...)")
        lft = _snap(d) if np.max(np.abs(u)) > 1.0 - 1e-9 else d / np.linalg.norm(d)
    else:
        lft = _axis_vector(left, "left", rig.source)
    return _frame(u, lft, rig.source)


# --- kinematics of the source rig ------------------------------------------------------------------


def source_fk(rig: SourceRig, root_pos, local_rot, local_pos=None):
    """World positions and rotations of a source rig, on the host (numpy, float64 inside: it runs
    once per clip, on clips of every length).

    Args:
      rig: the skeleton.
      root_pos: [T, 3] root joint position.
      local_rot: [T, J, 4] local rotations (joint 0 global).
      local_pos: optional [T, J, 3] per-frame translations from the parent replacing the rest
        offsets (BVH position channels on non-root joints); None uses the offsets.
    Returns:
      (positions [T, J, 3], rotations [T, J, 4]) float32, in source units and axes.
    """
    pos, rot = _source_fk64(rig.parents, rig.offsets, root_pos, local_rot, local_pos)
    return pos.astype(np.float32), rot.astype(np.float32)


def _source_fk64(parents, offsets, root_pos, local_rot, local_pos=None):
    local_rot = np.asarray(local_rot, dtype=np.float64)
    T = local_rot.shape[0]
    off = np.asarray(offsets, dtype=np.float64)
    pos = [np.asarray(root_pos, dtype=np.float64)]
    rot = [local_rot[:, 0]]
    for j in range(1, len(parents)):
        p = parents[j]
        t = (np.broadcast_to(off[j], (T, 3)) if local_pos is None
             else np.asarray(local_pos[:, j], dtype=np.float64))
        pos.append(pos[p] + processing.np_quat_rotate(rot[p], t))
        rot.append(processing.np_quat_mul(rot[p], local_rot[:, j]))
    return np.stack(pos, axis=1), np.stack(rot, axis=1)


# --- rest alignment -------------------------------------------------------------------------------


def _smpl_chain_child(j: int, mapped: set[int]) -> int:
    """The next mapped SMPL joint below limb joint j (limbs do not branch; -1 when none)."""
    kids = S.children()
    c = j
    while kids[c]:
        c = kids[c][0]
        if c in mapped:
            return c
    return -1


def _rig_rest_bone(rig, joint_map, rest_s, first, scale, name: str, c: int):
    """The rig's rest bone [3] from SMPL joint `name`'s source joint to that of its chain child
    `c` (-1: none); a zero-length one (CMU's hands sit on their finger bases) is measured to the
    first joint further down the source chain that is not at the same place. None when there is
    no child or no such joint."""
    if c < 0:
        return None
    a = rig.index(joint_map[name])
    b = rig.index(joint_map[S.JOINT_NAMES[c]])
    v = rest_s[b] - rest_s[a]
    while np.linalg.norm(v) < _DEGENERATE * scale and first[b] >= 0:
        b = first[b]
        v = rest_s[b] - rest_s[a]
    return None if np.linalg.norm(v) < _DEGENERATE * scale else v


def rest_alignment(rig: SourceRig, joint_map: Mapping[str, str], C: np.ndarray,
                   offsets=S.REST_OFFSETS) -> np.ndarray:
    """Q [24, 4]: for each mapped SMPL limb joint, the rotation (in our world frame) taking SMPL's
    rest bone onto the source's rest bone; identity rows for the torso (UPRIGHT_JOINTS) and unmapped
    joints. When the source bone has zero length (CMU's hands sit on their finger bases) it is
    measured to the first joint further down the source chain that is not at the same place."""
    rest_s = rig.rest_positions() @ C.T
    rest_t = S.Skeleton(offsets=np.asarray(offsets)).rest_positions()
    first = rig.first_children()
    scale = leg_length(rest_s, rig, joint_map)
    mapped = {S.JOINT_INDEX[k] for k in joint_map}
    Q = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (S.NUM_JOINTS, 1))
    for j in range(S.NUM_JOINTS):  # parents before children: ancestors' Q are known
        name = S.JOINT_NAMES[j]
        if j not in mapped or name in UPRIGHT_JOINTS:
            continue
        c = _smpl_chain_child(j, mapped)
        v = _rig_rest_bone(rig, joint_map, rest_s, first, scale, name, c)
        if v is not None:
            u = rest_t[c] - rest_t[j]
            Q[j] = processing.np_quat_between_vectors(u, v)
        else:
            p = S.PARENTS[j]
            while p >= 0 and S.JOINT_NAMES[p] not in joint_map:
                p = S.PARENTS[p]
            if p >= 0:
                Q[j] = Q[p]
    return Q


def leg_length(rest_pos: np.ndarray, rig: SourceRig, joint_map: Mapping[str, str]) -> float:
    """Mean of the two legs' hip-knee-ankle lengths [source units] from rest positions [J, 3]."""
    lengths = []
    for side in ("L_", "R_"):
        hip, knee, ankle = (rest_pos[rig.index(joint_map[side + n])]
                            for n in ("Hip", "Knee", "Ankle"))
        lengths.append(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    out = float(np.mean(lengths))
    if not out > 0.0:
        raise ClipError(f"{rig.source}: the mapped legs have zero length in the rest pose")
    return out


def smpl_leg_length(offsets=S.REST_OFFSETS) -> float:
    off = np.asarray(offsets)
    return float(np.mean([np.linalg.norm(off[S.JOINT_INDEX[s + "Knee"]])
                          + np.linalg.norm(off[S.JOINT_INDEX[s + "Ankle"]]) for s in ("L_", "R_")]))


# --- rigs whose zero pose is not a standing body -----------------------------------------------

_TORSO_TOP = ("Head", "Neck", "Spine3", "Spine2", "Spine1")


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else None


def _top(joint_map):
    return next((j for j in _TORSO_TOP if j in joint_map), None)


def rest_is_standing(rig: SourceRig, joint_map: Mapping[str, str]) -> bool:
    """Whether the rig's zero pose is a standing body: both legs (hip -> ankle) point within 60
    degrees of the direction opposite to pelvis -> head. T-poses, A-poses and arms-down rests are;
    LAFAN1's zero pose (every bone along local x, the legs laid along the spine) is not."""
    rest = rig.rest_positions()
    top = _top(joint_map)
    if top is None:
        return True  # source_to_world names what is missing
    up = _unit(rest[rig.index(joint_map[top])] - rest[rig.index(joint_map["Pelvis"])])
    if up is None:
        return False
    for side in ("L_", "R_"):
        leg = _unit(rest[rig.index(joint_map[side + "Ankle"])]
                    - rest[rig.index(joint_map[side + "Hip"])])
        if leg is None or float(np.dot(leg, up)) > -0.5:
            return False
    return True


def _rest_axes_agree(rig: SourceRig, joint_map: Mapping[str, str], up, left) -> bool:
    """Whether given axes (None: not given) are the ones the standing rest itself shows. When
    they are not (a file whose root turns the whole take, rest y up but motion z up), the rest is
    a body turned in the world and is aligned as a posed rest."""
    if up is None and left is None:
        return True
    try:
        C = source_to_world(rig, joint_map)
    except ClipError:
        return False
    ok = up is None or np.allclose(C[2], _axis_vector(up, "up", rig.source), atol=1e-6)
    return ok and (left is None or np.allclose(C[1], _axis_vector(left, "left", rig.source),
                                               atol=1e-6))


def _frame(u, lft, source) -> np.ndarray:
    """Rows (forward, left, up) of a right-handed frame from unit `u` and a `lft` direction made
    orthogonal to it; `u` and `lft` parallel is an error naming `source`."""
    lft = lft - np.dot(lft, u) * u
    if np.linalg.norm(lft) < 1e-6:
        raise ClipError(f"{source}: up {u.tolist()} and left {lft.tolist()} axes are parallel; "
                        f"pass up=... and left=... explicitly")
    lft = lft / np.linalg.norm(lft)
    return np.stack([np.cross(lft, u), lft, u])


def _lateral(pos, rig, joint_map, up):
    """Right -> left across the hips (or the shoulders where the hips coincide), normal to `up`;
    None when neither pair is apart."""
    for a, b in (("L_Hip", "R_Hip"), ("L_Shoulder", "R_Shoulder"), ("L_Collar", "R_Collar")):
        if a in joint_map and b in joint_map:
            d = pos[..., rig.index(joint_map[a]), :] - pos[..., rig.index(joint_map[b]), :]
            d = d - np.dot(d, up) * up
            d = _unit(d)
            if d is not None:
                return d
    return None


def rest_body_frame(rig: SourceRig, joint_map: Mapping[str, str]) -> np.ndarray:
    """B [3, 3], columns: the rig's rest forward, left and up (source units' axes, unit vectors).
    Up is rest pelvis -> head (or the highest mapped torso joint), left the hip axis normal to it;
    in BVH's zero pose every joint frame is the root's, so this is each joint's body frame."""
    rest = rig.rest_positions()
    top = _top(joint_map)
    up = None if top is None else _unit(rest[rig.index(joint_map[top])]
                                        - rest[rig.index(joint_map["Pelvis"])])
    if up is None:
        raise ClipError(f"{rig.source}: cannot find the rig's rest body axes: no mapped head, neck "
                        f"or spine joint away from the pelvis in the zero pose")
    left = _lateral(rest, rig, joint_map, up)
    if left is None:
        raise ClipError(f"{rig.source}: cannot find the rig's rest body axes: the hips and the "
                        f"shoulders lie on the spine's line in the zero pose")
    return np.stack([np.cross(left, up), left, up], axis=1)


def motion_to_world(rig: SourceRig, joint_map: Mapping[str, str], pos_s: np.ndarray, up=None,
                    left=None) -> np.ndarray:
    """The axes rotation C [3, 3] (as `source_to_world`) for a rig whose zero pose is not
    standing: up is the mean pelvis -> head direction over the motion's frames (source FK positions
    `pos_s` [T, J, 3]) unless the floor says otherwise (FLOOR_SURE, FLOOR_DOUBT), left the first
    frame's hip axis, each snapped to the nearest axis."""
    top = _top(joint_map)
    if up is None:
        d = (pos_s[:, rig.index(joint_map[top])] - pos_s[:, rig.index(joint_map["Pelvis"])])
        d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
        mean = d.mean(axis=0)
        # The floor: along the true up, the lowest joint stays at one level (the floor) in
        # nearly every frame, standing, crawling or lying; along a wrong axis it travels with
        # the body. A take that lies or crawls for most of its length (pelvis -> head mostly
        # horizontal, along its direction of travel) is told by this, not by the head.
        # A body lying still has a constant level along more than one axis (its back and its
        # side): the axes are then tried in the order of BVH's conventions, y up first.
        leg = leg_length(rig.rest_positions(), rig, joint_map)
        spread = []
        for k, sign in ((1, 1.0), (2, 1.0), (0, 1.0), (1, -1.0), (2, -1.0), (0, -1.0)):
            a = np.zeros(3)
            a[k] = sign
            low = (pos_s @ a).min(axis=-1)
            spread.append((float(np.percentile(low, 95) - np.percentile(low, 5)) / leg,
                           float(mean @ a), a))
        floors = [v for v in spread if v[0] < FLOOR_SURE and v[1] > -0.2]
        u = _snap(mean) if np.linalg.norm(mean) >= 0.2 else None
        head = None if u is None else next(v for v in spread if np.allclose(v[2], u))
        if floors and (head is None or head[0] > FLOOR_DOUBT):
            u = floors[0][2]
        if u is None:
            raise ClipError(f"{rig.source}: cannot find the up axis: the rig's zero pose is not a "
                            f"standing body and neither the pelvis -> head direction nor the "
                            f"floor has a prevailing direction over the motion; pass up='y' "
                            f"(--up-axis y, or 'z', ...)")
    else:
        u = _axis_vector(up, "up", rig.source)
    if left is None:
        lft = _lateral(pos_s[0], rig, joint_map, u)
        if lft is None:
            raise ClipError(f"{rig.source}: cannot find the left axis: the hips and shoulders "
                            f"line up with the up axis in the first frame; pass left='x' (or ...)")
        lft = _snap(lft) if np.max(np.abs(u)) > 1.0 - 1e-9 else lft
    else:
        lft = _axis_vector(left, "left", rig.source)
    return _frame(u, lft, rig.source)


# motion_to_world's floor cue, in leg lengths: the lowest joint's level along an axis varying by
# less than FLOOR_SURE (5th-95th percentile) marks the floor; along the head's axis by more than
# FLOOR_DOUBT it is no floor (a jump's flight lifts it for fewer than 5 % of the frames).
FLOOR_SURE = 0.15
FLOOR_DOUBT = 0.5


def _half_turn(axis):
    return np.concatenate([[0.0], axis / np.linalg.norm(axis)])


def posed_rest_alignment(rig: SourceRig, joint_map: Mapping[str, str], C: np.ndarray,
                         offsets=S.REST_OFFSETS, fold: str = "forward") -> np.ndarray:
    """Q [24, 4] (as `rest_alignment`) for a rig whose zero pose is not a standing body.

    SMPL's standing rest is first turned onto the rig's rest body frame (`rest_body_frame`): the
    torso joints take that turn B. Down each limb, a joint takes its parent's alignment followed by
    the minimal rotation from SMPL's bone (so turned) onto the rig's rest bone: the twist is chosen
    once, where the limb leaves the torso, and carried down the chain as the rig's own joint frames
    carry it. Where the first bone of a limb points more than 120 degrees away from SMPL's (LAFAN1's
    legs lie along its spine), a half turn about the body's `fold` axis ('forward' or 'left') comes
    first: LAFAN1 folds its thighs about the forward axis (its standing frames turn the thigh by
    about 180 degrees about the hips' forward axis), which keeps the knees' front forward; a rig
    that folds them about the left axis would bend SMPL's knees backwards, which `retarget` sees
    (`knee_flexion`) and answers with `fold='left'`."""
    B = np.asarray(C, dtype=np.float64) @ rest_body_frame(rig, joint_map)  # in our world axes
    qB = processing.np_matrix_to_quat(B)
    axis = {"forward": B[:, 0], "left": B[:, 1]}[fold]
    rest_s = rig.rest_positions() @ np.asarray(C, dtype=np.float64).T
    rest_t = S.Skeleton(offsets=np.asarray(offsets)).rest_positions()
    first = rig.first_children()
    scale = leg_length(rest_s, rig, joint_map)
    mapped = {S.JOINT_INDEX[k] for k in joint_map}
    Q = np.tile(qB, (S.NUM_JOINTS, 1))
    for j in range(S.NUM_JOINTS):  # parents before children
        name = S.JOINT_NAMES[j]
        if j not in mapped or name in UPRIGHT_JOINTS:
            continue
        p = S.PARENTS[j]
        while p >= 0 and S.JOINT_NAMES[p] not in joint_map:
            p = S.PARENTS[p]
        q = Q[p] if p >= 0 else qB
        c = _smpl_chain_child(j, mapped)
        v = _rig_rest_bone(rig, joint_map, rest_s, first, scale, name, c)
        if v is None:
            Q[j] = q
            continue
        u = processing.np_quat_rotate(q, rest_t[c] - rest_t[j])
        if (p < 0 or S.JOINT_NAMES[p] in UPRIGHT_JOINTS) and \
                np.dot(u, v) < -0.5 * np.linalg.norm(u) * np.linalg.norm(v):
            half = _half_turn(axis)
            q = processing.np_quat_mul(half, q)
            u = processing.np_quat_rotate(half, u)
        Q[j] = processing.np_quat_mul(processing.np_quat_between_vectors(u, v), q)
    return Q

# --- the retargeter ---------------------------------------------------------------------------------


def knee_flexion(rot_s, C, Q, src_of) -> float:
    """Mean flexion (the +y part of the SMPL knees' local rotations, sin of half the angle) over
    the frames, for source global rotations `rot_s` [T, J, 4] under axes C and alignment Q.
    A leg whose rest twist is off by a half turn bends its knee backwards: negative."""
    qc = processing.np_matrix_to_quat(C)
    out = []
    for side in ("L_", "R_"):
        h, k = S.JOINT_INDEX[side + "Hip"], S.JOINT_INDEX[side + "Knee"]
        g = [processing.np_quat_mul(processing.np_quat_mul(
            processing.np_quat_mul(qc, rot_s[:, src_of[j]]), processing.np_quat_conj(qc)), Q[j])
            for j in (h, k)]
        local = processing.np_quat_mul(processing.np_quat_conj(g[0]), g[1])
        out.append(np.sign(local[:, 0]) * local[:, 2])
    return float(np.mean(out))


def _retarget_host(pos_s, rot_s, C, Q, src_of):
    """The per-frame part of `retarget` (numpy, float64) after source FK: axes change,
    G_t = G_s Q, then SMPL local rotations. Returns (pelvis position [T, 3] in our axes, source
    units; local_rot [T, 24, 4] with w >= 0)."""
    qc = processing.np_matrix_to_quat(C)
    G_src = processing.np_quat_mul(processing.np_quat_mul(qc, rot_s),
                                   processing.np_quat_conj(qc))  # C G C^T, [T, J, 4]
    G = []
    for j in range(S.NUM_JOINTS):
        if src_of[j] >= 0:
            G.append(processing.np_quat_mul(G_src[:, src_of[j]], Q[j]))
        else:
            G.append(G[S.PARENTS[j]])
    G = np.stack(G, axis=1)
    parent_idx = np.array([max(p, 0) for p in S.PARENTS])
    local = processing.np_quat_mul(processing.np_quat_conj(G[:, parent_idx]), G)
    local[:, 0] = G[:, 0]
    local = processing.np_quat_normalize(local)
    local = np.where(local[..., :1] < 0.0, -local, local)
    pelvis = pos_s[:, src_of[0]] @ np.asarray(C, dtype=np.float64).T
    return pelvis, local


def retarget(rig: SourceRig, root_pos, local_rot, joint_map: Mapping[str, str], local_pos=None,
             up=None, left=None, scale: float | None = None, offsets=S.REST_OFFSETS):
    """Source motion -> SMPL-24 motion (same frames).

    Args:
      rig: source skeleton; `joint_map` {smpl_joint: source_joint} resolved against it
        (`rig.get_map`), mapping at least `rig.CORE_JOINTS`.
      root_pos: [T, 3] source root position (source units, axes).
      local_rot: [T, J, 4] source local rotations (w, x, y, z), joint 0 global.
      local_pos: optional [T, J, 3] per-frame translations (see `source_fk`).
      up, left: source axes ('y', '-z', or 3-vectors); detected when None, from the rest pose
        when it is a standing body (`rest_is_standing`), else from the motion. Axes given that
        differ from a standing rest's own align it as a posed rest (`posed_rest_alignment`).
      scale: source units -> metres; default SMPL leg length / source leg length.
      offsets: [24, 3] SMPL rest offsets the result is meant for.
    Returns:
      (root_pos [T, 3], local_rot [T, 24, 4], info) as float32 numpy arrays, info = dict(C=[3, 3]
      axes rotation, Q=[24, 4] rest alignment, scale=float, rest='standing' or 'posed': whether
      the axes came from the rest pose or, for a rig whose zero pose is not a standing body, from
      the motion).
    """
    if scale is None:
        scale = smpl_leg_length(offsets) / leg_length(rig.rest_positions(), rig, joint_map)
    src_of = tuple(rig.index(joint_map[n]) if n in joint_map else -1 for n in S.JOINT_NAMES)
    root_pos = np.asarray(root_pos, dtype=np.float32)
    local_rot = np.asarray(local_rot, dtype=np.float32)
    T = local_rot.shape[0]
    if local_rot.shape != (T, rig.num_joints, 4) or root_pos.shape != (T, 3):
        raise ClipError(f"{rig.source}: field 'motion': expected root_pos [T, 3] and local_rot "
                        f"[T, {rig.num_joints}, 4], got {list(root_pos.shape)} and "
                        f"{list(local_rot.shape)}")
    if local_pos is not None and np.shape(local_pos) != (T, rig.num_joints, 3):
        raise ClipError(f"{rig.source}: field 'motion': expected local_pos "
                        f"[{T}, {rig.num_joints}, 3], got {list(np.shape(local_pos))}")
    pos_s, rot_s = _source_fk64(rig.parents, rig.offsets, root_pos, local_rot, local_pos)
    standing = rest_is_standing(rig, joint_map) and _rest_axes_agree(rig, joint_map, up, left)
    if standing:
        C = source_to_world(rig, joint_map, up, left)
        Q = rest_alignment(rig, joint_map, C, offsets)
    else:
        C = motion_to_world(rig, joint_map, pos_s, up, left)
        Q = posed_rest_alignment(rig, joint_map, C, offsets)
        Q_left = posed_rest_alignment(rig, joint_map, C, offsets, fold="left")
        if knee_flexion(rot_s, C, Q_left, src_of) > knee_flexion(rot_s, C, Q, src_of):
            Q = Q_left
    pelvis, local = _retarget_host(pos_s, rot_s, C, Q, src_of)
    out_pos = pelvis.astype(np.float64) * float(scale)
    info = dict(C=C, Q=Q, scale=float(scale), rest="standing" if standing else "posed")
    return out_pos.astype(np.float32), local.astype(np.float32), info


def finish_clip(root_pos, local_rot, source: str, meta: Mapping, fps: float | None = None,
                times: Sequence[float] | None = None, out_fps: float | None = None,
                ground: bool = True, offsets=S.REST_OFFSETS) -> Clip:
    """Retargeted arrays -> Clip: resample (uniform `fps` source, or arbitrary `times` [T] seconds)
    to `out_fps` (default: keep `fps`), then put the soles on the floor (`ground`)."""
    meta = dict(meta)
    if times is not None:
        if out_fps is None:
            raise ValueError("finish_clip: out_fps is required with times")
        try:
            root_pos, local_rot = processing.resample_times(root_pos, local_rot, np.asarray(times),
                                                            out_fps)
        except ValueError as e:
            raise ClipError(f"{source}: field 'times': {e}") from None
        clip = Clip(out_fps, root_pos, local_rot, meta=meta, source=source)
    else:
        clip = Clip(fps, root_pos, local_rot, meta=meta, source=source)
        if out_fps is not None and abs(float(out_fps) - clip.fps) > 1e-9:
            clip = processing.resample(clip, out_fps)
    if ground:
        clip = processing.ground_align(clip, offsets=offsets)
    return clip
