"""The benchmark harness: degrade real clips, run restoration stages, write the paper's table."""

from mjxrestore.bench.harness import evaluate, run_benchmark, shipped_clips
from mjxrestore.bench.stages import (STAGES, StageError, available_stages, register_stage,
                                     resolve_stage)
from mjxrestore.bench.table import COLUMNS, aggregate, to_csv, to_markdown

__all__ = ["COLUMNS", "STAGES", "StageError", "aggregate", "available_stages", "evaluate",
           "register_stage", "resolve_stage", "run_benchmark", "shipped_clips", "to_csv",
           "to_markdown"]
