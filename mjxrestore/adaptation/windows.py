"""Long clips adapted as overlapping windows, stitched back into one motion.

One controller rarely tracks a 30-s capture from its first frame to its last: a single failure
ends the rollout, and after it `adapt` can only hand back the input's frames. Split into windows
of a few seconds (`adapt.window_s`), each window is a short clip of its own: `adapt_many` adapts
them side by side (every window starts from the reference state at its first frame), and their
restored motions are joined with a cross-fade over the frames consecutive windows share
(`adapt.window_overlap_s`). Inside a window the motion is simulated; over an overlap it is a
blend of two simulations that track the same reference frames (the whole simulated motion, kept
for scoring, cuts to the next window after one that fell instead of blending the fall).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mjxrestore.motion.clip import Clip
from mjxrestore.motion.processing import np_slerp


def window_frames(window_s: float, overlap_s: float, fps: float) -> tuple[int, int]:
    """(window, overlap) in frames at `fps` for `adapt.window_s` / `adapt.window_overlap_s`: a
    window of at least one frame, an overlap shorter than it."""
    window = max(int(round(window_s * fps)), 1)
    return window, min(int(round(overlap_s * fps)), window - 1)


def split_windows(num_frames: int, window: int, overlap: int) -> list[tuple[int, int]]:
    """[start, stop) frame ranges of `window` frames covering `num_frames`, consecutive ones
    sharing at least `overlap` frames; the last ends at the clip's end (so it may share more).
    A clip no longer than one window is one range."""
    if window < 1 or overlap < 0 or overlap >= window:
        raise ValueError(f"split_windows: need window >= 1 and 0 <= overlap < window, got "
                         f"window {window}, overlap {overlap}")
    if num_frames <= window:
        return [(0, num_frames)]
    step = window - overlap
    ranges = []
    start = 0
    while start + window < num_frames:
        ranges.append((start, start + window))
        start += step
    ranges.append((num_frames - window, num_frames))
    return ranges


def stitch(parts: Sequence[Clip], ranges: Sequence[tuple[int, int]], source: Clip,
           meta: dict | None = None, blend: Sequence[bool] | None = None) -> Clip:
    """One clip of `source`'s length and fps from the windows' clips `parts` (part k covers
    frames ranges[k]): each frame from the one window that covers it, and over an overlap a
    linear cross-fade (root translation) / slerp (rotations) from the earlier window to the
    later one. `blend[k - 1]` False cuts instead at seam k: the frames part k shares with the
    earlier ones are part k's (for simulated motions after a window that fell: a cross-fade from
    a body on the floor to one standing at the next window's start sinks it through the floor)."""
    T = source.num_frames
    if len(parts) != len(ranges) or not ranges or ranges[0][0] != 0 or ranges[-1][1] != T:
        raise ValueError(f"stitch: {len(parts)} parts for ranges {list(ranges)} do not cover "
                         f"{T} frames")
    blend = [True] * (len(parts) - 1) if blend is None else list(blend)
    if len(blend) != len(parts) - 1:
        raise ValueError(f"stitch: {len(blend)} blend flags for {len(parts) - 1} seams")
    root = np.zeros((T, 3), np.float32)
    rot = np.zeros((T, 24, 4), np.float32)
    done = 0  # frames [0, done) are filled
    for k, (part, (s, e)) in enumerate(zip(parts, ranges)):
        if part.num_frames != e - s:
            raise ValueError(f"stitch: a part of {part.num_frames} frames for range ({s}, {e})")
        if s > done:
            raise ValueError(f"stitch: frames {done}..{s} are in no window")
        r, q = np.asarray(part.root_pos), np.asarray(part.local_rot)
        n = done - s  # frames shared with what is filled
        if n > 0 and not blend[k - 1]:
            root[s:done], rot[s:done] = r[:n], q[:n]
        elif n > 0:
            w = (np.arange(n, dtype=np.float32) + 1.0) / (n + 1.0)  # weight of the later window
            root[s:done] = (1.0 - w)[:, None] * root[s:done] + w[:, None] * r[:n]
            rot[s:done] = np_slerp(rot[s:done], q[:n], np.broadcast_to(w[:, None], (n, 24)))
        root[done:e] = r[n:]
        rot[done:e] = q[n:]
        done = max(done, e)
    return Clip(source.fps, root, rot, betas=source.betas,
                meta={**dict(source.meta), **(meta or {})},
                source=str(source.meta.get("source", source.name)))
