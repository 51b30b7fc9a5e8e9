"""mjxrestore: physically plausible 3D human motion from video motion capture (JAX + MuJoCo MJX).

Public entry points:
  load_clip(path, **fmt) -> Clip     read any supported motion file as a SMPL-24 clip
  Clip                               the motion pytree; Clip.save(path)
  pretrain(config) -> policy path    the PPO+AMP pre-training job
  adapt(clip) -> AdaptResult         test-time adaptation to one clip; adapt_many(clips)
  correct(clip, masks, keypoints)    motion correction (MCM): detection + diffusion in-betweening
  restore(clip) -> Restored          MCM then PTM, the CLI's main job
"""

from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.io import detect_format, load_clip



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
    """Test-time adaptation of the controller to one clip (`mjxrestore.adapt.adapt`)."""
    from mjxrestore.adapt import adapt as _adapt

    return _adapt(clip, policy=policy, config=config, **kwargs)


def adapt_many(clips, policy=None, config=None, **kwargs):
    """Adaptation of many clips in one vmapped program (`mjxrestore.adapt.adapt_many`)."""
    from mjxrestore.adapt import adapt_many as _adapt_many

    return _adapt_many(clips, policy=policy, config=config, **kwargs)


def restore(clip_or_path, **kwargs):
    """The main job: correction (with masks/keypoints) then adaptation (`mjxrestore.pipeline.restore`)."""
    from mjxrestore.pipeline import restore as _restore

    return _restore(clip_or_path, **kwargs)


def __getattr__(name):
    # `mjxrestore.correct(clip, ...)`: the correction package is callable (see correct/__init__).
    if name == "correct":
        import importlib

        return importlib.import_module("mjxrestore.correct")
    raise AttributeError(f"module 'mjxrestore' has no attribute {name!r}")


__all__ = ["Clip", "ClipError", "adapt", "adapt_many", "detect_format", "load_clip", "pretrain", "restore"]
__version__ = "0.1.0"
