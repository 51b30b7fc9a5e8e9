"""Test-time adaptation: `adapt(clip)` and `adapt_many(clips)` (the paper's PTM).

A pretrained controller that fails on a hard, noisy clip is fine-tuned with PPO on that clip alone:
many vmapped rollouts of the same clip from random start frames, with relative reward, relative
early termination and residual forces, until a deterministic rollout from frame 0 reaches the end.
The simulated trajectory of that rollout is the restored motion.

`adapt_many` runs the same program vmapped over clips (each with its own parameters, optimiser
state and envs), so one GPU adapts a batch of clips at once; a clip that succeeds leaves its slot
to the next clip waiting (`slots`), or is frozen while the others go on.

This module is the orchestration: the settings of a call (`settings`), its compiled programs
(`programs`), the slot queue and per-clip records (`slots`) and the result (`result`) live in
their own modules.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, Sequence

import numpy as np

from mjxrestore import stopping
from mjxrestore.adaptation.programs import (SlotPrograms, Spec, host_policies, read_evaluations,
                                            stack_libraries)
from mjxrestore.adaptation.result import AdaptResult, stitched
from mjxrestore.adaptation.settings import (adaptation_humanoid, adaptation_settings,
                                            adapted_header, resolve_policy, validate_clip)
from mjxrestore.adaptation.slots import ClipRecord, Clock, SlotQueue
from mjxrestore.adaptation.windows import split_windows, window_frames
from mjxrestore.env import imitation as E
from mjxrestore.metrics.host import to_host
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.library import bucket_length, build_library
from mjxrestore.motion.processing import smoothed
from mjxrestore.motion.support import grounded
from mjxrestore.progress import bar
from mjxrestore.rl.trainer import Trainer, make_mesh

log = logging.getLogger(__name__)


def adapt(clip: Clip, policy=None, config=None, progress: bool = True) -> AdaptResult:
    """Adapt a controller to one clip (jitted PPO on that clip), return the restored motion.

    The one-clip case of `adapt_many` (one code path: the same program with a clip axis of 1).

    Args:
      clip: the motion to restore (any fps >= 10; resampled to the control rate).
      policy: a policy export path, an AdaptResult, a PolicyExport, or None for the
        shipped default controller (a fresh policy when the package ships none).
      config: a root `mjxrestore.config.Config` (its `adapt` section and the env/humanoid/ppo
        settings); None = defaults.
    Returns:
      AdaptResult.

    Example:
      >>> res = mjxrestore.adapt(mjxrestore.load_clip("jump.npz"))
      >>> res.clip.save("jump_restored.npz"); res.success
    """
    return adapt_many([clip], policy=policy, config=config, progress=progress, where="adapt")[0]


def adapt_many(clips: Sequence[Clip], policy=None, config=None, progress: bool = True,
               where: str = "adapt_many", slots: int | None = None,
               on_result: Callable[[int, AdaptResult], None] | None = None,
               pad_to: int = 0, min_slots: int = 0) -> list[AdaptResult]:
    """Adapt several clips at once: one program vmapped over `slots` clips (default: all of
    them), each with its own parameters, optimiser state and `adapt.num_envs` envs. Clips are
    padded to one bucketed length (so new clips of similar length reuse the compiled program).

    A clip that succeeds, or runs out of its `adapt.max_iters`, leaves its slot; with fewer slots
    than clips the next clip waiting takes it, starting afresh from the pretrained controller, so
    one hard clip no longer holds a whole batch of finished ones (every clip starts from the same
    seed and state, so its result does not depend on its slot or batch). Returns one AdaptResult
    per clip in input order, at its input's fps; a clip not tracked to its end gets its best
    evaluated controller and rollout (PPO on one clip does not improve monotonically). Each
    result's wall_time_s is its own clip's time in a slot, batch_wall_time_s and
    compile_time_s those of the call. `on_result(i, result)`, when given, is called as clip i
    leaves its slot (e.g. to write it at once: a long dataset run then keeps what it has
    finished); its batch and compile times are those so far.

    `pad_to` (frames at the control rate) and `min_slots` give the program at least that padded
    length and that many slots (idle ones when there are fewer clips), so that a later call
    with fewer clips compiles the same programs as an earlier one did (JAX's persistent cache
    then serves them: `restore-many --skip-existing` after a stop, whose calls `plan.plan_batches`
    plans). An idle slot costs its share of the step's compute; on a GPU the slots run side by
    side. With windows (below) `min_slots` does not apply: the slots hold windows, and how many a
    program had is not told by a count of clips.

    With `adapt.window_s` > 0, a clip longer than that is cut into windows of that length
    sharing `adapt.window_overlap_s` (`windows.split_windows`); every window is adapted as a clip
    of its own (all windows of all clips through the slots) and the clip's result stitches its
    windows' motions (`windows.stitch`): success if every window succeeded, iterations the most
    any window used, wall_time_s from its first window's entry into a slot to its last
    window's exit (what one waits for the clip; the windows' own times overlap when they share
    the call), tracked_fraction their length-weighted mean, `windows` their own results.
    """
    # local: cycle mjxrestore.config -> this package (its __init__ re-exports adapt from here)
    from mjxrestore.config import load_config

    cfg = config or load_config()
    a = cfg.adapt
    if a.smooth_s > 0:  # before grounding, which measures the body it will track
        clips = [smoothed(c, a.smooth_s) if isinstance(c, Clip) else c for c in clips]
    if a.ground:  # before windows: one shift for a whole clip
        clips = [_grounded(c, where, progress) for c in clips]
    if a.window_s <= 0 or not clips:
        return _adapt_clips(clips, policy, cfg, progress, where, slots, on_result,
                            pad_to=pad_to, min_slots=min_slots)
    plan = []  # per clip: its windows' frame ranges (one range: the whole clip, not split)
    for c in clips:
        if not isinstance(c, Clip):
            raise ClipError(f"{where}: expected a mjxrestore Clip, got {type(c).__name__}")
        plan.append(split_windows(c.num_frames,
                                  *window_frames(a.window_s, a.window_overlap_s, c.fps)))
    pieces = [(i, s, e) for i, ranges in enumerate(plan) for s, e in ranges]
    windows = [clips[i] if len(plan[i]) == 1 else clips[i].slice(s, e) for i, s, e in pieces]
    first = np.cumsum([0] + [len(r) for r in plan])  # clip i's windows: first[i]..first[i+1]
    parts: dict[int, AdaptResult] = {}

    def join(i: int) -> AdaptResult:
        got = [parts[k] for k in range(first[i], first[i + 1])]
        return got[0] if len(got) == 1 else stitched(clips[i], plan[i], got)

    def window_done(k: int, res: AdaptResult):
        """A window left its slot; once all of its clip's have, say so and call `on_result`."""
        parts[k] = res
        i = pieces[k][0]
        mine = range(first[i], first[i + 1])
        if not all(j in parts for j in mine):
            return
        if progress and len(mine) > 1:
            log.info(f"  {where}: {clips[i].name}: {sum(parts[j].success for j in mine)}/"
                     f"{len(mine)} windows tracked to their end")
        if on_result is not None:
            on_result(i, join(i))

    if progress and len(pieces) > len(clips):
        log.info(f"{where}: {len(clips)} clip(s) as {len(pieces)} windows of {a.window_s:g} s "
                 f"({a.window_overlap_s:g} s shared)")
    final = _adapt_clips(windows, policy, cfg, progress, where, slots, window_done,
                         unit="windows", pad_to=pad_to)
    parts.update(enumerate(final))  # the final times
    return [join(i) for i in range(len(clips))]


