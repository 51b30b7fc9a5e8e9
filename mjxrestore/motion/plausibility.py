"""Does an imported clip look like a human body? The check every retargeting import ends with.

An importer that guesses axes, units and joint roles can be wrong in ways that still give a clip
(LAFAN1 through a rest-pose reading of "up": the body lying horizontal, the root 0.1-6.4 m high).
A wrong clip that loads "successfully" is the worst outcome, so each import is checked for what
every human capture shows, on the SMPL-24 joint positions (z up, metres):

- the trunk (pelvis -> neck) is upright in some frames, or the body stays near the floor (lying,
  crawling); a clip that turns over (flips, rolls, get-ups) must still stand or lie at some point;
- in upright frames the head is above the pelvis and a foot is the lowest joint;
- a body that lies throughout keeps its pelvis within 1 m of one height (a walk read with the
  wrong up axis lies and "rises" by the distance walked);
- on a grounded clip (the soles' floor at z = 0) no joint is far below the floor in the median
  frame, upright frames carry the pelvis at a standing-to-sitting height (0.35-1.6 m) and the
  pelvis does not rise beyond 2 m for more than 5 % of the clip.

The thresholds have margin on every shipped clip (the acrobatic DeepMimic ones included: the
backflip is upright in 60 % of its frames, the crawl near the floor in all, getup_faceup sits
with an upright trunk and the pelvis at 0.44 m). A failure is a ClipError that says what looks
wrong and what to try.
"""

from __future__ import annotations

import numpy as np

from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.processing import np_joint_positions

UPRIGHT_COS = np.cos(np.radians(45.0))  # trunk within 45 degrees of vertical
NEAR_FLOOR_M = 0.8      # every joint below this: lying, crawling, sitting on the floor
MIN_UPRIGHT = 0.05      # share of frames upright, below which the body must stay near the floor
MIN_NEAR_FLOOR = 0.8    # share of frames near the floor for a clip that is never upright
MIN_FEET_LOWEST = 0.75  # share of upright frames whose lowest joint is an ankle or a toe
MIN_HEAD_ABOVE = 0.75   # share of upright frames with the head above the pelvis
PELVIS_RANGE_M = (0.35, 1.6)  # pelvis height of an upright trunk, standing to sitting
MIN_PELVIS_IN_RANGE = 0.4     # share of upright frames with the pelvis in that range
MAX_PELVIS_M = 2.0      # 95th percentile of the pelvis height
BELOW_FLOOR_M = 0.15    # a joint centre this far below the grounded floor in the median frame
MAX_LYING_RISE_M = 1.0  # pelvis height range (5th-95th percentile) of a body that lies throughout

_FEET = [S.JOINT_INDEX[n] for n in ("L_Ankle", "R_Ankle", "L_Foot", "R_Foot")]


def _trunk_cos(pos: np.ndarray) -> np.ndarray:
    """Cosine [T] between the trunk (pelvis -> neck) and the vertical."""
    trunk = pos[:, S.JOINT_INDEX["Neck"]] - pos[:, S.JOINT_INDEX["Pelvis"]]
    return trunk[:, 2] / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-9)


