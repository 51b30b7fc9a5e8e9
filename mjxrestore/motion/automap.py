"""A joint map for a humanoid rig no built-in map knows, from its names' sides and its tree.

Rigs name their joints in many vocabularies (Vicon's LeftHip is MotionBuilder's LeftUpLeg, a
thigh; its LeftShoulder is an upper arm, MotionBuilder's LeftShoulder a collar), so the part words
of a name cannot say which SMPL joint it is. The tree can: every humanoid rig has two leg chains
from the pelvis, a spine chain from the pelvis to the chest, two arm chains from the chest and a
neck chain to the head. The names are read only for what the tree cannot tell:

- the side of each joint: Left/Right as a prefix, suffix or word (LeftUpLeg, HipLeft, Left_Hip),
  L/R words or marks (L_Hip, l_hip, hip_l, thigh.L, Hip.R, "Hip L"), a capital L/R before a
  capital (LHipJoint, RThigh);
- which joint of the neck chain is the head (head, face, skull).

Roles then come from the tree and the bone lengths, which do not depend on the rest pose:
- pelvis: the first joint (from the root) with a left and a right child chain of at least three
  joints each (the legs) and a chain without a side (the spine);
- in a leg chain the two longest consecutive bones are the thigh and the shin: their joints are
  SMPL's hip, knee and ankle, the next joint (a toe, or the End Site) its foot;
- in an arm chain (a sided chain off the spine) the two longest consecutive bones are the upper
  arm and the forearm: shoulder, elbow, wrist; the sided joint before the shoulder is the collar;
- chest: where the arm chains leave the spine; the joints from the pelvis up to it are SMPL's
  Spine1..Spine3 (the chest is Spine3; Spine1 is the first, Spine2 the middle one of longer spines).

The part vocabularies (thigh/upleg/hip, knee/shin/leg, ...) then check the result: a leg chain
joint named like an arm part, or an arm joint named like a leg part, means the tree was misread,
and the rig is refused with what was found.
"""

from __future__ import annotations

import re

import numpy as np

from mjxrestore.motion.clip import ClipError

END_SUFFIX = "_End"  # the BVH parser's name for End Sites
_LEG_WORDS = ("upleg", "upperleg", "thigh", "leg", "knee", "shin", "calf", "lowerleg", "foot",
              "ankle", "toe", "toes", "ball", "heel")
_ARM_WORDS = ("collar", "clavicle", "shoulder", "upperarm", "arm", "elbow", "forearm", "lowerarm",
              "wrist", "hand", "palm", "finger", "thumb")
_HEAD_WORDS = ("head", "face", "skull")
_NECK_WORDS = ("neck",)


def bare(name: str) -> str:
    """A joint name without a 'namespace:' prefix (Mixamo's 'mixamorig:Hips' -> 'Hips')."""
    return name.rsplit(":", 1)[-1].strip()


def side_of(name: str) -> str | None:
    """'L', 'R' or None: the side a joint name marks (see the module docstring)."""
    n = bare(name)
    low = n.lower()
    for word, side in (("left", "L"), ("right", "R")):
        if low.startswith(word) or low.endswith(word):
            return side
    m = re.match(r"^([LR])(?=[A-Z])", n)
    if m:
        return m.group(1)
    spaced = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", n)  # camelCase words
    words = [w for w in re.split(r"[\s._\-|]+", spaced.lower()) if w]
    found = {("L" if w in ("l", "left") else "R") for w in words
             if w in ("l", "r", "left", "right")}
    return found.pop() if len(found) == 1 else None


def _words(name: str) -> str:
    """The name's letters, lower case, with the side marks taken out ('LeftUpLeg' -> 'upleg')."""
    n = bare(name)
    n = re.sub(r"^(left|right)|(left|right)$", "", n, flags=re.I)
    n = re.sub(r"^[LR](?=[A-Z])", "", n)
    n = re.sub(r"(^|[._\-\s])[lrLR](?=$|[._\-\s])", " ", n)
    return re.sub(r"[^a-z]", "", n.lower())


