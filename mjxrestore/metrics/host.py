"""Bringing metric results to the host as plain Python numbers."""

from __future__ import annotations

from typing import Any, Mapping

import jax
import numpy as np


def to_host(results: Mapping[str, Any]) -> dict:
    """A (nested) dict of JAX scalars/arrays -> the same dict of Python floats (scalars) and nested
    lists of floats (arrays, e.g. per-clip values of a vmapped metric). One device transfer."""
    host = jax.device_get(dict(results))
    return {str(k): _plain(k, v) for k, v in host.items()}


def _plain(key, v):
    if isinstance(v, Mapping):
        return {str(k): _plain(f"{key}/{k}", x) for k, x in v.items()}
    a = np.asarray(v)
    if a.dtype.kind not in "biuf":
        raise ValueError(f"to_host: result '{key}' must be numeric, got dtype {a.dtype}")
    if a.ndim == 0:
        return float(a)
    return a.astype(np.float64).tolist()
