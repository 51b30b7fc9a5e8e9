"""`mujoco.mjx`, imported without its two "Failed to import warp" lines where warp-lang is absent.

MJX tries its optional Warp backend on import and prints a line to stdout for each missing piece.
On a CPU install (no warp-lang, `impl="jax"`, the default there) that is expected, so every
command would otherwise begin with two alarming lines. Where warp-lang *is* installed its import
errors matter and are left alone. Import MJX through `mjx()` before anything else imports it (Brax
does): Python caches the module, so later imports are quiet as well.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import sys


def mjx():
    """The `mujoco.mjx` module."""
    quiet = "mujoco.mjx" not in sys.modules and importlib.util.find_spec("warp") is None
    with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
        from mujoco import mjx as module
    return module
