"""The per-segment guard: a regenerated segment replaces the slerp fill only where the video says
it is better.

The in-betweener learns from the motion it was trained on; on motion unlike it, its segments can
be further from the truth than slerp across the gap (on four unseen 5-s takes, 84 against 31 mm).
So that the regenerated frames can never make a correction worse than the baseline where the video
can tell, each segment keeps the fill that agrees with the video better: the mean over the
segment's frames of the whole-body OKS of the projected keypoints against the detections, and of
the share of body-surface points inside the mask (`detect`'s scores, after the same drift
alignment), averaged over the signals given. A regenerated segment is also refused where it
leaves the context implausibly: a root faster than `guard_max_root_speed` anywhere in or at the
borders of the segment, or joints on average further than `guard_max_offset` from the slerp fill.
The fit to the video then starts from the chosen fill.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mjxrestore.correction.config import CorrectConfig
from mjxrestore.correction.detect import Detection, detect
from mjxrestore.motion.kinematics import joint_positions


class SegmentChoice(NamedTuple):
    """One segment's decision: the fill kept ("diffusion" or "interpolate"), why, and the video
    agreement of both fills (NaN where the segment has no evidence)."""

    start: int
    end: int
    method: str
    reason: str
    agreement_diffusion: float
    agreement_interpolate: float


def video_agreement(det: Detection, start: int, end: int) -> float:
    """Mean of the segment's OKS and mask share (each averaged over the frames with evidence),
    over the signals that have evidence there; NaN where neither has."""
    parts = []
    for x in (det.oks, det.mask_share):
        x = np.asarray(x, np.float64)[start:end]
        if np.any(np.isfinite(x)):
            parts.append(float(np.nanmean(x)))
    return float(np.mean(parts)) if parts else float("nan")


def _max_root_speed(root: np.ndarray, lo: int, hi: int, fps: float) -> float:
    """Fastest root speed (m/s) over the steps into, within and out of frames [lo, hi)."""
    a, b = max(lo - 1, 0), min(hi + 1, root.shape[0])
    if b - a < 2:
        return 0.0
    return float(np.max(np.linalg.norm(np.diff(root[a:b], axis=0), axis=-1)) * fps)


def choose_segments(slerp, regenerated, segments, border: int, masks, keypoints, camera,
                    cfg: CorrectConfig):
    """The clip that keeps, per segment, the regenerated frames or the slerp fill.

    Args:
      slerp, regenerated: the clip with every segment filled by `interpolate_segments` and by the
        in-betweener (same frames outside the segments and their `border` cross-fade frames).
      segments: [(start, end)] the detected segments; border: frames each segment's regenerated
        span is widened by on each side (`inbetween.border_frames`).
      masks, keypoints, camera: the video signals `detect` takes (arrays, or None).
    Returns:
      (clip, [SegmentChoice] in segment order).
    """
    T = slerp.num_frames
    det_d = detect(regenerated, masks, keypoints, camera, cfg)
    det_s = detect(slerp, masks, keypoints, camera, cfg)
    pos_d = np.asarray(joint_positions(regenerated))
    pos_s = np.asarray(joint_positions(slerp))
    root_d = np.asarray(regenerated.root_pos, np.float64)
    choices = []
    for s, e in segments:
        lo, hi = max(s - border, 0), min(e + border, T)
        a_d, a_s = video_agreement(det_d, s, e), video_agreement(det_s, s, e)
        speed = _max_root_speed(root_d, lo, hi, slerp.fps)
        offset = float(np.linalg.norm(pos_d[s:e] - pos_s[s:e], axis=-1).mean())
        if speed > cfg.guard_max_root_speed:
            method, why = "interpolate", (f"regenerated root reaches {speed:.1f} m/s "
                                          f"(> guard_max_root_speed {cfg.guard_max_root_speed:g})")
        elif offset > cfg.guard_max_offset:
            method, why = "interpolate", (f"regenerated joints {offset:.2f} m from the slerp fill "
                                          f"(> guard_max_offset {cfg.guard_max_offset:g})")
        elif not np.isfinite(a_d) or not np.isfinite(a_s):
            method, why = "interpolate", "no video evidence in the segment to prefer a fill by"
        elif a_d > a_s + cfg.guard_margin:
            method, why = "diffusion", f"agrees with the video better ({a_d:.3f} vs {a_s:.3f})"
        else:
            method, why = "interpolate", (f"regenerated frames agree no better with the video "
                                          f"({a_d:.3f} vs {a_s:.3f})")
        choices.append(SegmentChoice(s, e, method, why, a_d, a_s))

    # Frames of kept segments (with their cross-fade borders) come from the regenerated clip,
    # the rest from the slerp clip, which equals the input outside its segments.
    take = np.zeros(T, bool)
    for c in choices:
        if c.method == "diffusion":
            take[max(c.start - border, 0):min(c.end + border, T)] = True
    for c in choices:  # a refused segment's own frames are slerp even inside a neighbour's border
        if c.method == "interpolate":
            take[c.start:c.end] = False
    root = np.where(take[:, None], np.asarray(regenerated.root_pos), np.asarray(slerp.root_pos))
    rot = np.where(take[:, None, None], np.asarray(regenerated.local_rot),
                   np.asarray(slerp.local_rot))
    kept = sum(c.method == "diffusion" for c in choices)
    out = slerp.replace(root_pos=root.astype(np.float32), local_rot=rot.astype(np.float32),
                        source=f"guarded({regenerated.name}: {kept}/{len(choices)} segments)")
    return out, choices