def _grounded(clip, where: str, progress: bool):
    """`motion.support.grounded` of a clip (anything else is left for validation to refuse)."""
    if not isinstance(clip, Clip):
        return clip
    out = grounded(clip)
    if progress and out is not clip:
        log.info(f"{where}: {clip.name} stands up to {100 * out.meta['ground_shift_m']:.1f} cm "
                 f"below the floor: lifted onto it (adapt.ground)")
    return out


def _adapt_clips(clips: Sequence[Clip], policy, cfg, progress: bool, where: str,
                 slots: int | None, on_result, unit: str = "clips", pad_to: int = 0,
                 min_slots: int = 0) -> list[AdaptResult]:
    """`adapt_many` on whole clips (no windows; `unit`: what the progress lines call them);
    `cfg` a root config; `pad_to`, `min_slots` see `adapt_many`."""
    a = cfg.adapt
    if not clips:
        raise ValueError(f"{where}: no clips given")
    if slots is not None and (isinstance(slots, bool) or not isinstance(slots, int) or slots < 1):
        raise ValueError(f"{where}: slots must be an int >= 1 (clips adapted at once), got "
                         f"{slots!r}")
    start = resolve_policy(policy or a.policy or None)
    header = start.header if start else None
    env_cfg, ppo, amp = adaptation_settings(cfg, a, header)
    records = [ClipRecord(validate_clip(c, env_cfg.control_hz, where), c) for c in clips]
    num = len(records)
    S = max(num if slots is None else min(slots, num), min_slots)
    L = bucket_length(max([r.clip.num_frames for r in records] + [pad_to]), a.bucket)
    libs = [build_library([r.clip], fps=env_cfg.control_hz, pad_to=L) for r in records]
    env_params = E.make_params(env_cfg, libs[0], adaptation_humanoid(cfg, a, header),
                               copies=S)  # S env batches at once
    trainer = Trainer(env_params, ppo, amp, a.num_envs, make_mesh(1))
    queue = SlotQueue(records, S)

    t0 = time.perf_counter()
    stacked = stack_libraries([libs[q] for q in queue.clip])
    programs, states = SlotPrograms.start(Spec(trainer, L - 1, a.success_threshold), env_params,
                                          stacked, S, cfg.seed,
                                          start.params if start else None)
    warmup = min(a.critic_warmup, a.max_iters)
    m_eval, qpos = programs.evaluate(states, stacked)  # compiles the evaluation (and runs it once)
    compile_s = time.perf_counter() - t0
    if progress:
        first = records[0].clip
        what = f"{first.name}: {first.num_frames} frames" if num == 1 else \
            f"{num} {unit} padded to {L} frames" + (f", {S} at a time" if S < num else "")
        if S > num:
            what += f" in {S} slots ({S - num} idle: the program of the earlier run's clips)"
        log.info(f"{where} {what}, {a.num_envs} envs{' per clip' if num > 1 else ''}, compiled "
                 f"in {compile_s:.1f} s{'' if start else ' (no pretrained policy: starting fresh)'}"
                 f"{f'; first {warmup} iterations train the critic only' if warmup else ''}")
    clock = Clock(origin=time.perf_counter(), compile_s=compile_s)
    # The bar counts iterations, or, when clips wait for a slot, the clips done.
    per_clip = S < num
    shown = bar(total=num if per_clip else a.max_iters, desc=where,
                unit=unit if per_clip else "iter", enabled=progress)

    def leave(c: int, iterations: int):
        """Slot c's clip leaves: with many clips say which and how it went; `on_result`."""
        q = queue.finish(c)
        rec = records[q]
        if progress and num > 1:
            log.info(_left_line(where, rec, iterations, queue.done, num, unit))
        if per_clip:
            shown.update(1)
        if on_result is not None:
            on_result(q, rec.result(adapted_header(trainer, cfg, rec.iterations), clock,
                                    until=rec.left))

    with shown:  # closed (and cleared) however the loop ends
        # The first clips' evaluation came with the compile.
        for c in _admit(queue, list(range(S)), m_eval, qpos, states, clock.origin, a.max_iters):
            leave(c, 0)
        it = 0
        # The training step is the plain jitted `programs.train_step`, compiled by its first call
        # (an ahead-of-time `lower().compile()` of it failed on JAX 0.11.2 with MuJoCo Warp:
        # "Computation compiled for 1339 inputs but called with 668", its closed-over constants
        # not passed). Its compile time is the first call's time less a later call's
        # (`Clock.step_compile`). Its inputs are placed on the device the same way every call (as
        # for the evaluation), so that the initial states and the step's own outputs hit one
        # compiled program.
        while True:
            # Slots whose clip is done take the next clips waiting (which may be done at once).
            while new := queue.fill(it):
                stacked = stack_libraries([libs[q] for q in queue.clip])
                admitted = time.perf_counter()
                states = programs.admit(states, stacked, new)
                m_eval, qpos = programs.evaluate(states, stacked)
                for c in _admit(queue, new, m_eval, qpos, states, admitted, a.max_iters):
                    leave(c, 0)
            if not queue.active.any():
                break
            # Ctrl-C / SIGTERM under the command line (`stopping.StopOnSignal`): stop between
            # iterations; the clips finished so far went to `on_result` already.
            stopping.check(f"{where}: stopped at adaptation iteration {it}"
                           + (f", {queue.done} of {num} {unit} finished" if num > 1 else ""))
            began = clock.step_began()
            states, m = programs.step(states, stacked, ~queue.active,
                                      queue.active & (queue.local(it) < warmup))
            it += 1
            local = queue.local(it)  # each slot's own iteration count
            host_m = to_host(m)  # waits for the step
            clock.step_ended(began)
            if not per_clip:
                shown.update(1)
            if it == 1 and progress:
                log.info(f"{where}: first iteration (compiles the training step) took "
                         f"{clock.steps[0]:.1f} s")
            for c in np.flatnonzero(queue.active):
                queue.record(c).trained(int(local[c]), {k: v[c] for k, v in host_m.items()})
            if warmup:
                restart = queue.active & (local == warmup)
                if restart.any():  # the critic is warm: the policy's training starts with Adam anew
                    states = programs.restart_optimizer(states, restart)
            # The controllers of the warm-up iterations are unchanged: nothing new to evaluate.
            due = queue.active & (local > warmup) & ((local % a.eval_every == 0)
                                                     | (local == a.max_iters))
            if due.any():
                m_eval, qpos = programs.evaluate(states, stacked)
                evs = read_evaluations(m_eval, queue.slot_clips(), local)
                due = [int(c) for c in np.flatnonzero(due)]
                improved = [c for c in due
                            if queue.record(c).evaluated(evs[c], qpos[c], int(local[c]))]
                for c, params in zip(improved, host_policies(states, improved)):
                    queue.record(c).best_params = params
                shown.set_postfix_str(f"{int(queue.successes().sum())}/{num} tracked",
                                      refresh=False)
                if progress:
                    log.info(_progress_line(it, a.max_iters if S == num else None,
                                            [evs[c] for c in due], queue.successes(),
                                            np.asarray(host_m["reward/total"]),
                                            waiting=len(queue.waiting)))
            for c in queue.leaving(local, a.max_iters):
                leave(c, int(local[c]))
    until = time.perf_counter()
    return [r.result(adapted_header(trainer, cfg, r.iterations), clock, until) for r in records]


