"""A source rig (the skeleton a BVH or DeepMimic file brings) and how its joints map onto SMPL-24.

`SourceRig` validates the skeleton (names, parents before children, rest offsets). Joint maps are
`{smpl_joint: source_joint}` dicts; the built-in ones live in `rig_maps/*.yaml` and are chosen by
matching joint names (`choose_map`); a rig none fits is mapped from its tree (`automap.auto_map`).
`retarget` turns a rig's motion into SMPL-24 with such a map.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Mapping

import numpy as np
import yaml

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion import automap
from mjxrestore.motion.clip import ClipError

RIG_MAPS_DIR = pathlib.Path(__file__).resolve().parent / "rig_maps"
# Built-in maps in the order ties are broken (the fullest fitting map wins).
BUILTIN_MAPS: tuple[str, ...] = ("smpl", "cmu", "mixamo", "lafan")
# A rig must map these for the retargeter to place the body: root, both legs (scale, left).
CORE_JOINTS: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle")

@dataclasses.dataclass(frozen=True)
class SourceRig:
    """A source skeleton: joint names, parents (each parent listed before its children) and rest
    offsets [J, 3] from the parent, in the source's units and axes; offsets[0] is the root's rest
    position (usually zero). In the rest pose every joint frame is aligned with the source world (as
    in BVH)."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    source: str = "<rig>"

    def __post_init__(self):
        names, parents = tuple(self.names), tuple(int(p) for p in self.parents)
        off = np.asarray(self.offsets, dtype=np.float64)
        if len(parents) != len(names) or off.shape != (len(names), 3):
            raise ClipError(f"{self.source}: field 'skeleton': {len(names)} joints need "
                            f"{len(names)} parents and offsets [{len(names)}, 3], got "
                            f"{len(parents)} and {list(off.shape)}")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ClipError(f"{self.source}: field 'skeleton': duplicate joint names {dup}")
        for j, p in enumerate(parents):
            if (j == 0 and p != -1) or (j > 0 and not 0 <= p < j):
                raise ClipError(f"{self.source}: field 'skeleton': joint {names[j]!r} has parent "
                                f"index {p}; expected the root first and parents before children")
        if not np.all(np.isfinite(off)):
            raise ClipError(f"{self.source}: field 'skeleton': offsets contain NaN/inf")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", off)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def rest_positions(self) -> np.ndarray:
        """Rest joint positions [J, 3] in source units and axes."""
        pos = np.zeros((self.num_joints, 3))
        pos[0] = self.offsets[0]
        for j in range(1, self.num_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def first_children(self) -> list[int]:
        """Each joint's first child (-1 for leaves): the chain followed past zero-length bones."""
        out = [-1] * self.num_joints
        for j in range(self.num_joints - 1, 0, -1):
            out[self.parents[j]] = j
        return out


# --- joint maps ---------------------------------------------------------------------------------


def _bare(name: str) -> str:
    """Joint name without a 'namespace:' prefix, lower case (Mixamo's 'mixamorig:Hips' -> 'hips')."""
    return name.rsplit(":", 1)[-1].strip().lower()


def load_rig_map(path: str | os.PathLike) -> dict[str, str]:
    """A YAML joint map {smpl_joint: source_joint}; null values mean unmapped."""
    path = os.fspath(path)
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as e:
        raise ClipError(f"{path}: cannot read the joint map as YAML: {e}") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise ClipError(f"{path}: a joint map must be a YAML mapping {{smpl_joint: source_joint}}, "
                        f"got {type(data).__name__}")
    bad = {k: v for k, v in data.items() if v is not None and not isinstance(v, str)}
    if bad:
        raise ClipError(f"{path}: joint map values must be source joint names, got {bad}")
    return {k: v for k, v in data.items() if v is not None}


def builtin_map(name: str) -> dict[str, str]:
    if name not in BUILTIN_MAPS:
        raise ValueError(f"unknown built-in rig map {name!r}; built-in maps: {list(BUILTIN_MAPS)}")
    return load_rig_map(RIG_MAPS_DIR / f"{name}.yaml")


def _describe_rig(rig: SourceRig) -> str:
    return ", ".join(rig.names)


def _how_to_map(rig: SourceRig) -> str:
    return (f"the rig's joints are: {_describe_rig(rig)}. Supply a joint map: a YAML file of "
            f"'smpl_joint: source_joint' lines (SMPL joints: {', '.join(S.JOINT_NAMES)}; at least "
            f"{', '.join(CORE_JOINTS)}), passed as rig_map='map.yaml' (or a dict)")


def resolve_map(rig: SourceRig, joint_map: Mapping[str, str], map_source: str = "joint map",
                strict: bool = True) -> dict[str, str]:
    """Check a user map against SMPL and the rig; return it with the rig's exact joint names.

    Names are matched exactly first, then ignoring case and any 'namespace:' prefix. With
    `strict=False` entries naming joints the rig lacks are dropped (built-in maps) instead of failing.
    """
    unknown = sorted(k for k in joint_map if k not in S.JOINT_INDEX)
    if unknown:
        raise ClipError(f"{map_source}: unknown SMPL joint names {unknown}; the SMPL-24 joints are "
                        f"{', '.join(S.JOINT_NAMES)}")
    bare = {}
    for n in rig.names:
        bare.setdefault(_bare(n), n)
    out, missing = {}, []
    for smpl, src in joint_map.items():
        name = src if src in rig.names else bare.get(_bare(src))
        if name is None:
            missing.append(f"{smpl}: {src}")
        else:
            out[smpl] = name
    if missing and strict:
        raise ClipError(f"{rig.source}: {map_source} names joints the rig does not have "
                        f"({'; '.join(missing)}); {_how_to_map(rig)}")
    lacking = [j for j in CORE_JOINTS if j not in out]
    if lacking:
        raise ClipError(f"{rig.source}: {map_source} does not map the SMPL joints {lacking}, which "
                        f"the retargeter needs; {_how_to_map(rig)}")
    return out


def choose_map(rig: SourceRig) -> tuple[str, dict[str, str]]:
    """The built-in map that fits the rig best: it must find every core joint; among those, the one
    that finds most of its joints wins. When none fits, the map `automap.auto_map` reads off the
    rig's tree ('auto'). Raises ClipError listing the rig's joints when that fails too."""
    best, best_score, tried = None, -1, []
    for name in BUILTIN_MAPS:
        full = builtin_map(name)
        try:
            found = resolve_map(rig, full, f"built-in map '{name}'", strict=False)
        except ClipError:
            bare = {_bare(n) for n in rig.names}
            lacks = [v for k, v in full.items() if k in CORE_JOINTS and _bare(v) not in bare]
            tried.append(f"{name} lacks {lacks}")
            continue
        if len(found) > best_score:
            best, best_score = (name, found), len(found)
    if best is None:
        try:
            found = automap.auto_map(rig.names, rig.parents, rig.offsets, rig.source)
            return "auto", resolve_map(rig, found, "automatic joint map")
        except ClipError as e:
            raise ClipError(f"{rig.source}: unknown rig: no built-in joint map fits "
                            f"({'; '.join(tried)}), and {str(e).split(': ', 1)[-1]}; "
                            f"{_how_to_map(rig)}") from None
    return best


def format_rig_map(joint_map: Mapping[str, str], title: str = "") -> str:
    """A joint map as the YAML `load_rig_map` reads: every SMPL-24 joint in SMPL order, the ones
    left unmapped as null (they follow their parent), `title` as a leading comment."""
    lines = [f"# {line}" for line in title.splitlines()]
    lines.append("# SMPL-24 joint: the rig's joint (null: unmapped, follows its parent)")
    for name in S.JOINT_NAMES:
        src = joint_map.get(name)
        lines.append(f"{name}: {yaml.safe_dump(src, default_style=None).strip().splitlines()[0]}"
                     if src is not None else f"{name}: null")
    return "\n".join(lines) + "\n"


def get_map(rig: SourceRig, rig_map=None) -> tuple[str, dict[str, str]]:
    """(name, resolved map) from a user map (YAML path or dict), a built-in name, or automatic."""
    if rig_map is None:
        return choose_map(rig)
    if isinstance(rig_map, str) and rig_map in BUILTIN_MAPS:
        return rig_map, resolve_map(rig, builtin_map(rig_map), f"built-in map '{rig_map}'",
                                    strict=False)
    if isinstance(rig_map, (str, os.PathLike)):
        path = os.fspath(rig_map)
        if not os.path.exists(path):
            raise ClipError(f"{path}: no such joint map file (or built-in map: "
                            f"{list(BUILTIN_MAPS)})")
        return f"file:{path}", resolve_map(rig, load_rig_map(path), f"joint map {path}")
    if isinstance(rig_map, Mapping):
        return "user", resolve_map(rig, dict(rig_map), "joint map")
    raise ClipError(f"{rig.source}: rig_map must be a YAML path, a built-in name "
                    f"{list(BUILTIN_MAPS)} or a dict, got {type(rig_map).__name__}")
