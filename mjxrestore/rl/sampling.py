"""Which clip a new pre-training episode starts on.

By duration, the two long CMU takes (23 s and 38 s) would get 64 % of all starts among the 17
shipped clips and a 1.3-s walk cycle 1.4 %; the evaluation (one rollout from frame 0 of each clip)
weighs every clip alike, so by default every clip is drawn equally often. A share of the starts can
go to the clips the policy does not yet track, in proportion to the part of each clip it loses
(the latest evaluation's first failing frame): PHC's hard-negative mining, without its pruning.
These are the library's `weights`, an input of the compiled iteration, so changing them between
iterations does not recompile.
"""

from __future__ import annotations

import json
import logging
import pathlib
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from mjxrestore.env import imitation as E
from mjxrestore.metrics.imitation import tracked_share
from mjxrestore.motion.support import elevated_spans
from mjxrestore.rl import evaluate as EV
from mjxrestore.rl.config import WEIGHTINGS
from mjxrestore.rl.export import Inference, PolicyParams

if TYPE_CHECKING:
    from mjxrestore.rl.trainer import Trainer, TrainState

log = logging.getLogger(__name__)


def base_weights(durations, how: str) -> np.ndarray:
    """Per-clip start weights (sum 1): `uniform` (every clip alike) or `duration` (every second
    of motion alike)."""
    d = np.asarray(durations, np.float64)
    if how == "uniform":
        w = np.ones_like(d)
    elif how == "duration":
        w = np.maximum(d, 1e-6)
    else:
        raise ValueError(f"train.clip_weighting must be one of {WEIGHTINGS}, got {how!r}")
    return w / w.sum()


def untracked_shares(fail_frames, lengths) -> np.ndarray:
    """Per clip, the share of its frames lost after the first failing one (0: tracked to the
    end), from an evaluation's `fail_frame` and the clips' frame counts."""
    return np.array([1.0 - tracked_share(int(f), int(n)) for f, n in zip(fail_frames, lengths)])


def clip_weights(durations, how: str, untracked=None, hard_share: float = 0.0) -> np.ndarray:
    """(1 - hard_share) x base weights + hard_share x weights proportional to `untracked` (per
    clip, in [0, 1]); the base weights alone when there is no evaluation or every clip is
    tracked."""
    if not 0.0 <= hard_share <= 1.0:
        raise ValueError(f"train.hard_clip_share must be in [0, 1], got {hard_share}")
    w = base_weights(durations, how)
    if untracked is None or hard_share == 0.0:
        return w
    u = np.clip(np.asarray(untracked, np.float64), 0.0, 1.0)
    if u.shape != w.shape:
        raise ValueError(f"clip_weights: {u.shape[0] if u.ndim else 'no'} untracked shares for "
                         f"{w.shape[0]} clips")
    if u.sum() <= 0.0:
        return w
    return (1.0 - hard_share) * w + hard_share * u / u.sum()


def with_clip_weights(env_params, weights):
    """The env params with the motion library's start weights replaced (same shape and dtype,
    so a compiled iteration takes them as they are)."""
    lib = env_params.lib
    w = np.asarray(weights, np.float64)
    if w.shape != tuple(lib.weights.shape) or np.any(w < 0) or not np.isfinite(w).all() \
            or w.sum() <= 0:
        raise ValueError(f"with_clip_weights: expected {lib.weights.shape[0]} non-negative "
                         f"finite weights with a positive sum, got {w.tolist()}")
    return env_params.replace(lib=lib.replace(weights=jnp.asarray(w / w.sum(), jnp.float32)))


def reweight(trainer: Trainer, cfg, state: TrainState, clips, iteration: int,
             evals_path=None, progress: bool = True) -> E.EnvParams:
    """Evaluate the policy on every training clip from frame 0 (`rl.evaluate`) and return the
    trainer's env params with clip start weights that give `train.hard_clip_share` of the starts
    to the clips it lost (`clip_weights`); the evaluation and the weights are appended to
    `evals_path` (a success-rate curve of the run)."""
    res = EV.evaluate(trainer.env_params, Inference.of_config(trainer.nets, cfg.ppo),
                      PolicyParams.of_state(state))
    res.pop("rollout")
    weights = weights_from_eval(trainer, cfg, res["fail_frame"], clips)
    if evals_path is not None:
        row = {"iteration": int(iteration), "success_rate": res["success_rate"],
               "mean_mpjpe_g": res["mean_mpjpe_g"], "names": [c.name for c in clips],
               "success": res["success"], "fail_frame": res["fail_frame"],
               "weights": weights.tolist()}
        with open(evals_path, "a") as f:
            f.write(json.dumps(row) + "\n")
    if progress:
        top = np.argsort(-weights)[:3]
        log.info(f"eval at iteration {iteration}: success {res['success_rate'] * 100:.1f} % of "
                 f"{len(clips)} clips, MPJPE-G {res['mean_mpjpe_g']:.0f} mm; most starts: "
                 + ", ".join(f"{clips[k].name} {weights[k] * 100:.1f} %" for k in top))
    return with_clip_weights(trainer.env_params, weights)


def weights_from_eval(trainer: Trainer, cfg, fail_frames, clips=None) -> np.ndarray:
    """Clip start weights (`clip_weights`, the config's weighting and hard share)
    from an evaluation's per-clip first failing frames on the trainer's library. With the
    library's `clips`, a clip that stays off the floor for longer than a jump
    (`motion.support.elevated_spans`: CMU 01_03, on playground equipment) gets no hard share,
    only its base weight: it cannot be tracked from frame 0 however long the training, and its
    share of the lost clips would go to starts inside spans where every episode falls at once."""
    lib = trainer.env_params.lib
    untracked = untracked_shares(fail_frames, np.asarray(lib.lengths))
    if clips is not None:
        untracked = untracked * np.array([not elevated_spans(c) for c in clips], np.float64)
    return clip_weights(np.asarray(lib.durations()), cfg.train.clip_weighting,
                                 untracked, cfg.train.hard_clip_share)


def last_clip_weights(evals_path, num_clips: int):
    """The start weights of the last row of an `evals.jsonl` (None when there is none, or it is
    for another number of clips)."""
    path = pathlib.Path(evals_path)
    if not path.exists():
        return None
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines:
        return None
    w = json.loads(lines[-1]).get("weights")
    return np.asarray(w) if w is not None and len(w) == num_clips else None
