"""Running mean / variance normaliser as pure functions over a NamedTuple state.

Statistics are kept as (count, mean, M2 = sum of squared deviations from the mean) and combined with
Chan, Golub & LeVeque's parallel formula, which stays accurate when the mean is large compared with
the spread (a naive sum / sum-of-squares in float32 loses the variance there). A batch is first
reduced two-pass (mean, then deviations), then merged into the running state.

Sharding: each device reduces its own batch with `batch_stats`, `all_reduce` combines the per-device
statistics over a named mesh axis (psum inside shard_map / vmap), and `merge` folds the result into
the replicated state; `update(..., axis_name=...)` does all three.

Shapes: the state holds per-feature statistics of shape S (e.g. [obs_size] or [D]); inputs are
[..., *S] with any number of leading batch axes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp


class RunningStats(NamedTuple):
    count: jax.Array  # [] float32, samples seen
    mean: jax.Array   # [*S]
    m2: jax.Array     # [*S] sum of squared deviations from `mean`


def init(shape, dtype=jnp.float32) -> RunningStats:
    """Empty statistics (count 0); `normalize` of an empty state only clips (mean 0, var 1)."""
    shape = tuple(shape) if not isinstance(shape, int) else (shape,)
    return RunningStats(count=jnp.zeros((), jnp.float32), mean=jnp.zeros(shape, dtype),
                        m2=jnp.zeros(shape, dtype))


def _lead_axes(stats_ndim: int, x) -> tuple:
    lead = x.ndim - stats_ndim
    if lead < 0:
        raise ValueError(f"normalization: input of shape {x.shape} has fewer axes than the "
                         f"statistics ({stats_ndim})")
    return tuple(range(lead))


def batch_stats(x, feature_ndim: int, mask=None) -> RunningStats:
    """Statistics of one batch x [..., *S] (S has `feature_ndim` axes), two-pass.

    mask [...] (optional, leading axes of x): 1 for samples to count, 0 for padding.
    """
    x = jnp.asarray(x, jnp.float32)
    axes = _lead_axes(feature_ndim, x)
    if mask is None:
        n = jnp.asarray(float(math.prod(x.shape[:len(axes)])), jnp.float32)
        mean = jnp.mean(x, axis=axes)
        m2 = jnp.sum(jnp.square(x - mean), axis=axes)
    else:
        mask = jnp.asarray(mask, jnp.float32)
        w = mask.reshape(mask.shape + (1,) * feature_ndim)
        n = jnp.sum(mask).astype(jnp.float32)
        mean = jnp.sum(w * x, axis=axes) / jnp.maximum(n, 1.0)
        m2 = jnp.sum(w * jnp.square(x - mean), axis=axes)
    return RunningStats(count=n, mean=mean, m2=m2)


def merge(a: RunningStats, b: RunningStats) -> RunningStats:
    """Statistics of the union of two sample sets (Chan et al.): exact, order-independent."""
    n = a.count + b.count
    safe = jnp.maximum(n, 1.0)
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.count / safe)
    m2 = a.m2 + b.m2 + jnp.square(delta) * (a.count * b.count / safe)
    return RunningStats(count=n, mean=mean, m2=m2)


def all_reduce(s: RunningStats, axis_name) -> RunningStats:
    """Combine statistics held by every member of mesh axis `axis_name` (inside shard_map/vmap)."""
    n = jax.lax.psum(s.count, axis_name)
    mean = jax.lax.psum(s.count * s.mean, axis_name) / jnp.maximum(n, 1.0)
    m2 = jax.lax.psum(s.m2 + s.count * jnp.square(s.mean - mean), axis_name)
    return RunningStats(count=n, mean=mean, m2=m2)


def update(state: RunningStats, x, mask=None, axis_name=None) -> RunningStats:
    """Fold a batch x [..., *S] (optionally masked [...]) into `state`; with `axis_name`, the
    batches of every device on that axis are combined first so replicas stay identical."""
    b = batch_stats(x, state.mean.ndim, mask)
    if axis_name is not None:
        b = all_reduce(b, axis_name)
    return merge(state, b)


def variance(state: RunningStats) -> jax.Array:
    """Population variance [*S]; 1 while no sample was seen (so normalising is the identity)."""
    return jnp.where(state.count > 0, state.m2 / jnp.maximum(state.count, 1.0), 1.0)


def std(state: RunningStats, eps: float = 1e-5) -> jax.Array:
    return jnp.sqrt(variance(state) + eps)


def normalize(state: RunningStats, x, clip=None, eps: float = 1e-5):
    """(x - mean) / sqrt(var + eps), then clipped to [-clip, clip] when `clip` is given. [..., *S].

    `eps` keeps constant features (variance 0) from blowing up; `clip` bounds the rest.
    """
    y = (x - state.mean) / std(state, eps)
    if clip is not None:
        y = jnp.clip(y, -clip, clip)
    return y


def denormalize(state: RunningStats, y, eps: float = 1e-5):
    """Inverse of `normalize` without clipping: mean + y sqrt(var + eps)."""
    return state.mean + y * std(state, eps)
