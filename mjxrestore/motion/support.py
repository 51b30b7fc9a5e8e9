"""Where a clip meets the floor: the spans a flat floor cannot carry (the body stays clear of the
ground for longer than any jump lasts), and the height at which its body stands (`floor_offset`,
`grounded`).

The simulation has only the floor plane. A capture of someone on a box, stairs or a climbing
frame (CMU 01_03 stands on playground equipment about 0.8 m up, twice, for 7 and 5 s) cannot be
tracked there: the simulated body stays on the floor, and no controller, pretrained or adapted,
follows the reference up. A video capture whose root drifts upwards for a while looks the same
(and there the floor is right). Flight is told apart from support by time:
a standing jump that leaves the ground for a whole second would lift the centre of mass by
g t^2 / 8 = 1.2 m, beyond any human, while the flights of the shipped acrobatic clips last under
half a second.
"""

from __future__ import annotations

import numpy as np

from mjxrestore.humanoid.skeleton import REST_OFFSETS
from mjxrestore.metrics.body import lowest_point_height
from mjxrestore.motion.processing import np_forward_kinematics, np_joint_positions, shift_world

# A video estimate's depth error puts the whole body a few centimetres into (or above) the floor.
# The level the body stands at is this quantile of its per-frame lowest point: flights lie above
# it, single frames of noise below it. Low, because a clean run is in flight for most frames
# (its 25 % quantile is 37 mm up, its 10 % 23 mm).
GROUND_QUANTILE = 0.1
CLEARANCE_M = 0.3      # every joint centre this far above the floor: nothing of the body on it
MAX_FLIGHT_S = 1.0     # longer clear of the floor than this: carried by something, not a jump


def lowest_joint_height(clip) -> np.ndarray:
    """Per-frame height [T] (m) of the clip's lowest joint centre above the floor (z = 0)."""
    pos = np_joint_positions(np.asarray(clip.root_pos), np.asarray(clip.local_rot), REST_OFFSETS)
    return pos[..., 2].min(axis=-1)


def off_floor_spans(lowest_z, fps: float, clearance: float = CLEARANCE_M,
                    max_flight_s: float = MAX_FLIGHT_S) -> list[tuple[int, int]]:
    """Frame spans [start, end) in which the lowest joint centre (`lowest_z` [T], m) stays more
    than `clearance` above the floor for longer than `max_flight_s`."""
    high = np.asarray(lowest_z) > clearance
    spans, start = [], None
    for t, h in enumerate(np.append(high, False)):
        if h and start is None:
            start = t
        elif not h and start is not None:
            if (t - start) / fps > max_flight_s:
                spans.append((start, t))
            start = None
    return spans


def elevated_spans(clip, clearance: float = CLEARANCE_M,
                   max_flight_s: float = MAX_FLIGHT_S) -> list[tuple[int, int]]:
    """Frame spans [start, end) in which every joint centre stays more than `clearance` m above the
    floor for longer than `max_flight_s` (the motion rests on something other than the floor, or
    floats); empty for a clip the floor can carry."""
    return off_floor_spans(lowest_joint_height(clip), clip.fps, clearance, max_flight_s)


def in_seconds(spans, fps: float) -> list[list[float]]:
    """Frame spans as [[start_s, end_s], ...] (what summary.json and `info --json` hold)."""
    return [[a / fps, b / fps] for a, b in spans]


def describe(seconds) -> str:
    """'3.7-11.1 s, 21.1-26.6 s' of spans in seconds."""
    return ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in seconds)


def elevated_notice(clip, spans, who: str) -> str:
    """One line for the user about `spans` of `clip` (from `elevated_spans`)."""
    total = sum(b - a for a, b in spans) / clip.fps
    return (f"{who}: {clip.name}: the body stays over {CLEARANCE_M:.1f} m above the floor for "
            f"longer than a jump at {describe(in_seconds(spans, clip.fps))} ({total:.1f} s of "
            f"{clip.duration:.1f} s): the person "
            "rests on something (a box, stairs, equipment) or the capture floats there; the "
            "simulation has only the floor, so the simulated body cannot follow the input's "
            "height there, and where it falls behind by more than the tracking threshold the "
            "restored clip keeps the input's frames")


