"""MuJoCo Warp (`env.impl=warp`) under a vmap over env batches, on warp-lang's CPU backend.

Warp's Data keeps buffers shared by all worlds (contacts, counters) that vmap passes through
unbatched. A program vmapped over something besides worlds (adapt's clips, a sweep's members)
once leaked them out of its vmap (UnexpectedTracerError at the first adaptation step on the
GPU, 2026-12-22), and stacked training states gave them a member axis Warp rejects. These tests
run those programs on the CPU backend, which reproduced the fault: a stepped copy must equal the
same batch stepped alone, and adapt_many and a two-seed pre-training must run to the end.
Warp compiles its kernels for the CPU on first use (about a minute; cached in ~/.cache/warp).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("warp", reason="warp-lang is part of the test extras (pip install -e .[test])")

from mjxrestore.config import load_config  # noqa: E402
from mjxrestore.env import imitation as E  # noqa: E402
from mjxrestore.motion.formats.deepmimic import load_deepmimic  # noqa: E402
from mjxrestore.motion.library import build_library  # noqa: E402

NUM_ENVS = 4


@pytest.fixture(scope="module")
def walk(motions_dir):
    return load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30).slice(0, 24)


def test_env_batches_vmapped_on_warp_step_like_one_batch(walk):
    """Two copies of a 4-env batch, vmapped: the frozen copy (E.select with a per-copy flag) is
    kept exactly, the other equals the batch stepped alone, and the contact buffer stays one
    unbatched buffer sized for every world (E.make_params(copies=2))."""
    cfg = load_config(overrides=["env.impl=warp", f"env.num_envs={NUM_ENVS}",
                                 "humanoid.contact_mode=floor"])
    lib = build_library([walk], fps=cfg.env.control_hz)
    ep = E.make_params(cfg.env, lib, cfg.humanoid, copies=2)
    import warp  # put_model(impl="warp") silenced its per-kernel "Module ... load" lines

    assert warp.config.log_level == warp.LOG_WARNING
    keys = jax.random.split(jax.random.PRNGKey(0), NUM_ENVS)
    one = jax.jit(jax.vmap(lambda k: E.reset(ep, k)))(keys)
    action = 0.3 * jnp.sin(jnp.arange(69, dtype=jnp.float32))
    step = jax.vmap(lambda s: E.step(ep, s, action))

    def per_copy(st, frozen):
        new = E.select(frozen, st, step(st))
        return new.replace(data=E.shared_from(ep.data0, new.data))

    states = E.stack([one, one])
    slots = E.WARP_BUFFERS["floor"][0] * NUM_ENVS * 2
    assert states.data._impl.contact__pos.shape == (slots, 3)  # not stacked
    many = jax.jit(jax.vmap(per_copy))
    alone = jax.jit(step)
    out, ref = states, one
    for _ in range(3):
        out = many(out, jnp.array([True, False]))
        ref = alone(ref)
    assert out.data.qpos.shape == (2, NUM_ENVS, 76)
    assert out.data._impl.contact__pos.shape == (slots, 3)
    np.testing.assert_array_equal(np.asarray(out.data.qpos[0]), np.asarray(one.data.qpos))
    moved = np.abs(np.asarray(out.data.qpos[1]) - np.asarray(one.data.qpos)).max()
    assert moved > 0.05
    np.testing.assert_allclose(np.asarray(out.data.qpos[1]), np.asarray(ref.data.qpos),
                               atol=1e-4)
    np.testing.assert_allclose(np.asarray(out.reward[1]), np.asarray(ref.reward), atol=1e-4)


def test_adapt_many_runs_its_iterations_on_warp(walk):
    """adapt_many over three clips in two slots on warp: every adaptation iteration runs (the
    step the tracer escaped from), the third clip takes a freed slot (the slot refill selects
    per clip, as the step does), and every evaluation returns a finite tracking error."""
    from mjxrestore.adaptation import adapt_many

    cfg = load_config(overrides=[
        "env.impl=warp", f"adapt.num_envs={NUM_ENVS}", "adapt.max_iters=2", "adapt.eval_every=1",
        "adapt.unroll_length=8", "adapt.num_minibatches=2", "adapt.num_epochs=2",
        "ppo.policy_sizes=[64,64]", "ppo.value_sizes=[64,64]", "humanoid.contact_mode=floor",
        "adapt.contact_mode=floor"])
    results = adapt_many([walk, walk.slice(4, 24), walk.slice(2, 20)], policy=None, config=cfg,
                         progress=False, slots=2)
    assert len(results) == 3
    for res in results:
        assert res.iterations == 2 or res.success
        assert len(res.history) == res.iterations
        for row in res.history:
            assert np.isfinite(float(row["reward/total"]))
            assert float(row["adapt/value_update"]) > 0.0
        assert all(np.isfinite(e["mpjpe_g"]) for e in res.evaluations)
        assert np.all(np.isfinite(np.asarray(res.clip.root_pos)))


def test_vmapped_seeds_pretrain_on_warp(motions_dir, tmp_path):
    """train.vmap_seeds=2 on warp (stacked states, members vmapped): one iteration runs and the
    two seeds export different, finite controllers."""
    from mjxrestore.rl import run as R
    from mjxrestore.rl.export import load_policy_export
    from tiny_training import tiny_overrides

    cfg = load_config(overrides=tiny_overrides(
        motions_dir, "env.impl=warp", f"env.num_envs={NUM_ENVS}", "humanoid.contact_mode=floor",
        "train.vmap_seeds=2", "train.iterations=1", "train.log_every=1",
        "train.vmap_select=reward", "train.checkpoint_every=1", f"train.run_dir={tmp_path}"))
    R.pretrain(cfg, progress=False)
    a = load_policy_export(tmp_path / f"policy_seed{cfg.seed}.msgpack").params
    b = load_policy_export(tmp_path / f"policy_seed{cfg.seed + 1}.msgpack").params
    leaves_a = jax.tree_util.tree_leaves(a.policy)
    leaves_b = jax.tree_util.tree_leaves(b.policy)
    assert all(np.all(np.isfinite(x)) for x in leaves_a + leaves_b)
    assert max(float(np.abs(x - y).max()) for x, y in zip(leaves_a, leaves_b)) > 0.0
