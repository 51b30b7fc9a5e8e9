"""Replay buffer: FIFO order, masks, pytree items, reservoir uniformity, sampling, no recompiles."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.rl import replay


def _ints(vals):
    return jnp.asarray(vals, jnp.float32)[:, None]


def test_fifo_order_wraps_and_oversized_batch():
    add = jax.jit(replay.add, static_argnames="mode")
    s = replay.init(5, jax.ShapeDtypeStruct((1,), jnp.float32))
    s = add(s, _ints([0, 1, 2]))
    assert int(s.size) == 3 and int(s.insert) == 3
    np.testing.assert_array_equal(s.data[:3, 0], [0, 1, 2])
    s = add(s, _ints([3, 4, 5, 6]))  # slots 3, 4, 0, 1
    np.testing.assert_array_equal(s.data[:, 0], [5, 6, 2, 3, 4])
    assert int(s.size) == 5 and int(s.insert) == 2
    # 12 items into 5 slots from slot 2: item j goes to (2 + j) % 5 and the last one wins,
    # as if added one by one: slot 0 <- j=8 (18), 1 <- 9, 2 <- 10, 3 <- 11, 4 <- 7.
    s = replay.add(s, _ints(list(range(10, 22))))
    np.testing.assert_array_equal(s.data[:, 0], [18, 19, 20, 21, 17])
    assert int(s.insert) == 4 and float(s.seen) == 19
    assert add._cache_size() == 2  # one compile per batch shape (3 and 4), none per call


def test_mask_and_pytree_items():
    ex = {"x": jax.ShapeDtypeStruct((2, 3), jnp.float32), "id": jax.ShapeDtypeStruct((), jnp.int32)}
    s = replay.init(4, ex)
    items = {"x": jnp.arange(3 * 6, dtype=jnp.float32).reshape(3, 2, 3),
             "id": jnp.array([7, 8, 9], jnp.int32)}
    s = replay.add(s, items, mask=jnp.array([1, 0, 1]))
    assert int(s.size) == 2 and float(s.seen) == 2
    np.testing.assert_array_equal(s.data["id"], [7, 9, 0, 0])
    np.testing.assert_array_equal(s.data["x"][1], items["x"][2])
    with pytest.raises(ValueError, match="does not match"):
        replay.add(s, {"x": jnp.zeros((1, 3, 3)), "id": jnp.zeros((1,), jnp.int32)})
    with pytest.raises(ValueError, match="mode"):
        replay.add(s, items, mode="lifo")


def test_sample_draws_only_filled_slots_uniformly():
    s = replay.init(10, jax.ShapeDtypeStruct((1,), jnp.float32))
    s = replay.add(s, _ints([3, 5, 7]))
    out = np.asarray(jax.jit(replay.sample, static_argnums=2)(s, jax.random.PRNGKey(0), 3000))
    vals, counts = np.unique(out, return_counts=True)
    np.testing.assert_array_equal(vals, [3, 5, 7])
    assert counts.min() > 900  # each ~1000


def test_reservoir_keeps_every_item_with_equal_probability():
    cap, stream, batch, seeds = 100, 1000, 50, 300

    def run(rng):
        s = replay.init(cap, jax.ShapeDtypeStruct((1,), jnp.float32))

        def body(s, xs):
            items, key = xs
            return replay.add(s, items, key, mode="reservoir"), None

        items = jnp.arange(stream, dtype=jnp.float32).reshape(stream // batch, batch, 1)
        s, _ = jax.lax.scan(body, s, (items, jax.random.split(rng, stream // batch)))
        return s

    out = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(3), seeds))
    assert np.all(np.asarray(out.size) == cap) and np.all(np.asarray(out.seen) == stream)
    held = np.asarray(out.data[..., 0]).astype(int)
    for row in held:  # no item twice: slots are replaced, never duplicated
        assert len(np.unique(row)) == cap
    freq = np.bincount(held.ravel(), minlength=stream) / seeds
    # Every item is kept with probability cap / stream = 0.1: per decile of the stream the mean
    # frequency has std ~ sqrt(0.09 / 300 / 100) ~ 0.0017.
    decile = freq.reshape(10, -1).mean(1)
    np.testing.assert_allclose(decile, 0.1, atol=0.01)


def test_reservoir_fills_in_order_before_full():
    s = replay.init(6, jax.ShapeDtypeStruct((1,), jnp.float32))
    s = replay.add(s, _ints([1, 2, 3, 4]), jax.random.PRNGKey(0), mode="reservoir")
    np.testing.assert_array_equal(s.data[:4, 0], [1, 2, 3, 4])
    with pytest.raises(ValueError, match="rng"):
        replay.add(s, _ints([5]), mode="reservoir")
