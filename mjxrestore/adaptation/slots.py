"""The slot queue of `adapt_many`: which clip each slot of the program holds, the clips waiting
for a slot, and per clip a record of what its adaptation produced and when.

Host-side bookkeeping, no JAX: a clip leaves its slot when it succeeds or runs out of
`adapt.max_iters`, and the next clip waiting enters at that iteration, starting afresh. Its
record keeps its evaluations, the best one (rollout and parameters), its training history and
its time in the slot; `Clock` keeps the call's times, which each result's timings subtract from.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from mjxrestore.adaptation.result import AdaptResult, at_fps, restored_clip
from mjxrestore.motion.clip import Clip
from mjxrestore.rl.export import PolicyExport, PolicyHeader, PolicyParams

EVALUATION_ROW = ("iteration", "success", "tracked", "mpjpe_g", "residual_force_mean_n",
                  "residual_force_max_n")  # what AdaptResult.evaluations keeps of each


def better(ev: dict, best: dict) -> bool:
    """Evaluation order: success, then the tracked share of the clip, then lower MPJPE_g."""
    return (ev["success"], ev["tracked"], -ev["mpjpe_g"]) > (best["success"], best["tracked"],
                                                             -best["mpjpe_g"])


@dataclasses.dataclass
class Clock:
    """The call's times (time.perf_counter seconds). `origin`: the first clips' evaluation is
    done (slot spans count from here); `compile_s`: what it took to get there (states and the
    evaluation compiled); `steps`: each training step's time, the first of which compiles it,
    and `first_step`: when that first one began."""

    origin: float
    compile_s: float
    first_step: float = np.inf
    steps: list[float] = dataclasses.field(default_factory=list)

    def step_began(self) -> float:
        ts = time.perf_counter()
        self.first_step = min(self.first_step, ts)
        return ts

    def step_ended(self, began: float):
        self.steps.append(time.perf_counter() - began)

    def step_compile(self) -> float:
        """The training step's compile time: its first call less a later one's (all of a lone
        first call counts as compiling: there is no later call to subtract)."""
        s = self.steps
        return max(s[0] - float(np.median(s[1:] or [0.0])), 0.0) if s else 0.0


@dataclasses.dataclass
class ClipRecord:
    """One clip's adaptation so far. `clip` at the control rate, `source` as given (the result
    comes back at its fps); `best` the best evaluation (`better`) with its rollout's `qpos`,
    `best_params` that controller (PolicyParams on the host), `best_iteration`
    its iteration; `entered`, `left`: when the clip entered and left its slot."""

    clip: Clip
    source: Clip
    iterations: int = 0
    history: list = dataclasses.field(default_factory=list)
    evaluations: list = dataclasses.field(default_factory=list)
    best: dict = dataclasses.field(default_factory=dict)
    best_params: PolicyParams | None = None
    best_iteration: int = 0
    entered: float = 0.0
    left: float = np.nan

    @property
    def success(self) -> bool:
        """The clip is tracked to its end (by its best evaluation)."""
        return bool(self.best.get("success", False))

    def start(self, ev: dict, qpos, params: PolicyParams, now: float):
        """Iteration 0 in a slot entered at `now`: the starting controller's evaluation `ev`
        (its rollout `qpos`) and parameters."""
        self.entered = now
        self.best, self.best_params = dict(ev, qpos=qpos), params
        self.evaluations = [{k: ev[k] for k in EVALUATION_ROW}]

    def trained(self, iteration: int, metrics: dict):
        """Training iteration `iteration` (the clip's own count) ran, logging `metrics`."""
        self.iterations = iteration
        self.history.append(metrics)

    def evaluated(self, ev: dict, qpos, iteration: int) -> bool:
        """An evaluation at `iteration`; True when it is the best so far (the caller then gives
        its controller's parameters to `best_params`)."""
        self.evaluations.append({k: ev[k] for k in EVALUATION_ROW})
        if not better(ev, self.best):
            return False
        self.best, self.best_iteration = dict(ev, qpos=qpos), iteration
        return True

    def own_time(self, clock: Clock) -> float:
        """The clip's time in its slot, less the training step's compilation if it sat through
        it."""
        spent = self.left - self.entered
        compiling = self.entered <= clock.first_step < self.left
        return float(spent - (clock.step_compile() if compiling else 0.0))

    def result(self, header: PolicyHeader, clock: Clock, until: float) -> AdaptResult:
        """The clip's AdaptResult, at its source's fps: the best evaluation's rollout and
        controller; the call's compile and wall times are those of `clock` up to `until`."""
        clip, src, b = self.clip, self.source, self.best
        step_compile = clock.step_compile()
        out = restored_clip(b["qpos"], clip.num_frames, clip, b["success"], clip.fps,
                            tracked_frames=b["fail_frame"])
        sim = restored_clip(b["qpos"], clip.num_frames, clip, b["success"], clip.fps)
        if abs(src.fps - out.fps) > 1e-6:
            out, sim = at_fps(out, src), at_fps(sim, src)
        return AdaptResult(
            clip=out, success=b["success"], iterations=self.iterations,
            wall_time_s=self.own_time(clock), batch_wall_time_s=until - clock.origin - step_compile,
            compile_time_s=clock.compile_s + step_compile, tracked_fraction=b["tracked"],
            history=self.history, evaluations=self.evaluations,
            policy=PolicyExport(self.best_params, header), simulated=sim,
            best_iteration=self.best_iteration,
            slot_span_s=(float(self.entered - clock.origin), float(self.left - clock.origin)),
            residual_force_n=(b["residual_force_mean_n"], b["residual_force_max_n"]))


class SlotQueue:
    """`num_slots` slots over the clips of `records`: `clip[c]` the clip slot c holds (-1: idle,
    where there are more slots than clips), `waiting` the clips not yet in a slot (input order),
    `active[c]` slot c's clip still adapts, since the iteration `entered_at[c]`; `done` clips
    have left."""

    def __init__(self, records: Sequence[ClipRecord], num_slots: int):
        num = len(records)
        self.records = list(records)
        self.clip = list(range(min(num_slots, num))) + [-1] * (num_slots - num)
        self.waiting = list(range(num_slots, num))
        self.active = np.zeros(num_slots, bool)
        self.entered_at = np.zeros(num_slots, int)
        self.done = 0

    def record(self, slot: int) -> ClipRecord:
        return self.records[self.clip[slot]]

    def slot_clips(self) -> list[Clip]:
        """Each slot's clip at the control rate (an idle slot's: the last clip's, unused)."""
        return [self.records[q].clip for q in self.clip]

    def successes(self) -> np.ndarray:
        return np.asarray([r.success for r in self.records])

    def local(self, iteration: int) -> np.ndarray:
        """Each slot's own iteration count at the call's `iteration`."""
        return iteration - self.entered_at

    def fill(self, iteration: int) -> list[int]:
        """Free slots take the next clips waiting, at `iteration`: the slots filled (none when
        none is free or no clip waits)."""
        free = [c for c in range(len(self.clip)) if not self.active[c]]
        new = free[:len(self.waiting)]
        for c in new:
            self.clip[c], self.entered_at[c] = self.waiting.pop(0), iteration
        return new

    def admit(self, slots: Sequence[int], evs: Sequence[dict], qpos,
              params: Sequence[PolicyParams], now: float, max_iters: int) -> list[int]:
        """Iteration 0 of the clips just put in `slots` at `now`: per slot its evaluation `evs`,
        rollout `qpos`, and (per slot of `slots`) `params`. The slots whose clip leaves at once
        (tracked from the start, or max_iters 0), for `finish`."""
        leaving = []
        for c, p in zip(slots, params):
            self.record(c).start(evs[c], qpos[c], p, now)
            self.active[c] = not self.record(c).success and max_iters > 0
            if not self.active[c]:
                leaving.append(c)
        return leaving

    def leaving(self, local: np.ndarray, max_iters: int) -> list[int]:
        """The active slots whose clip succeeded or ran out of iterations."""
        return [int(c) for c in np.flatnonzero(self.active)
                if self.record(c).success or local[c] >= max_iters]

    def finish(self, slot: int) -> int:
        """Slot `slot`'s clip leaves it now: its index."""
        self.active[slot] = False
        self.done += 1
        self.record(slot).left = time.perf_counter()
        return self.clip[slot]
