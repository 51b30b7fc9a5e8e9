"""What adaptation hands back: `AdaptResult`, the restored motion made from a simulated rollout,
and one clip's result stitched from those of its windows.

Kept apart from the adaptation loop: these are host-side NumPy functions of finished rollouts,
and they change when the output does (its fields, its fps and length, the fall-back to the
input after a failure), not when the training does.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from mjxrestore.adaptation.windows import stitch
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import from_qpos
from mjxrestore.motion.processing import np_slerp, resample
from mjxrestore.rl.export import PolicyExport, save_policy


@dataclasses.dataclass
class AdaptResult:
    """What `adapt` returns.

    clip: the restored motion (simulated rollout from frame 0, same length and fps as the input;
      after a tracking failure the input's frames, see `restored_clip`).
    simulated: the whole simulated rollout (the fall after a failure included), for scoring.
    success: the deterministic rollout stayed within `success_threshold` of the clip to its end.
    iterations: PPO iterations used; wall_time_s: this clip's adaptation time excluding
    compilation (compile_time_s), from its first evaluation to leaving its slot;
    batch_wall_time_s: that of the whole `adapt_many` call (= wall_time_s for `adapt`);
    history: per-iteration statistics (reward terms, episode length, residual force, ...);
    evaluations: (iteration, success, tracked fraction, mpjpe_g) of each evaluation; policy: the
    adapted controller with its header (a PolicyExport), savable with `save_policy`. Without
    success, clip, policy and tracked_fraction are those of the best evaluation (success, then
    tracked share, then MPJPE_g), at `best_iteration`.
    windows: with `adapt.window_s`, the AdaptResult of each window of a long clip (see
    `adapt_many`); the clip's own policy is then None, its history and evaluations empty.
    slot_span_s: (entered, left): when the clip entered and left its slot, in seconds after the
    call's first evaluation (compilation included); a windowed clip's span from its first
    window's entry to its last window's exit.
    residual_force_n: (mean, max) norm of the residual root force (N) over the steps of the
    rollout the result is (0 without residual forces): the external help the simulated body got,
    which its motion does not show; a windowed clip's over its windows (mean of means, max).
    """

    clip: Clip
    success: bool
    iterations: int
    wall_time_s: float
    compile_time_s: float
    tracked_fraction: float
    history: list
    evaluations: list
    policy: PolicyExport | None
    simulated: Clip | None = None
    best_iteration: int | None = None
    batch_wall_time_s: float | None = None
    windows: list | None = None
    slot_span_s: tuple[float, float] | None = None
    residual_force_n: tuple[float, float] | None = None

    def save_policy(self, path) -> str:
        if self.windows:
            raise ValueError(f"a clip adapted as {len(self.windows)} windows has one policy per "
                             f"window: save result.windows[i].save_policy(path)")
        return save_policy(path, self.policy)


def restored_clip(qpos, length: int, source: Clip, success: bool, fps: float,
                  tracked_frames: int | None = None, blend: int = 6) -> Clip:
    """The simulated rollout as a clip at the input's fps and length.

    After a tracking failure the simulated humanoid falls (and, with feet-only contacts, sinks
    through the floor): those frames are useless to anyone. So when the rollout failed at
    `tracked_frames`, the frames from there on are the input's, cross-faded from the simulation
    over the `blend` frames before that point; `meta["tracked_frames"]` says how many frames are
    simulated (= length on success)."""
    qpos = np.asarray(qpos)[:length]
    root, local = from_qpos(jnp.asarray(qpos))
    root, local = np.asarray(root), np.asarray(local)
    tracked = length if success or tracked_frames is None else int(np.clip(tracked_frames, 1,
                                                                           length))
    if tracked < length:
        ref_root = np.asarray(source.root_pos)[:length]
        ref_rot = np.asarray(source.local_rot)[:length]
        start = max(tracked - blend, 1)
        w = np.zeros(length, np.float32)
        w[start:tracked] = (np.arange(start, tracked) - start + 1) / (tracked - start + 1)
        w[tracked:] = 1.0
        root = root + w[:, None] * (ref_root - root)
        local = np_slerp(local, ref_rot, np.broadcast_to(w[:, None], local.shape[:2]))
    clip = Clip(fps, root, local, betas=source.betas,
                meta={**dict(source.meta), "restored": 1, "adapt_success": int(success),
                      "tracked_frames": tracked},
                source=str(source.meta.get("source", source.name)))
    return clip


def at_fps(clip: Clip, src: Clip) -> Clip:
    """`clip` (at the control rate) resampled to the input's fps, with the input's length.

    The control-rate clip ends at the last control step inside the input, up to one control
    period before the input's last frame (e.g. 600 frames at 120 fps are 150 at 30 Hz, which
    come back as 597): those last input frames hold the final simulated pose."""
    out = resample(clip, src.fps)
    T, n = src.num_frames, out.num_frames
    if n >= T:
        return out.slice(0, T)
    root, rot = np.asarray(out.root_pos), np.asarray(out.local_rot)
    hold = np.full(T - n, n - 1)
    return out.replace(root_pos=np.concatenate([root, root[hold]]),
                       local_rot=np.concatenate([rot, rot[hold]]))


def stitched(source: Clip, ranges, parts: list[AdaptResult]) -> AdaptResult:
    """One clip's AdaptResult from those of its windows (see `adapt_many`)."""
    success = all(p.success for p in parts)
    lengths = np.asarray([e - s for s, e in ranges], float)
    tracked = float(np.sum(lengths * [p.tracked_fraction for p in parts]) / lengths.sum())
    meta = {"restored": 1, "adapt_success": int(success), "windows": len(parts)}
    clip = stitch([p.clip for p in parts], ranges, source, meta)
    # The simulated motion is cut, not cross-faded, after a window that was not tracked to its
    # end: its tail is a fall (`clip` has the input's frames there and blends as usual).
    sim = stitch([p.simulated for p in parts], ranges, source, meta,
                 blend=[p.success for p in parts[:-1]]) \
        if all(p.simulated is not None for p in parts) else None
    entered = min(p.slot_span_s[0] for p in parts)
    left = max(p.slot_span_s[1] for p in parts)
    # A window's own time is its slot span less the training step's compilation when it sat
    # through it; the clip's span loses that once.
    compiling = max(p.slot_span_s[1] - p.slot_span_s[0] - p.wall_time_s for p in parts)
    return AdaptResult(
        clip=clip, success=success, iterations=max(p.iterations for p in parts),
        wall_time_s=float(left - entered - compiling),
        compile_time_s=parts[0].compile_time_s, tracked_fraction=tracked, history=[],
        evaluations=[], policy=None, simulated=sim, best_iteration=None,
        batch_wall_time_s=parts[0].batch_wall_time_s, windows=parts,
        slot_span_s=(entered, left),
        residual_force_n=None if any(p.residual_force_n is None for p in parts) else
        (float(np.mean([p.residual_force_n[0] for p in parts])),
         float(max(p.residual_force_n[1] for p in parts))))
