"""Several trainings in one vmapped program: seeds and numeric sweeps equal their separate runs.

The trainer tests' tiny config (tests/tiny_training.py). Two programs are compiled per session: the
plain single-training iteration (the reference, shared with test_trainer) and the two-member
vmapped iteration, which every `pretrain` call below shares through the persistent compilation
cache (seeds-only and two-point sweeps have the same shapes; the hyperparameters are arguments).
Selection by the logged task reward keeps the evaluation rollout out of these tests.
"""

import json

import jax
import numpy as np
import pytest

from mjxrestore.config import load_config
from mjxrestore.env import imitation as E
from mjxrestore.rl import run as R
from mjxrestore.rl import sweep as SW
from mjxrestore.rl.export import PolicyParams, load_policy_export
from mjxrestore.rl.optim import get_learning_rate
from mjxrestore.rl.trainer import CompiledIteration
from tiny_training import EPOCHS, LR, MINIBATCHES, tiny_overrides

ITERS = 2
UPDATES = ITERS * EPOCHS * MINIBATCHES  # optimiser steps per run


def overrides(motions_dir, run_dir, *extra):
    """The tiny config the trainer tests compile (tests/tiny_training.py), as a pre-training run."""
    return tiny_overrides(motions_dir, "train.vmap_select=reward", f"train.iterations={ITERS}",
                          "train.log_every=1", "train.checkpoint_every=1",
                          f"train.run_dir={run_dir}", *extra)


@pytest.fixture(scope="module")
def single(tiny_training):
    """(trainer, compiled plain iteration) of the base config: the separate runs."""
    return tiny_training


def run_single(trainer, compiled, seed, iters, env_trainer=None):
    """A separate training: (state, metrics per iteration) of `iters` plain iterations from seed
    `seed`. `env_trainer` (built from another grid point's config) supplies the initial state
    and env params; the learning rate is optimiser state, so the compiled program is the same."""
    src = env_trainer or trainer
    step = CompiledIteration(compiled._fn, src.replicated_env_params())
    state = src.init_placed(jax.random.PRNGKey(seed))
    history = []
    for _ in range(iters):
        state, m = step(state)
        history.append({k: float(v) for k, v in m.items()})
    return state, history


def exported(state):
    return PolicyParams.of_state(state)


# The policy mean after the second iteration's update: on this tiny config that update runs at
# an approximate KL of ~8 (lr 1e-3), so many probability ratios sit at PPO's clip boundary and the
# rounding of batching can decide which samples are clipped (our reading: after one iteration the
# policy matches to rounding; the second update is where it parts). Measured on an AMD EPYC
# (2026-12-21): up to 3.9e-4 (weights of scale 0.29), while the value function, the observation
# statistics and every logged metric agree to ~1e-6 and the two seeds' parameters differ by > 1e-2.
POLICY_ATOL = 1e-3


def assert_same_params(actual, expected):
    """Equal up to float rounding, except the first-layer weights of observation features that
    are zero by construction (variance ~1e-16, e.g. a heading-frame rotation component): their
    gradients are rounding noise (~1e-8) that Adam's g / (|g| + eps) turns into steps of up to
    +-lr, so any change of rounding (here, batching) moves them by up to lr per update. Those
    rows are only held to that bound, and the policy mean to POLICY_ATOL (see there)."""
    stats = expected.obs_stats
    var = np.asarray(stats.m2) / max(float(stats.count), 1.0)
    quiet = var < 1e-10
    assert quiet.sum() <= 4  # the few structural zeros, not a masked failure
    bound = 2 * LR * UPDATES
    a = jax.tree_util.tree_leaves_with_path(actual)
    e = jax.tree_util.tree_leaves(expected)
    assert len(a) == len(e)
    for (path, x), y in zip(a, e):
        x, y, name = np.asarray(x), np.asarray(y), jax.tree_util.keystr(path)
        if x.ndim == 2 and x.shape[0] == quiet.size:
            assert np.abs(x[quiet] - y[quiet]).max() <= bound, name
            x, y = x[~quiet], y[~quiet]
        atol = POLICY_ATOL if name.startswith(".policy['params']['mean']") else 2e-6
        np.testing.assert_allclose(x, y, rtol=2e-4, atol=atol, err_msg=name)


