"""PTM, the physics-based motion transfer module of the paper: test-time adaptation of the
pre-trained imitation controller to one clip (and to many at once), whose simulated motion is
the restored clip.

  adapt(clip, policy=None, config=None) -> AdaptResult      (also `mjxrestore.adapt`)
  adapt_many(clips, policy=None, config=None) -> [AdaptResult]   one vmapped program per length
"""

from mjxrestore.adaptation.config import AdaptConfig
from mjxrestore.adaptation.core import adapt, adapt_many
from mjxrestore.adaptation.plan import length_groups
from mjxrestore.adaptation.result import AdaptResult


def benchmark_stage(clip, info):
    """The `ptm` stage of `mjxrestore benchmark`: the restored clip of `adapt` (meta success)."""
    res = adapt(clip, config=info.get("config"), progress=False)
    return res.clip.replace(meta={"success": int(res.success)})


__all__ = ["AdaptConfig", "AdaptResult", "adapt", "adapt_many", "benchmark_stage", "length_groups"]