def _has(name: str, words) -> bool:
    w = _words(name)
    return any(x in w for x in words)


class _Tree:
    def __init__(self, names, parents, offsets, source):
        self.names, self.parents, self.source = names, parents, source
        self.length = np.linalg.norm(np.asarray(offsets, dtype=np.float64), axis=-1)
        self.kids = [[] for _ in names]
        for j, p in enumerate(parents):
            if p >= 0:
                self.kids[p].append(j)
        self.side = [None if n.endswith(END_SUFFIX) else side_of(n) for n in names]
        for j, n in enumerate(names):  # an End Site takes its joint's side
            if n.endswith(END_SUFFIX) and parents[j] >= 0:
                self.side[j] = self.side[parents[j]]
        self.depth = [1] * len(names)  # joints on the longest path down from each joint
        for j in range(len(names) - 1, -1, -1):
            if self.kids[j]:
                self.depth[j] = 1 + max(self.depth[k] for k in self.kids[j])

    def subtree(self, j):
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(self.kids[k])
        return out

    def chain(self, j):
        """j and the joints down its longest branch (ties: the longer bone)."""
        out = [j]
        while self.kids[j]:
            j = max(self.kids[j], key=lambda k: (self.depth[k], self.length[k]))
            out.append(j)
        return out

    def is_end(self, j):
        return self.names[j].endswith(END_SUFFIX)

    def fail(self, why):
        raise ClipError(f"{self.source}: automatic joint mapping failed: {why}")


def _sided_child(tree: _Tree, j: int, side: str, exclude=()):
    """The child subtree of j that carries `side` with the longest chain, or None."""
    best = None
    for k in tree.kids[j]:
        if k in exclude or tree.side[k] != side:
            continue
        if best is None or tree.depth[k] > tree.depth[best]:
            best = k
    return best


def _two_longest(tree: _Tree, chain: list[int]) -> int:
    """Index k in `chain` where bones chain[k] -> chain[k+1] -> chain[k+2] are longest together."""
    if len(chain) < 3:
        return -1
    sums = [tree.length[chain[k + 1]] + tree.length[chain[k + 2]] for k in range(len(chain) - 2)]
    return int(np.argmax(sums))


