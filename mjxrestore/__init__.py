"""mjxrestore: physically plausible 3D human motion from video motion capture (JAX + MuJoCo MJX).

Public entry points:
  load_clip(path, **fmt) -> Clip     read any supported motion file as a SMPL-24 clip
  Clip                               the motion pytree; Clip.save(path)
  pretrain(config) -> policy path    the PPO+AMP pre-training job
  adapt(clip) -> AdaptResult         test-time adaptation to one clip (PTM); adapt_many(clips)
  correct(clip, masks, keypoints)    motion correction (MCM): detection + diffusion in-betweening
  restore(clip) -> Restored          MCM then PTM, the CLI's main job

The packages behind them: `mjxrestore.adaptation` (PTM), `mjxrestore.correction` (MCM),
`mjxrestore.rl`, `mjxrestore.pipeline`.
"""

# progress first: it notes the user's XLA log setting before the modules below import JAX.
from mjxrestore import progress  # noqa: F401
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.io import detect_format, load_clip

__version__ = "0.1.0"

# The functions below import their module when first called: `import mjxrestore` (and with it
# every `mjxrestore` command, `--help` included) then costs JAX alone, not MJX, Warp and Flax,
# which the adaptation, correction and training modules import (about 5 s more on a CPU).


def pretrain(config=None, **kwargs) -> str:
    """Run the sharded PPO+AMP pre-training job (`mjxrestore.rl.run.pretrain`).

    Args:
      config: a `mjxrestore.config.Config`, or None for `load_config()` defaults.
    Returns:
      the path of the exported policy (run_dir/policy.msgpack).
    """
    from mjxrestore.config import load_config
    from mjxrestore.rl.run import pretrain as _pretrain

    return _pretrain(config or load_config(), **kwargs)


def adapt(clip, policy=None, config=None, **kwargs):
    """Test-time adaptation of the controller to one clip (`mjxrestore.adaptation.adapt`)."""
    from mjxrestore.adaptation import adapt as _adapt

    return _adapt(clip, policy=policy, config=config, **kwargs)


def adapt_many(clips, policy=None, config=None, **kwargs):
    """Adaptation of many clips in one vmapped program (`mjxrestore.adaptation.adapt_many`)."""
    from mjxrestore.adaptation import adapt_many as _adapt_many

    return _adapt_many(clips, policy=policy, config=config, **kwargs)


def correct(clip, masks=None, keypoints=None, camera=None, **kwargs):
    """Motion correction of one clip against its video (`mjxrestore.correction.correct`)."""
    from mjxrestore.correction import correct as _correct

    return _correct(clip, masks=masks, keypoints=keypoints, camera=camera, **kwargs)


def restore(clip_or_path, **kwargs):
    """The main job: correction (with masks/keypoints) then adaptation (`mjxrestore.pipeline.restore`)."""
    from mjxrestore.pipeline import restore as _restore

    return _restore(clip_or_path, **kwargs)


__all__ = ["Clip", "ClipError", "adapt", "adapt_many", "correct", "detect_format", "load_clip",
           "pretrain", "restore"]