def assert_same_metrics(log_rows, history):
    assert len(log_rows) == len(history)
    for row, ref in zip(log_rows, history):
        for k in ("reward/task", "reward/style", "ppo/loss", "ppo/approx_kl", "amp/accuracy",
                  "amp/loss", "value/target"):
            assert row[k] == pytest.approx(ref[k], rel=1e-4, abs=1e-6), k


def rows(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_two_seeds_in_one_program_equal_two_single_runs(single, motions_dir, tmp_path):
    """train.vmap_seeds=2 trains seeds 3 and 4 side by side: each seed's exported parameters
    equal a plain run of that seed; metrics rows carry the seed; the best seed is the run's
    policy; the checkpoint holds both (a resumed, finished run exports the same)."""
    trainer, compiled = single
    run_dir = tmp_path / "seeds"
    cfg = load_config(overrides=overrides(motions_dir, run_dir, "seed=3", "train.vmap_seeds=2"))
    path = R.pretrain(cfg, progress=False)
    assert path == str(run_dir / "policy.msgpack")

    out = {s: run_single(trainer, compiled, s, ITERS) for s in (3, 4)}
    refs = {s: o[0] for s, o in out.items()}
    moved = [float(np.abs(np.asarray(a) - np.asarray(b)).max()) for a, b in zip(
        jax.tree_util.tree_leaves(refs[3].params), jax.tree_util.tree_leaves(refs[4].params))]
    assert max(moved) > 10 * POLICY_ATOL  # the two seeds really are different trainings
    for s in (3, 4):
        export = load_policy_export(run_dir / f"policy_seed{s}.msgpack")
        header = export.header
        assert header.extra["seed"] == s and header.config["seed"] == s
        assert header.iteration == ITERS
        assert_same_params(export.params, exported(refs[s]))

    log = rows(run_dir / "metrics.jsonl")
    assert [(r["iteration"], r["seed"]) for r in log] == [(1, 3), (1, 4), (2, 3), (2, 4)]
    for s in (3, 4):
        assert_same_metrics([r for r in log if r["seed"] == s], out[s][1])
    sel = json.loads((run_dir / "selection.json").read_text())
    task = {s: np.mean([r["reward/task"] for r in log if r["seed"] == s]) for s in (3, 4)}
    assert sel["best_seed"] == max(task, key=task.get)
    best = load_policy_export(path)
    assert best.header.extra["seed"] == sel["best_seed"]
    assert_same_params(best.params, exported(refs[sel["best_seed"]]))

    # Resume: a different layout is refused before compiling; the same one restores the
    # stacked checkpoint (here finished: nothing left to train, the export is the same).
    bad = load_config(overrides=overrides(motions_dir, run_dir, "seed=3", "train.vmap_seeds=3",
                                          "train.resume=true"))
    with pytest.raises(ValueError, match="train.resume=true, but its checkpoints hold"):
        R.pretrain(bad, progress=False)
    before = load_policy_export(run_dir / "policy_seed4.msgpack").params
    (run_dir / "policy_seed4.msgpack").unlink()
    again = load_config(overrides=overrides(motions_dir, run_dir, "seed=3",
                                            "train.vmap_seeds=2", "train.resume=true"))
    R.pretrain(again, progress=False)
    after = load_policy_export(run_dir / "policy_seed4.msgpack").params
    for x, y in zip(jax.tree_util.tree_leaves(after), jax.tree_util.tree_leaves(before)):
        np.testing.assert_array_equal(x, y)
    assert len(rows(run_dir / "metrics.jsonl")) == 4


def test_learning_rate_sweep_in_one_program_equals_separate_runs(single, motions_dir, tmp_path):
    """`pretrain ppo.learning_rate=1e-3,3e-3 train.vmap_sweep=true`: both points in one program,
    each point's parameters equal to its own run (the serial sweep's layout: run000/, run001/)."""
    trainer, compiled = single
    run_dir = tmp_path / "sweep"
    base = overrides(motions_dir, run_dir, "train.vmap_sweep=true")
    paths = R.pretrain_grid(overrides=base + ["ppo.learning_rate=1e-3,3e-3"], progress=False)
    assert paths == [str(run_dir / "run000" / "policy.msgpack"),
                     str(run_dir / "run001" / "policy.msgpack")]

    other = R.build(load_config(overrides=base + ["ppo.learning_rate=3e-3"]))[0]
    assert float(get_learning_rate(other.init_placed(jax.random.PRNGKey(0)).opt_state)) == \
        pytest.approx(3e-3)
    refs = [run_single(trainer, compiled, 0, ITERS),
            run_single(trainer, compiled, 0, ITERS, env_trainer=other)]
    diff = [float(np.abs(np.asarray(a) - np.asarray(b)).max()) for a, b in zip(
        jax.tree_util.tree_leaves(refs[0][0].params), jax.tree_util.tree_leaves(refs[1][0].params))]
    assert max(diff) > 1e-3  # the learning rate matters (and is checked in the logged ppo/lr)
    for p, (path, (ref, history)) in enumerate(zip(paths, refs)):
        export = load_policy_export(path)
        assert export.header.ppo["learning_rate"] == [1e-3, 3e-3][p]
        assert_same_params(export.params, exported(ref))
        log = rows(run_dir / f"run{p:03d}" / "metrics.jsonl")
        assert [(r["iteration"], r["point"], r["seed"]) for r in log] == [(1, p, 0), (2, p, 0)]
        assert_same_metrics(log, history)
        assert log[-1]["ppo/lr"] == pytest.approx([1e-3, 3e-3][p])
        saved = load_config(run_dir / f"run{p:03d}" / "config.yaml")
        assert saved.ppo.learning_rate == [1e-3, 3e-3][p]
    summary = json.loads((run_dir / "sweep.json").read_text())
    assert [pt["overrides"][-1] for pt in summary["points"]] == ["ppo.learning_rate=1e-3",
                                                                "ppo.learning_rate=3e-3"]


@pytest.mark.parametrize("axis,key", [("ppo.unroll_length=4,8", "ppo.unroll_length"),
                                      ("env.num_envs=4,8", "env.num_envs"),
                                      ("ppo.lr_factor=1.5,2.0", "ppo.lr_factor"),
                                      ("seed=0,1", "seed")])
def test_grid_that_changes_the_program_is_refused_before_compiling(motions_dir, tmp_path, axis,
                                                                   key):
    run_dir = tmp_path / "bad"
    with pytest.raises(ValueError, match=rf"changes {key} \("):
        R.pretrain_grid(overrides=overrides(motions_dir, run_dir, "train.vmap_sweep=true",
                                            axis), progress=False)
    assert not run_dir.exists()  # nothing built, nothing written


def test_vmapped_runs_are_single_device_and_clipping_is_static(motions_dir, tmp_path):
    run_dir = tmp_path / "bad"
    cfg = load_config(overrides=overrides(motions_dir, run_dir, "train.vmap_seeds=2",
                                          "train.num_devices=2"))
    with pytest.raises(ValueError, match="single device"):
        R.pretrain(cfg, progress=False)
    with pytest.raises(ValueError, match="ppo.max_grad_norm is 0"):
        R.pretrain_grid(overrides=overrides(motions_dir, run_dir, "train.vmap_sweep=true",
                                            "ppo.max_grad_norm=0,1"), progress=False)
    with pytest.raises(ValueError, match="reweight_every=5.*single trainings"):
        R.pretrain(load_config(overrides=overrides(motions_dir, run_dir, "train.vmap_seeds=2",
                                                   "train.reweight_every=5")), progress=False)
    assert not run_dir.exists()
    with pytest.raises(ValueError, match="train.vmap_seeds"):
        load_config(overrides=["train.vmap_seeds=0"])


def test_env_hparams_match_the_env_and_sweepable_keys_exist():
    """Every sweepable key is a real config key, and env_hparams (make_params' EnvHP) reads them."""
    from mjxrestore.config import to_dict

    cfg = load_config(overrides=["env.reward.w_pos=0.7", "env.termination.d_term=0.4",
                                 "env.action_scale=0.3"])
    flat = SW._flat(to_dict(cfg))
    keys = SW.sweepable_keys()
    assert set(keys) <= set(flat)
    assert {"ppo.learning_rate", "ppo.gamma", "amp.reward_weight", "env.reward.w_pos",
            "env.termination.d_term", "env.action_scale"} <= set(keys)
    hp = E.env_hparams(cfg.env)
    assert float(hp.w_pos) == pytest.approx(0.7) and float(hp.d_term) == pytest.approx(0.4)
    assert float(hp.action_scale) == pytest.approx(0.3)