def auto_map(names, parents, offsets, source: str = "<rig>") -> dict[str, str]:
    """{smpl_joint: rig_joint} for a humanoid rig (names, parents, rest offsets as in
    `rig.SourceRig`), or a ClipError saying what could not be found."""
    tree = _Tree(tuple(names), tuple(parents), offsets, source)
    n = len(tree.names)
    level = [0] * n
    for j in range(1, n):
        level[j] = level[tree.parents[j]] + 1
    pelvis = None
    for j in sorted(range(n), key=lambda j: level[j]):  # the shallowest qualifying joint
        legs = {s: _sided_child(tree, j, s) for s in ("L", "R")}
        if tree.side[j] is None and all(k is not None and tree.depth[k] >= 3
                                        for k in legs.values()):
            pelvis = j
            break
    if pelvis is None:
        sided = sorted({s for s in tree.side if s})
        tree.fail("no joint has a left and a right chain of three or more joints below it (the "
                  "legs); " + ("no joint name marks a side (Left/Right, L/R, .L/.R, _l/_r)"
                               if not sided else f"sides found: {sided}"))
    out = {"Pelvis": tree.names[pelvis]}
    smpl_side = {"L": "L_", "R": "R_"}
    leg_roots = {}
    for s in ("L", "R"):
        root = _sided_child(tree, pelvis, s)
        leg_roots[s] = root
        chain = tree.chain(root)
        k = _two_longest(tree, chain)
        if k < 0:
            tree.fail(f"the {s} leg chain {[tree.names[c] for c in chain]} is shorter than "
                      f"hip, knee, ankle")
        p = smpl_side[s]
        out[p + "Hip"], out[p + "Knee"], out[p + "Ankle"] = (tree.names[c] for c in chain[k:k + 3])
        if k + 3 < len(chain):
            out[p + "Foot"] = tree.names[chain[k + 3]]
        for c in chain[k:k + 3]:
            if _has(tree.names[c], _ARM_WORDS) and not _has(tree.names[c], _LEG_WORDS):
                tree.fail(f"joint {tree.names[c]!r} sits in a leg chain (below "
                          f"{tree.names[pelvis]!r}) but is named like an arm part")
    # Arms: sided subtrees hanging off unsided joints above the pelvis, not the legs.
    upper = [j for j in tree.subtree(pelvis) if j not in tree.subtree(leg_roots["L"])
             and j not in tree.subtree(leg_roots["R"])]
    arm_roots = {}
    for s in ("L", "R"):
        cands = [j for j in upper if tree.side[j] == s and tree.parents[j] >= 0
                 and tree.side[tree.parents[j]] is None and not tree.is_end(j)]
        if cands:
            arm_roots[s] = max(cands, key=lambda j: (tree.depth[j], -j))
    chest = None
    if len(arm_roots) == 2:
        anc = []
        j = tree.parents[arm_roots["L"]]
        while j >= 0:
            anc.append(j)
            j = tree.parents[j]
        j = tree.parents[arm_roots["R"]]
        while j not in anc:
            j = tree.parents[j]
        chest = j
        for s, root in arm_roots.items():
            chain = tree.chain(root)
            k = _two_longest(tree, chain)
            if k < 0:
                continue
            p = smpl_side[s]
            out[p + "Shoulder"], out[p + "Elbow"], out[p + "Wrist"] = (
                tree.names[c] for c in chain[k:k + 3])
            if k >= 1:
                out[p + "Collar"] = tree.names[chain[k - 1]]
            wrist = chain[k + 2]
            real = [c for c in tree.kids[wrist] if not tree.is_end(c)]
            if len(real) == 1:
                out[p + "Hand"] = tree.names[real[0]]
            for c in chain[k:k + 3]:
                if _has(tree.names[c], _LEG_WORDS) and not _has(tree.names[c], _ARM_WORDS):
                    tree.fail(f"joint {tree.names[c]!r} sits in an arm chain but is named like a "
                              f"leg part")
    # Spine: pelvis (exclusive) -> chest (inclusive); without arms, the unsided chain's joints.
    if chest is not None and chest != pelvis:
        spine = []
        j = chest
        while j != pelvis:
            spine.append(j)
            j = tree.parents[j]
        spine = spine[::-1]
    else:
        top = [k for k in tree.kids[pelvis] if tree.side[k] is None and not tree.is_end(k)]
        spine = []
        if chest is None and top:
            spine = [c for c in tree.chain(max(top, key=lambda k: tree.depth[k]))
                     if not tree.is_end(c) and not _has(tree.names[c], _NECK_WORDS + _HEAD_WORDS)]
            chest = spine[-1] if spine else None
    if spine:
        out["Spine3"] = tree.names[spine[-1]]
        if len(spine) >= 2:
            out["Spine1"] = tree.names[spine[0]]
        if len(spine) >= 3:
            out["Spine2"] = tree.names[spine[(len(spine) - 1) // 2]]
    # Neck and head: the chest's unsided chain.
    base = chest if chest is not None else pelvis
    necks = [k for k in tree.kids[base] if tree.side[k] is None and not tree.is_end(k)
             and (chest is not None or k not in spine)]
    if necks:
        chain = [c for c in tree.chain(max(necks, key=lambda k: tree.depth[k]))
                 if not tree.is_end(c)]
        heads = [c for c in chain if _has(tree.names[c], _HEAD_WORDS)]
        head = heads[0] if heads else chain[-1]
        out["Head"] = tree.names[head]
        before = chain[:chain.index(head)]
        named = [c for c in before if _has(tree.names[c], _NECK_WORDS)]
        if named or before:
            out["Neck"] = tree.names[(named or before)[-1]]
    return out