GROUND_WINDOW_S = 1.0  # the level is taken over this long around each frame: twice a long flight


def lowest_point_heights(clip) -> np.ndarray:
    """Per-frame height [T] (m) of the lowest point of the clip's capsule body
    (`metrics.body.lowest_point_height`, the body the physical metrics measure)."""
    pos, rot = np_forward_kinematics(np.asarray(clip.root_pos), np.asarray(clip.local_rot),
                                     REST_OFFSETS)
    return np.asarray(lowest_point_height(pos.astype(np.float32), rot.astype(np.float32)))


def floor_offset(clip, quantile: float = GROUND_QUANTILE,
                 window_s: float = GROUND_WINDOW_S) -> np.ndarray:
    """Per-frame height [T] (m) above the floor at which the clip's body stands: the `quantile`
    of its lowest point over the `window_s` around each frame, then averaged over the same
    window so that it changes smoothly. Negative: the feet sink into the floor. A video
    estimate's depth error changes over a clip (the README's degraded walk stands 4.4 cm deep at
    first, 2 cm later, and its repaired burst 7 cm), so one shift for the whole clip lifts
    some frames off the floor."""
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"floor_offset: quantile must be in [0, 1], got {quantile!r}")
    low = lowest_point_heights(clip)
    half = max(1, int(round(window_s * clip.fps / 2)))
    return _window_mean(_window_quantile(low, half, quantile), half)


def _window_quantile(x: np.ndarray, half: int, q: float) -> np.ndarray:
    """The q-quantile of x over [t - half, t + half] for each t, the window cut at the ends:
    vectorised over the full windows (a long batch of clips runs this per clip), the few cut
    ones at the ends one by one."""
    T = len(x)
    out = np.empty(T)
    if T > 2 * half:
        out[half:T - half] = np.quantile(
            np.lib.stride_tricks.sliding_window_view(x, 2 * half + 1), q, axis=-1)
    for t in [*range(min(half, T)), *range(max(half, T - half), T)]:
        out[t] = np.quantile(x[max(0, t - half):t + half + 1], q)
    return out


def _window_mean(x: np.ndarray, half: int) -> np.ndarray:
    """The mean of x over [t - half, t + half] for each t, the window cut at the ends."""
    c = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    t = np.arange(len(x))
    lo, hi = np.maximum(0, t - half), np.minimum(len(x), t + half + 1)
    return (c[hi] - c[lo]) / (hi - lo)


def grounded(clip, quantile: float = GROUND_QUANTILE, window_s: float = GROUND_WINDOW_S):
    """The clip lifted onto the floor where its body stands below it (`floor_offset` < 0): a
    reference sunk into the floor asks a simulated body for poses the floor does not allow (the
    README's degraded walk, 2-7 cm deep, was lost after its burst on stiff contacts and tracked
    from the first iteration when lifted). Frames above the floor are left alone: the floor
    stops a body going down, not up, and a clean run's low frames are still 23 mm up. The
    largest lift (m) is `meta['ground_shift_m']`; a camera in the clip's extras moves with it, so
    the body projects where it did.

    Unlike `processing.ground_align` (at import: one shift up or down putting a clean capture's
    soles on the floor, for a file whose floor is elsewhere), this only lifts, frame by frame, and
    measures the whole body (a crawl or a roll lies on the floor with its feet up)."""
    lift = np.maximum(0.0, -floor_offset(clip, quantile, window_s))
    if not lift.any():
        return clip
    root = np.asarray(clip.root_pos, dtype=np.float32).copy()
    root[:, 2] += lift.astype(np.float32)
    meta = dict(clip.meta)
    meta["ground_shift_m"] = float(lift.max())
    shift = np.zeros((clip.num_frames, 3))
    shift[:, 2] = lift
    return clip.replace(root_pos=root, meta=meta, extras=shift_world(clip.extras, shift))
