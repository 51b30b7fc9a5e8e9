"""Test-time adaptation of the imitation controller to one clip (and to many at once)."""

from mjxrestore._callable import make_callable
from mjxrestore.adapt.config import AdaptConfig
from mjxrestore.adapt.core import adapt, adapt_many
from mjxrestore.adapt.plan import length_groups
from mjxrestore.adapt.result import AdaptResult


def benchmark_stage(clip, info):
    """The `ptm` stage of `mjxrestore benchmark`: the restored clip of `adapt` (meta success)."""
    res = adapt(clip, config=info.get("config"), progress=False)
    return res.clip.replace(meta={"success": int(res.success)})


# `mjxrestore.adapt(clip, ...)` calls `adapt` even once this package has been imported (which
# replaces the top-level function of the same name).
make_callable(__name__, "adapt")

__all__ = ["AdaptConfig", "AdaptResult", "adapt", "adapt_many", "benchmark_stage", "length_groups"]
