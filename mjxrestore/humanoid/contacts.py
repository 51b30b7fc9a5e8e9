"""Which geoms of the humanoid collide with what: the three contact modes and their MJCF bits.

MuJoCo lets two geoms collide when (contype_a & conaffinity_b) or (contype_b & conaffinity_a), then
drops pairs in parent-child bodies and pairs listed in <exclude>. The floor carries FLOOR_BIT in its
contype only, so a body geom touches the floor exactly when FLOOR_BIT is in its conaffinity, and
body geoms touch each other exactly when both carry SELF_BIT in contype and conaffinity.

Modes (cheapest first; MJX cost grows with the number of candidate pairs):
  "feet":  only the four foot/toe boxes collide, and only with the floor (imitation on flat ground).
  "floor": every body geom collides with the floor, none with each other (falls, rolls, crawling).
  "full":  "floor" plus self-collision between bodies that are not parent and child and do not
           already touch in the rest pose (those pairs are listed as <exclude>).
"""

from __future__ import annotations

import copy
import itertools

import mujoco
import numpy as np

CONTACT_MODES: tuple[str, ...] = ("feet", "floor", "full")
FLOOR_BIT = 1
SELF_BIT = 2

# Two bodies whose geoms are closer than this in the rest pose count as touching there (m).
REST_TOUCH_TOLERANCE = 0.005


def check_mode(mode: str) -> str:
    if mode not in CONTACT_MODES:
        raise ValueError(f"HumanoidConfig.contact_mode: expected one of {CONTACT_MODES}, "
                         f"got {mode!r}")
    return mode


def floor_bits() -> tuple[int, int]:
    """(contype, conaffinity) of the floor plane."""
    return FLOOR_BIT, 0


def geom_bits(mode: str, is_foot: bool) -> tuple[int, int]:
    """(contype, conaffinity) of a body geom under a contact mode."""
    check_mode(mode)
    if mode == "feet":
        return (0, FLOOR_BIT) if is_foot else (0, 0)
    if mode == "floor":
        return 0, FLOOR_BIT
    return SELF_BIT, FLOOR_BIT | SELF_BIT


def rest_touching_body_pairs(model: mujoco.MjModel, qpos,
                             tolerance: float = REST_TOUCH_TOLERANCE) -> list[tuple[str, str]]:
    """Body pairs (names, sorted by body id) whose geoms are within `tolerance` of each other at
    `qpos` [nq], floor contacts ignored.

    Used on a "full"-mode model built without exclusions: these are the pairs that touch because
    of how the capsules are drawn around the joints (e.g. the two thighs under the pelvis), which
    self-collision would otherwise push apart in every pose.
    """
    model = copy.copy(model)  # a full copy: the margins below must not leak into the caller's
    model.geom_margin[:] = tolerance
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(qpos, dtype=np.float64)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    pairs = set()
    for c in data.contact[:data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if b1 == 0 or b2 == 0 or c.dist > tolerance:
            continue
        pairs.add((min(b1, b2), max(b1, b2)))
    return [(model.body(a).name, model.body(b).name) for a, b in sorted(pairs)]


def candidate_geom_pairs(model: mujoco.MjModel) -> set[tuple[int, int]]:
    """Every geom pair (sorted ids) that MuJoCo's collision filter lets through: contype/conaffinity
    bits, parent-child filtering (not applied to the world body) and <exclude> pairs. This is what
    the collision detector will test, whatever the pose."""
    excluded = {(min(a, b), max(a, b))
                for a, b in ((int(s) & 0xFFFF, int(s) >> 16) for s in model.exclude_signature)}
    filter_parent = not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    out = set()
    for g1, g2 in itertools.combinations(range(model.ngeom), 2):
        t1, a1 = model.geom_contype[g1], model.geom_conaffinity[g1]
        t2, a2 = model.geom_contype[g2], model.geom_conaffinity[g2]
        if not ((t1 & a2) or (t2 & a1)):
            continue
        b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
        if b1 == b2:
            continue
        if filter_parent and b1 != 0 and b2 != 0 and (
                model.body_parentid[b1] == b2 or model.body_parentid[b2] == b1):
            continue
        if (min(b1, b2), max(b1, b2)) in excluded:
            continue
        out.add((g1, g2))
    return out


def contact_body_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> set[tuple[str, str]]:
    """Names of the body pairs in contact in `data` (after mj_collision / mj_forward)."""
    out = set()
    for c in data.contact[:data.ncon]:
        n1 = model.body(model.geom_bodyid[c.geom1]).name
        n2 = model.body(model.geom_bodyid[c.geom2]).name
        out.add(tuple(sorted((n1 or "world", n2 or "world"))))
    return out

