"""The jitted PPO+AMP iteration: runs, learns, resumes exactly, and shards without changing results.

The tiny config of tests/tiny_training.py is compiled once per session and shared with the vmap
tests (an MJX env inside a training iteration takes minutes to compile on this CPU). The
sharded-vs-single check runs in a subprocess with two forced host devices.
"""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from mjxrestore.rl.checkpoint import (Checkpointer, load_train_state, policy_from_train_state,
                                     save_train_state)
from mjxrestore.rl.export import PolicyHeader, load_policy_export, save_policy
from mjxrestore.rl.optim import get_learning_rate, set_learning_rate
from mjxrestore.rl.trainer import Trainer
from tiny_training import NUM_ENVS, UNROLL


@pytest.fixture(scope="module")
def trainer(tiny_training):
    return tiny_training[0]


@pytest.fixture(scope="module")
def compiled(tiny_training):
    return tiny_training[1]


def _run(trainer, compiled, seed, iters):
    state = trainer.init_placed(jax.random.PRNGKey(seed))
    history = []
    for _ in range(iters):
        state, m = compiled(state)
        history.append({k: float(v) for k, v in m.items()})
    return state, history


def test_iteration_runs_finite_without_recompiling(trainer, compiled):
    state0 = trainer.init_placed(jax.random.PRNGKey(1))
    p0 = jax.tree_util.tree_map(np.asarray, state0.params)
    state, m = compiled(state0)
    state, m = compiled(state)
    assert int(state.iteration) == 2
    assert compiled._cache_size() == 1
    for k, v in m.items():
        assert np.isfinite(float(v)), k
    assert 0.0 <= float(m["amp/accuracy"]) <= 1.0 and float(m["reward/style"]) >= 0.0
    moved = jax.tree_util.tree_map(lambda a, b: float(np.abs(np.asarray(a) - b).max()),
                                   state.params, p0)
    assert max(jax.tree_util.tree_leaves(moved)) > 0.0
    assert float(state.obs_stats.count) == NUM_ENVS * UNROLL * 2
    assert int(state.replay.size) == NUM_ENVS * UNROLL * 2


def test_ppo_learns_to_track_the_walk(trainer, compiled):
    """PPO repairs a controller whose PD targets are all off by +0.3 rad: the tracking reward of
    the last iterations clearly exceeds the untrained policy's, averaged over two seeds. (The
    learning rate lives in the optimiser state: raising it here does not recompile.)"""
    gains = []
    for seed in (2, 3):
        state = trainer.init_placed(jax.random.PRNGKey(seed))
        policy = jax.tree_util.tree_map(lambda x: x, state.params.policy)
        out = policy["params"]["mean"]["out"]
        out["bias"] = out["bias"] + 0.6  # x action_scale 0.5 = 0.3 rad on every hinge
        state = trainer.place(state._replace(params=state.params._replace(policy=policy),
                                             opt_state=set_learning_rate(state.opt_state, 3e-3)))
        track = []
        for _ in range(25):
            state, m = compiled(state)
            track.append(float(m["env/reward/pos"]) + float(m["env/reward/rot"]))
        gains.append(np.mean(track[-5:]) - np.mean(track[:3]))
    assert np.mean(gains) > 0.05, gains


