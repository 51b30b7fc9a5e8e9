"""Restoration stages a benchmark runs, by name: a registry name -> callable(clip, info) -> Clip.

A stage gets the degraded clip (carrying its camera as extras) and the degradation's `info` (video
signals: masks [T,H,W], keypoints [T,17,3], camera; and, for analysis only, the flawed flags) and
returns the restored clip with the same number of frames at the same fps. A stage that simulates
may report a failed rollout (the humanoid fell or was terminated) as `meta["success"] = 0`.

Entries are callables or "module:function" strings imported on first use, so stages that live in
modules above this one (correction/, adaptation/) are found without importing them here. Names
joined by "+" run left to right: "mcm+ptm" is MCM's correction, then PTM's simulation of the
corrected clip.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping

from mjxrestore.motion.clip import Clip

StageFn = Callable[[Clip, Mapping], Clip]


class StageError(ValueError):
    """A stage name that is unknown, cannot be loaded, or a stage that returned a bad clip."""


def identity(clip: Clip, info: Mapping) -> Clip:
    """Stage 'none': the degraded input itself (the table's "input" row)."""
    return clip


STAGES: dict[str, StageFn | str] = {
    "none": identity,
    "mcm": "mjxrestore.correction:benchmark_stage",
    "mcm_masks": "mjxrestore.correction:benchmark_stage_masks",  # Table 5: mask-based detection
    "mcm_keypoints": "mjxrestore.correction:benchmark_stage_keypoints",  # keypoint-based
    "ptm": "mjxrestore.adaptation:benchmark_stage",
}


def register_stage(name: str, fn: StageFn | str) -> None:
    """Add (or replace) a stage; `fn` a callable(clip, info) -> Clip or a "module:function" path."""
    if not name or "+" in name or "," in name:
        raise StageError(f"stage name must be non-empty without '+' or ',', got {name!r}")
    if not (callable(fn) or (isinstance(fn, str) and ":" in fn)):
        raise StageError(f"stage '{name}': expected a callable or 'module:function', got {fn!r}")
    STAGES[name] = fn


def _load(name: str) -> StageFn:
    entry = STAGES[name]
    if callable(entry):
        return entry
    module, func = entry.split(":", 1)
    try:
        fn = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as e:
        raise StageError(f"stage '{name}' is not available: cannot load {entry} ({e}); stages "
                         f"available now: {', '.join(available_stages())}") from None
    if not callable(fn):
        raise StageError(f"stage '{name}': {entry} is not callable")
    return fn


def available_stages() -> list[str]:
    """Names of the registered stages that load in this installation."""
    out = []
    for name, entry in STAGES.items():
        if callable(entry):
            out.append(name)
            continue
        module, func = entry.split(":", 1)
        try:
            if callable(getattr(importlib.import_module(module), func, None)):
                out.append(name)
        except ImportError:
            pass
    return out


def resolve_stage(name: str) -> StageFn:
    """The callable of a stage name, composing "a+b" left to right (StageError when unknown or
    unavailable, naming what exists)."""
    parts = [p.strip() for p in name.split("+")]
    unknown = [p for p in parts if p not in STAGES]
    if not name.strip() or unknown:
        raise StageError(f"unknown stage {unknown[0] if unknown else name!r} in {name!r}; known "
                         f"stages: {', '.join(STAGES)} (available now: "
                         f"{', '.join(available_stages())}); join names with '+' to chain them")
    fns = [_load(p) for p in parts]

    def run(clip: Clip, info: Mapping) -> Clip:
        for part, fn in zip(parts, fns):
            out = fn(clip, info)
            if not isinstance(out, Clip):
                raise StageError(f"stage '{part}' returned {type(out).__name__}, expected a Clip")
            if out.num_frames != clip.num_frames or abs(out.fps - clip.fps) > 1e-9:
                raise StageError(f"stage '{part}' returned {out.num_frames} frames at {out.fps:g} "
                                 f"fps for an input of {clip.num_frames} at {clip.fps:g}; stages "
                                 f"must keep the clip's length and rate")
            clip = out
        return clip

    run.__name__ = f"stage[{name}]"
    return run
