"""Augmentations of a motion library that keep the motion real: the same motion played faster
or slower (time scaling), besides left/right mirroring (`processing.mirror`).

Why only these: the imitation env observes the body and its targets in the heading frame of the
humanoid and rewards errors that a rotation about the vertical or a horizontal shift leaves
unchanged (tests/test_env.py), so copies of a clip turned to another heading or started elsewhere
on the floor would train the policy on exactly the same inputs. A change of speed is new motion:
other velocities, other contact timing, the same poses and bone lengths. Scales of 0.8-1.25 stay
within what a person does (a walk at 0.8x is a slower walk, not slow motion).
"""

from __future__ import annotations

from collections.abc import Sequence

from mjxrestore.motion.clip import Clip
from mjxrestore.motion.processing import resample


def time_scale(clip: Clip, factor: float) -> Clip:
    """The clip played `factor` times as fast (1.25: a quarter faster, 4/5 of the duration), at
    its own frame rate: the frames re-timed, then resampled back to `clip.fps` (slerp of the
    rotations, linear root). Poses and bone lengths are the input's; contacts keep their place
    and last 1/factor as long. The name gets a `_x<factor>` suffix."""
    factor = float(factor)
    if not 0.25 <= factor <= 4.0:
        raise ValueError(f"time_scale: factor must be in [0.25, 4] (the motion played that many "
                         f"times as fast), got {factor!r}")
    if abs(factor - 1.0) < 1e-9:
        return clip
    fast = resample(clip.replace(fps=clip.fps * factor), clip.fps)
    meta = {"name": f"{clip.name}_x{factor:g}", "time_scale": factor}
    return fast.replace(meta=meta, source=str(clip.meta.get("source", clip.name)))


def time_scaled_copies(clips: Sequence[Clip], factors: Sequence[float]) -> list[Clip]:
    """Every clip at every factor (factors of 1 skipped), in clip order: the augmentation
    `train.time_scales` adds to the training library."""
    return [time_scale(c, f) for c in clips for f in factors if abs(float(f) - 1.0) > 1e-9]