def test_checkpoint_resume_gives_the_identical_next_iteration(trainer, compiled, tmp_path):
    state, _ = _run(trainer, compiled, 4, 2)
    host = jax.tree_util.tree_map(np.asarray, state)
    ckpt = Checkpointer(tmp_path / "ckpt", every=1)
    ckpt.save(2, state)
    step, restored = ckpt.restore(state)
    assert step == 2
    a, ma = compiled(trainer.place(host))
    b, mb = compiled(trainer.place(jax.tree_util.tree_map(np.asarray, restored)))
    for x, y in zip(jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(b.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert float(ma["reward/total"]) == float(mb["reward/total"])


def test_a_run_stopped_saved_and_resumed_equals_one_that_did_not_stop(trainer, compiled,
                                                                        tmp_path):
    """N + M iterations straight vs N, `save_train_state` (several parts), `load_train_state` into
    a state initialised from another seed, M more: every leaf bitwise equal (parameters, both
    optimisers' moments, counts and learning rates, normalisers, replay, envs, AMP histories,
    RNG, iteration). The same compiled program runs both on the same CPU, so equal inputs give
    equal outputs."""
    N, M = 2, 2

    def start(seed):  # a learning rate that is not the config's, as the KL rule leaves it
        s = trainer.init_placed(jax.random.PRNGKey(seed))
        return trainer.place(s._replace(opt_state=set_learning_rate(s.opt_state, 3e-3)))

    def run(state, iters):
        for _ in range(iters):
            state, _ = compiled(state)
        return state

    straight = jax.device_get(run(start(8), N + M))
    stopped = run(start(8), N)
    manifest = save_train_state(tmp_path, stopped, {"iteration": N}, part_bytes=2**20)
    assert len(manifest["parts"]) > 1 and not manifest["omitted"]
    loaded, extra = load_train_state(tmp_path, start(9))
    assert extra == {"iteration": N} and float(get_learning_rate(loaded.opt_state)) == \
        np.float32(3e-3)
    resumed = jax.device_get(run(trainer.place(loaded), M))
    assert int(resumed.iteration) == N + M and int(resumed.opt_state.inner_state[1][0].count) \
        == (N + M) * trainer.ppo.num_epochs * trainer.ppo.num_minibatches
    flat, _ = jax.tree_util.tree_flatten_with_path(straight)
    for (path, a), b in zip(flat, jax.tree_util.tree_leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b),
                                      err_msg=jax.tree_util.keystr(path))

    # The policy export from the files equals the state's, through the shipped format.
    st = trainer.env_params.static
    header = PolicyHeader(N + M, st.observation_size, st.action_size,
                          {"ppo": dataclasses.asdict(trainer.ppo)})
    save_train_state(tmp_path, resumed, {"policy_header": header.to_json()})
    export = policy_from_train_state(tmp_path)
    as_json = json.loads(json.dumps(header.to_json()))
    assert export.header.to_json() == as_json
    path = tmp_path / "policy.msgpack"
    save_policy(path, export)
    back = load_policy_export(path)
    assert back.header == export.header
    for a, b in zip(jax.tree_util.tree_leaves(back.params.policy),
                    jax.tree_util.tree_leaves(resumed.params.policy)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.params.obs_stats.mean, resumed.obs_stats.mean)


def test_a_state_saved_without_envs_and_replay_resumes_with_fresh_ones(trainer, compiled,
                                                                        tmp_path):
    """What a GPU run writes (its env states and replay are too big for the files): the learned
    state comes back, the envs are those of the state loaded into and the replay is empty, and
    the next iteration runs and refills it."""
    state, _ = _run(trainer, compiled, 10, 1)
    host = jax.device_get(state)
    save_train_state(tmp_path, state, omit=("replay", "env_state", "amp_hist"))
    like = trainer.init_placed(jax.random.PRNGKey(11))
    loaded, _ = load_train_state(tmp_path, like)
    np.testing.assert_array_equal(np.asarray(loaded.params.value["params"]["mlp"]["out"]["kernel"]),
                                  host.params.value["params"]["mlp"]["out"]["kernel"])
    np.testing.assert_array_equal(np.asarray(loaded.env_state.data.qpos),
                                  np.asarray(like.env_state.data.qpos))
    assert int(loaded.replay.size) == 0 and int(loaded.iteration) == 1
    nxt, m = compiled(trainer.place(loaded))
    assert int(nxt.iteration) == 2 and int(nxt.replay.size) == NUM_ENVS * UNROLL
    assert all(np.isfinite(float(v)) for v in m.values())


def test_reweighting_evaluates_logs_and_rebinds_without_recompiling(trainer, compiled,
                                                                     motions_dir, tmp_path):
    """`sampling.reweight`: an evaluation of every clip from frame 0, one evals.jsonl row (the run's
    success curve) with the new start weights, and env params the compiled iteration takes as
    they are."""
    from mjxrestore.config import load_config
    from mjxrestore.motion import clip_set as CS
    from mjxrestore.rl import sampling as S
    from tiny_training import tiny_overrides

    cfg = load_config(overrides=tiny_overrides(motions_dir))
    clips = CS.load_training_clips(cfg)
    state = trainer.init_placed(jax.random.PRNGKey(5))
    path = tmp_path / "evals.jsonl"
    ep = S.reweight(trainer, cfg, state, clips, 7, path, progress=False)
    row = json.loads(path.read_text().splitlines()[-1])
    assert row["iteration"] == 7 and row["names"] == ["humanoid3d_walk"]
    assert 0 < row["fail_frame"][0] <= int(trainer.env_params.lib.max_length)
    assert row["success"][0] in (0.0, 1.0) and row["weights"] == [1.0]
    np.testing.assert_allclose(S.last_clip_weights(path, 1), [1.0])
    assert S.last_clip_weights(path, 2) is None  # another library: not applied
    step = compiled.with_env_params(trainer.replicated_env_params(ep))
    state, m = step(state)
    assert int(state.iteration) == 1 and np.isfinite(float(m["reward/total"]))
    assert compiled._cache_size() == 1


def test_num_envs_must_divide_by_devices_and_minibatches(trainer):
    with pytest.raises(ValueError, match="num_minibatches"):
        Trainer(trainer.env_params, trainer.ppo.__class__(num_minibatches=3), trainer.amp,
                NUM_ENVS, trainer.mesh)


SHARDED = textwrap.dedent("""
    import os, sys, pathlib
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    os.environ["JAX_PLATFORMS"] = "cpu"
    import jax, numpy as np
    from jax.sharding import NamedSharding, PartitionSpec as P
    from mjxrestore.compile_cache import enable_compilation_cache
    if sys.argv[2]:
        enable_compilation_cache(sys.argv[2])
    sys.path[:0] = [sys.argv[3], str(pathlib.Path(sys.argv[3]).parent)]
    from tiny_training import tiny_trainer
    from mjxrestore.rl.trainer import AXIS
    motions = pathlib.Path(sys.argv[1])
    one = tiny_trainer(motions, "env.num_envs=8")
    two = tiny_trainer(motions, "env.num_envs=8", "train.num_devices=2")
    state = one.init_placed(jax.random.PRNGKey(0))
    rng, r_roll = jax.random.split(state.rng)
    env_state, hist, traj = jax.jit(one.rollout)(state, r_roll, one.env_params)
    state = state._replace(rng=rng)
    host = jax.tree_util.tree_map(np.asarray, (state, env_state, hist, traj))
    out = []
    for tr in (one, two):
        st, es, hs, tj = host
        sh = tr.shardings(st)
        split = NamedSharding(tr.mesh, P(AXIS))
        st = jax.device_put(st, sh)
        es = jax.device_put(es, sh.env_state)
        hs = jax.device_put(hs, sh.amp_hist)
        tj = jax.device_put(tj, NamedSharding(tr.mesh, P(None, AXIS)))
        new, m = jax.jit(tr.learn)(st, es, hs, tj, tr.replicated_env_params())
        if tr is two:
            assert len(new.params.policy["params"]["log_std"].sharding.device_set) == 2
            assert len(tj.reward.sharding.device_set) == 2
        out.append(jax.tree_util.tree_map(np.asarray, (new.params, new.disc_params,
                                                       new.obs_stats)))
    for a, b in zip(jax.tree_util.tree_leaves(out[0]), jax.tree_util.tree_leaves(out[1])):
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-5)
    print("SHARDED-OK")
""")


def test_two_devices_give_the_same_parameters_as_one(motions_dir, tmp_path):
    """The learning step (GAE, PPO epochs, discriminator, normalisers) on a batch split over two
    devices equals the one-device result. The rollout is elementwise over envs under shard_map;
    stepping MJX on two forced CPU host devices deadlocks in XLA's CPU runtime (even with no
    collective), so here the rollout runs once on one device and feeds both."""
    script = tmp_path / "sharded.py"
    script.write_text(SHARDED)
    tests = pathlib.Path(__file__).resolve().parent
    cache = jax.config.jax_compilation_cache_dir or ""  # the session's (conftest)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, str(script), str(motions_dir), cache, str(tests)],
                       capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0 and "SHARDED-OK" in r.stdout, r.stdout[-2000:] + r.stderr[-4000:]
