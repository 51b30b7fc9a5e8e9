"""Fixed-size replay buffer of policy AMP samples as pure functions over a NamedTuple state.

The discriminator sees past policies' samples as well as the current one's, so it does not forget
what earlier policies did (AMP's replay). Shapes never change (capacity fixed at init), so `add` and
`sample` jit once.

Modes of `add` (static):
  fifo:      the oldest items are overwritten, in order.
  reservoir: every item ever offered has the same chance, capacity / seen, of being in the buffer
             (Vitter's algorithm R: the n-th item is kept with probability capacity / n, in a
             uniformly chosen slot).
A batch is added in one vectorised scatter with the same result as adding its items one by one:
when several items of a batch land in one slot, the last one wins (a scatter-max of item indices
picks the writer, so the write itself has distinct indices and is deterministic). Items with mask 0
are not offered at all (e.g. samples whose history crosses an episode boundary).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

MODES = ("fifo", "reservoir")


class ReplayState(NamedTuple):
    data: Any            # pytree of [capacity, ...] arrays
    size: jax.Array      # [] int32, filled slots (<= capacity)
    insert: jax.Array    # [] int32, next FIFO slot
    seen: jax.Array      # [] float32, items offered so far (reservoir's n; float: no overflow)


def capacity(state: ReplayState) -> int:
    return int(jax.tree_util.tree_leaves(state.data)[0].shape[0])


def init(capacity: int, example) -> ReplayState:
    """An empty buffer for items shaped like `example` (a pytree of arrays or ShapeDtypeStructs of
    ONE item, no batch axis)."""
    if int(capacity) < 1:
        raise ValueError(f"replay.init: capacity must be >= 1, got {capacity}")
    data = jax.tree_util.tree_map(
        lambda x: jnp.zeros((int(capacity),) + tuple(x.shape), x.dtype), example)
    z = jnp.zeros((), jnp.int32)
    return ReplayState(data=data, size=z, insert=z, seen=jnp.zeros((), jnp.float32))


def _batch_size(items) -> int:
    sizes = {x.shape[0] for x in jax.tree_util.tree_leaves(items)}
    if len(sizes) != 1:
        raise ValueError(f"replay.add: every leaf of the items needs the same leading batch size, "
                         f"got {sorted(sizes)}")
    return sizes.pop()


def add(state: ReplayState, items, rng=None, mode: str = "fifo", mask=None) -> ReplayState:
    """Add a batch `items` (pytree of [B, ...] matching the buffer) with optional mask [B].

    rng is needed for mode="reservoir". Returns the new state.
    """
    if mode not in MODES:
        raise ValueError(f"replay.add: mode must be one of {MODES}, got {mode!r}")
    cap = capacity(state)
    B = _batch_size(items)
    bufs, tree = jax.tree_util.tree_flatten(state.data)
    xs = tree.flatten_up_to(items)
    for buf, x in zip(bufs, xs):
        if tuple(buf.shape[1:]) != tuple(x.shape[1:]):
            raise ValueError(f"replay.add: item shape {tuple(x.shape[1:])} does not match the "
                             f"buffer's {tuple(buf.shape[1:])}")
    valid = jnp.ones((B,), bool) if mask is None else jnp.asarray(mask).astype(bool)
    rank = jnp.cumsum(valid.astype(jnp.int32)) - 1          # position among the offered items
    n_new = jnp.sum(valid.astype(jnp.int32))
    if mode == "fifo":
        slot = (state.insert + rank) % cap
        write = valid
    else:
        if rng is None:
            raise ValueError("replay.add: mode='reservoir' needs an rng")
        r_keep, r_slot = jax.random.split(rng)
        filling = state.size + rank < cap                  # while not full, items fill in order
        n = state.seen + rank.astype(jnp.float32) + 1.0    # 1-based index of the offered item
        keep = jax.random.uniform(r_keep, (B,)) * n < cap
        rand_slot = jax.random.randint(r_slot, (B,), 0, cap)
        slot = jnp.where(filling, state.size + rank, rand_slot)
        write = valid & (filling | keep)
    slot = jnp.where(write, slot, cap)                      # cap = out of range = dropped
    idx = jnp.arange(B, dtype=jnp.int32)
    winner = jnp.full((cap,), -1, jnp.int32).at[slot].max(idx, mode="drop")
    last = write & (winner[jnp.minimum(slot, cap - 1)] == idx)
    dest = jnp.where(last, slot, cap)
    data = jax.tree_util.tree_map(lambda buf, x: buf.at[dest].set(x.astype(buf.dtype), mode="drop"),
                                  state.data, items)
    return ReplayState(
        data=data,
        size=jnp.minimum(state.size + n_new, cap).astype(jnp.int32),
        insert=((state.insert + n_new) % cap).astype(jnp.int32),
        seen=state.seen + n_new.astype(jnp.float32))


def sample(state: ReplayState, rng, batch_size: int):
    """`batch_size` items drawn uniformly with replacement from the filled slots ([batch_size,
    ...] pytree). An empty buffer returns its zero-filled slot 0: fill it before sampling."""
    idx = jax.random.randint(rng, (int(batch_size),), 0, jnp.maximum(state.size, 1))
    return jax.tree_util.tree_map(lambda buf: buf[idx], state.data)