def _left_line(where: str, rec: ClipRecord, iterations: int, done: int, num: int,
               unit: str) -> str:
    """A clip left its slot after `iterations`: how it went; `done` of `num` have."""
    b = rec.best
    return (f"  {where}: {rec.clip.name} "
            f"{'tracked to the end' if b['success'] else 'not tracked to the end'}"
            f" after {iterations} iterations (best: tracked {b['tracked'] * 100:.0f}%, "
            f"mpjpe_g {b['mpjpe_g']:.0f} mm); {done}/{num} {unit} done")


def _admit(queue: SlotQueue, new: list[int], m_eval, qpos, states, now: float,
           max_iters: int) -> list[int]:
    """Iteration 0 of the clips just put in slots `new` at `now`: the starting controller's
    evaluation (`m_eval`, `qpos` of every slot); the slots whose clip leaves at once (tracked
    from the start, or max_iters 0)."""
    new = [c for c in new if queue.clip[c] >= 0]  # idle slots (min_slots) stay inactive
    evs = read_evaluations(m_eval, queue.slot_clips(), 0)
    return queue.admit(new, evs, qpos, host_policies(states, new), now, max_iters)


def _progress_line(it: int, max_iters: int | None, latest: list[dict], success, reward,
                   waiting: int = 0) -> str:
    """One evaluation's progress: for one clip its tracked share, MPJPE_g and reward; for many,
    how many are tracked to the end (and waiting for a slot) and the means over the clips just
    evaluated. `max_iters` None: clips enter at different iterations (slots)."""
    of = f"/{max_iters}" if max_iters is not None else ""
    if len(success) == 1 and latest:
        ev = latest[0]
        return (f"  iter {it:4d}{of}: tracked {ev['tracked'] * 100:5.1f}% of the clip, "
                f"mpjpe_g {ev['mpjpe_g']:.0f} mm, reward {float(reward[0]):.3f}"
                f"{', SUCCESS' if ev['success'] else ''}")
    line = f"  iter {it:4d}{of}: {int(success.sum())}/{len(success)} clips tracked to the end"
    if waiting:
        line += f" ({waiting} waiting for a slot)"
    if latest:
        tracked = np.mean([e["tracked"] for e in latest]) * 100
        line += (f"; adapting clips: tracked {tracked:.0f}%, mpjpe_g "
                 f"{np.mean([e['mpjpe_g'] for e in latest]):.0f} mm")
    return line
