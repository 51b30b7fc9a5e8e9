"""The batch plan of a dataset run: which clips share an `adapt_many` program, padded to what
length, with how many slots.

`adapt_many` pads every clip of a call to one bucketed length and vmaps one program over its
slots; each distinct (padded length, slots) is a compiled program. `restore_many` plans its
calls over all of its clips, the ones restored before included, so that a run that goes on
after a stop compiles the programs the stopped run compiled (JAX's persistent cache serves
them). Pure host arithmetic on clip lengths: no clips, no JAX.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

from mjxrestore.motion.library import bucket_length


@dataclasses.dataclass(frozen=True)
class Batch:
    """One `adapt_many` program of a plan: `indices` the clips it takes (into the planned
    lengths, ascending), `padded_to` its length in frames at the control rate (a multiple of
    the bucket that holds its longest clip), `slots` the clips it adapts at once (at most
    len(indices))."""

    indices: tuple[int, ...]
    padded_to: int
    slots: int


def length_groups(lengths: Sequence[int], bucket: int) -> list[list[int]]:
    """Indices of clips grouped by length class, shortest class first: a clip's class is the
    smallest bucket * 2**k frames that holds it. `adapt_many` pads every clip of a call to its
    longest, and each evaluation rolls out that padded length, so a dataset of 2-s clips and a
    few 40-s ones should not run as one call; one call per class costs one compiled program per
    class (at most log2(longest / bucket) + 1) and pads each clip less than 2x."""
    if bucket < 1:
        raise ValueError(f"length_groups: bucket must be >= 1, got {bucket}")
    classes: dict[int, list[int]] = {}
    for i, n in enumerate(lengths):
        k = 0
        while bucket << k < n:
            k += 1
        classes.setdefault(k, []).append(i)
    return [classes[k] for k in sorted(classes)]


def plan_batches(lengths: Sequence[int], bucket: int, slots: int | None,
                 group_lengths: bool = True, where: str = "plan_batches") -> list[Batch]:
    """The programs for clips of `lengths` (frames at the control rate, already cut to the
    window length when clips go in as windows): one per length class (`length_groups`),
    shortest first, or with `group_lengths` False one for all (padded to the longest clip).
    Each is padded to `bucket_length` of its longest clip and has min(slots, its clips) slots
    (`slots` None: all of its clips at once). No clips: no batches. `where` names the caller
    in errors."""
    if bucket < 1:
        raise ValueError(f"{where}: bucket must be >= 1, got {bucket}")
    if slots is not None and (isinstance(slots, bool) or not isinstance(slots, int)
                              or slots < 1):
        raise ValueError(f"{where}: slots must be None or an int >= 1 (clips adapted at once), "
                         f"got {slots!r}")
    if not lengths:
        return []
    groups = length_groups(lengths, bucket) if group_lengths else [list(range(len(lengths)))]
    return [Batch(tuple(g), bucket_length(max(lengths[i] for i in g), bucket),
                  min(slots or len(g), len(g))) for g in groups]
