"""Running mean/var normaliser: exact against numpy after many batched updates, merges and psums."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.rl import normalization as nz


def test_many_batched_updates_match_numpy():
    rng = np.random.default_rng(0)
    # Large offset relative to the spread: E[x^2] - E[x]^2 in float32 would lose the variance.
    scale = np.array([1.0, 0.1, 3.0], np.float32)
    offset = np.array([1e4, -2e3, 0.5], np.float32)
    upd = jax.jit(nz.update)
    s = nz.init(3)
    seen = []
    for i in range(60):
        lead = [(7,), (2, 5), (3, 1, 4)][i % 3]  # leading batch axes of any shape
        x = (rng.normal(size=lead + (3,)) * scale + offset).astype(np.float32)
        seen.append(x.reshape(-1, 3))
        s = upd(s, x)
    allx = np.concatenate(seen).astype(np.float64)
    assert float(s.count) == len(allx)
    np.testing.assert_allclose(s.mean, allx.mean(0), rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(nz.variance(s), allx.var(0), rtol=2e-3)
    y = nz.normalize(s, allx.astype(np.float32), eps=0.0)
    np.testing.assert_allclose(np.mean(y, 0), 0.0, atol=2e-2)
    np.testing.assert_allclose(np.std(y, 0), 1.0, rtol=2e-3)


def test_merge_is_exact_and_order_free():
    rng = np.random.default_rng(1)
    a = rng.normal(2.0, 3.0, size=(40, 2, 2)).astype(np.float32)
    b = rng.normal(-1.0, 0.5, size=(13, 2, 2)).astype(np.float32)
    sa, sb = nz.batch_stats(a, 2), nz.batch_stats(b, 2)
    both = np.concatenate([a, b]).astype(np.float64)
    for m in (nz.merge(sa, sb), nz.merge(sb, sa)):
        np.testing.assert_allclose(m.count, 53)
        np.testing.assert_allclose(m.mean, both.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(nz.variance(m), both.var(0), rtol=1e-5)
    # Merging with an empty state is the identity.
    e = nz.merge(nz.init((2, 2)), sa)
    np.testing.assert_allclose(e.mean, sa.mean, rtol=1e-6)
    np.testing.assert_allclose(e.m2, sa.m2, rtol=1e-6)


def test_mask_counts_only_valid_samples():
    x = np.array([[1.0], [3.0], [100.0], [5.0]], np.float32)
    s = nz.update(nz.init(1), x, mask=np.array([1, 1, 0, 1]))
    # 1, 3, 5: mean 3, population var 8/3
    np.testing.assert_allclose(s.count, 3)
    np.testing.assert_allclose(s.mean, [3.0], rtol=1e-6)
    np.testing.assert_allclose(nz.variance(s), [8 / 3], rtol=1e-6)


def test_all_reduce_over_named_axis_equals_global():
    """Four 'devices' (vmap with an axis name, as shard_map would) each see their own batch."""
    rng = np.random.default_rng(2)
    shards = rng.normal(size=(4, 9, 3)).astype(np.float32) * np.array([1, 2, 3]) + np.arange(4)[
        :, None, None]
    state = nz.update(nz.init(3), rng.normal(size=(5, 3)).astype(np.float32))
    out = jax.vmap(lambda x: nz.update(state, x, axis_name="d"), axis_name="d")(shards)
    want = nz.merge(state, nz.batch_stats(shards.reshape(-1, 3), 1))
    for i in range(4):  # every replica ends identical and equal to the global update
        np.testing.assert_allclose(out.count[i], want.count)
        np.testing.assert_allclose(out.mean[i], want.mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out.m2[i], want.m2, rtol=1e-5)


def test_normalize_clip_empty_state_and_inverse():
    s0 = nz.init(2)
    np.testing.assert_allclose(nz.normalize(s0, jnp.array([0.5, 9.0]), clip=5.0, eps=0.0),
                               [0.5, 5.0])
    s = nz.update(s0, np.array([[0.0, 10.0], [2.0, 10.0]], np.float32))  # var 1 and 0
    y = nz.normalize(s, jnp.array([[3.0, 10.5]]), clip=5.0, eps=1e-4)
    np.testing.assert_allclose(y, [[2.0 / np.sqrt(1 + 1e-4), 5.0]], rtol=1e-5)
    z = nz.normalize(s, jnp.array([[-1.5, 10.001]]), eps=1e-4)
    np.testing.assert_allclose(nz.denormalize(s, z, eps=1e-4), [[-1.5, 10.001]], rtol=1e-6)
    with pytest.raises(ValueError, match="fewer axes"):
        nz.batch_stats(np.zeros(3), 2)