def body_problems(pos: np.ndarray, grounded: bool = True) -> list[str]:
    """What looks wrong with joint positions [T, 24, 3] (z up, m) as a human body; [] when
    nothing does. `grounded`: the floor is z = 0 (heights are checked)."""
    pos = np.asarray(pos, dtype=np.float64)
    pelvis = pos[:, S.JOINT_INDEX["Pelvis"]]
    cos = _trunk_cos(pos)
    upright = cos > UPRIGHT_COS
    near_floor = pos[..., 2].max(axis=-1) - pos[..., 2].min(axis=-1) < NEAR_FLOOR_M
    out = []
    if grounded:
        near_floor = pos[..., 2].max(axis=-1) < NEAR_FLOOR_M
        low = float(np.median(pos[..., 2].min(axis=-1)))
        if low < -BELOW_FLOOR_M:
            lowest = S.JOINT_NAMES[int(np.bincount(pos[..., 2].argmin(axis=-1)).argmax())]
            out.append(f"the body reaches {-low:.2f} m below the floor its feet stand on "
                       f"(median frame, mostly the {lowest}): it stands upside down or the feet "
                       f"are not where the legs end")
            return out
    tilt = np.degrees(np.arccos(np.clip(np.median(cos), -1.0, 1.0)))
    rise = float(np.percentile(pelvis[:, 2], 95) - np.percentile(pelvis[:, 2], 5))
    lying = upright.mean() < MIN_UPRIGHT and near_floor.mean() >= MIN_NEAR_FLOOR
    if lying and rise > MAX_LYING_RISE_M:
        out.append(f"the body lies (upright in {upright.mean():.0%} of the frames) yet its pelvis "
                   f"travels {rise:.1f} m up and down (5th-95th percentile): a motion read with "
                   f"the wrong up axis moves along what it takes for vertical")
        return out
    if upright.mean() < MIN_UPRIGHT and near_floor.mean() < MIN_NEAR_FLOOR:
        out.append(f"the body is never upright: the trunk (pelvis -> neck) is upright in "
                   f"{upright.mean():.0%} of the frames and tilted {tilt:.0f} degrees from "
                   f"vertical in the median frame, yet it is near the floor in only "
                   f"{near_floor.mean():.0%} (a body lying or crawling stays there)")
        return out  # the checks below need upright frames
    if upright.any():
        lowest = pos[upright, :, 2].argmin(axis=-1)
        feet = np.isin(lowest, _FEET).mean()
        if feet < MIN_FEET_LOWEST:
            common = np.bincount(lowest, minlength=S.NUM_JOINTS).argsort()[::-1][:2]
            names = [S.JOINT_NAMES[j] for j in common]
            out.append(f"in the upright frames a foot is the lowest joint in only {feet:.0%} "
                       f"(mostly {', '.join(names)}): the legs do not reach the floor")
        head = (pos[upright, S.JOINT_INDEX["Head"], 2] > pelvis[upright, 2]).mean()
        if head < MIN_HEAD_ABOVE:
            out.append(f"in the upright frames the head is above the pelvis in only {head:.0%}")
        if grounded:
            lo, hi = PELVIS_RANGE_M
            z = pelvis[upright, 2]
            share = ((z > lo) & (z < hi)).mean()
            if share < MIN_PELVIS_IN_RANGE:
                out.append(f"with the trunk upright the pelvis is {np.median(z):.2f} m above the "
                           f"floor (median; {share:.0%} of those frames have it at a person's "
                           f"{lo:g}-{hi:g} m)")
    if grounded:
        top = float(np.percentile(pelvis[:, 2], 95))
        if top > MAX_PELVIS_M:
            out.append(f"the pelvis rises to {top:.2f} m above the floor (95th percentile; "
                       f"{pelvis[:, 2].min():.2f}-{pelvis[:, 2].max():.2f} m over the clip)")
    return out


def upright_share(pos: np.ndarray) -> float:
    """Share of frames whose trunk (pelvis -> neck) is within 45 degrees of vertical."""
    return float((_trunk_cos(np.asarray(pos, dtype=np.float64)) > UPRIGHT_COS).mean())


def check_clip(clip: Clip, source: str, grounded: bool = True, hint: str = "",
               floor_if_lying: bool = False) -> None:
    """Raise ClipError naming `source` when the clip does not look like a human body
    (`body_problems`); `hint` says what to try (e.g. the importer's axis and unit options).
    `floor_if_lying`: heights are checked (grounded) only for a body that lies throughout - where
    only the floor tells a body lying on it from one read with the wrong up axis - so that an
    upright file whose translation does not stand it on z = 0 still imports."""
    pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                             S.REST_OFFSETS)
    if floor_if_lying:
        grounded = upright_share(pos) < MIN_UPRIGHT
    problems = body_problems(pos, grounded=grounded)
    if problems:
        raise ClipError(f"{source}: the imported motion does not look like a human body: "
                        f"{'; '.join(problems)}. {hint}".rstrip())
