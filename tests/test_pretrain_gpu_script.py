"""experiments/pretrain_gpu.py: the time kept for the final export and evaluation before a call's
deadline follows what this run's newest evaluation took (the final one reuses its program), with a
floor; the flag's value only holds until one has been timed. What of the training state is written
at the GPU config, and --resume from a whole state or from a policy export alone."""

import pytest
from experiment_scripts import load_script

from mjxrestore.rl.checkpoint import PART_BYTES


@pytest.fixture(scope="module")
def pg():
    return load_script("pretrain_gpu")


def test_final_reserve(pg):
    assert pg.final_reserve(90.0, []) == 90.0          # nothing timed yet: the flag's reserve
    assert pg.final_reserve(90.0, [28.1, 6.7]) == pytest.approx(23.4)  # 2 x newest + 10
    assert pg.final_reserve(90.0, [2.0]) == 20.0       # the floor
    assert pg.final_reserve(90.0, [200.0]) == 410.0    # slow ones (a CPU): over the flag


MiB = 2**20
# train_state_nbytes of Trainer.init at the GPU config (pretrain_gpu's DEFAULTS, env.num_envs=8192,
# humanoid.contact_mode=floor, amp defaults; env.impl=jax, measured with jax.eval_shape).
GPU_SIZES = {"params": 12980780, "opt_state": 25961576, "disc_params": 3465220,
             "disc_opt_state": 6930456, "obs_stats": 7476, "amp_stats": 1332,
             "replay": 265600012, "env_state": 1329266688, "amp_hist": 5439488, "rng": 8,
             "iteration": 4}


def test_state_omit_keeps_the_core_and_what_fits(pg):
    assert pg.state_omit(GPU_SIZES, 48 * MiB) == ("replay", "env_state", "amp_hist")
    assert pg.state_omit(GPU_SIZES, 310 * MiB) == ("env_state", "amp_hist")
    assert pg.state_omit(GPU_SIZES, 2 * 2**30) == ()
    assert pg.state_omit(GPU_SIZES, 1 * MiB) == ("replay", "env_state", "amp_hist")  # core: always
    core = sum(v for k, v in GPU_SIZES.items() if k not in ("replay", "env_state", "amp_hist"))
    # 47.1 MiB in three parts: with state.json, metrics.jsonl, evals.jsonl, eval.json and the log,
    # the 8 files a call returns.
    assert -(-core // PART_BYTES) == 3


def test_resume_whole_state_or_policy_and_discriminator_alone(pg, motions_dir, tmp_path):
    """--resume: a folder with a training state gives it back whole (and the clip start weights
    of its manifest); one with only policy.msgpack + disc.msgpack gives those with a fresh
    optimiser, and says so."""
    import jax
    import numpy as np
    from flax import serialization

    from mjxrestore.config import load_config
    from mjxrestore.rl import run as R
    from mjxrestore.rl.checkpoint import save_train_state
    from mjxrestore.rl.export import export_policy
    from mjxrestore.rl.optim import get_learning_rate, set_learning_rate
    from tiny_training import tiny_overrides

    cfg = load_config(overrides=tiny_overrides(motions_dir))
    trainer, clips = R.build(cfg)
    s = trainer.init_placed(jax.random.PRNGKey(0))
    state = trainer.place(s._replace(opt_state=set_learning_rate(s.opt_state, 3e-3),
                                     iteration=np.int32(5)))
    full = tmp_path / "full"
    save_train_state(full, state, {"clip_names": ["humanoid3d_walk"], "clip_weights": [1.0],
                                   "omitted": []})
    got, w, note = pg.resume_state(trainer, cfg, clips, trainer.init_placed(jax.random.PRNGKey(1)),
                                   str(full), True)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert w.tolist() == [1.0] and "whole training state at iteration 5" in note

    old = tmp_path / "old"
    export_policy(old / "policy.msgpack", trainer, state, cfg)
    (old / "disc.msgpack").write_bytes(serialization.to_bytes(
        {"params": jax.device_get(state.disc_params),
         "amp_stats": jax.device_get(state.amp_stats._asdict())}))
    got, w, note = pg.resume_state(trainer, cfg, clips, trainer.init_placed(jax.random.PRNGKey(1)),
                                   str(old), True)
    assert int(got.iteration) == 5 and w is None and "start fresh" in note
    np.testing.assert_array_equal(got.params.policy["params"]["log_std"],
                                  state.params.policy["params"]["log_std"])
    assert float(get_learning_rate(got.opt_state)) == np.float32(cfg.ppo.learning_rate)


def test_resume_boundaries_compare_the_rows_around_each_resume(pg):
    """job_resume_check's summary: a resume is where `elapsed_s` starts again; the rows before and
    after it against the row-to-row noise within the runs."""
    ep = [1.0, 1.2, 1.0, 1.2, 1.0, 1.2, 0.5, 0.7, 0.5]
    rows = [{"iteration": 10 * (k + 1), "elapsed_s": t, "episode/length": e}
            for k, (t, e) in enumerate(zip([5, 10, 15, 4, 9, 14, 3, 8, 13], ep))]
    out = pg.resume_boundaries(rows, n=2)
    assert [b["iteration"] for b in out] == [30, 60]
    assert out[0]["before"]["episode/length"] == pytest.approx(1.1)
    assert out[0]["after"]["episode/length"] == pytest.approx(1.1)
    assert out[1]["after"]["episode/length"] == pytest.approx(0.6)  # a drop
    assert out[1]["noise"]["episode/length"] == pytest.approx(0.2)  # all steps are +-0.2
    assert "reward/task" not in out[0]["before"]
