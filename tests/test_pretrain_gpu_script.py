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
# The saved form's env_state is the envs' snapshot: 8192 x (76 + 75 + 3 + 2) x 4 bytes.
GPU_SIZES = {"params": 12980780, "opt_state": 25961576, "disc_params": 3465220,
             "disc_opt_state": 6930456, "obs_stats": 7476, "amp_stats": 1332,
             "replay": 265600012, "env_state": 8192 * 156 * 4, "rng": 8, "iteration": 4}


def test_state_omit_keeps_the_core_and_what_fits(pg):
    assert pg.state_omit(GPU_SIZES, 48 * MiB) == ("env_state", "replay")
    assert pg.state_omit(GPU_SIZES, 64 * MiB) == ("replay",)
    assert pg.state_omit(GPU_SIZES, 310 * MiB) == ()
    assert pg.state_omit(GPU_SIZES, 1 * MiB) == ("env_state", "replay")  # core: always
    core = sum(v for k, v in GPU_SIZES.items() if k not in ("replay", "env_state"))
    # 47.1 MiB in three parts: with state.json, metrics.jsonl, evals.jsonl, eval.json and the log,
    # the 8 files a call returns; the snapshot makes a fourth.
    assert -(-core // PART_BYTES) == 3
    assert -(-(core + GPU_SIZES["env_state"]) // PART_BYTES) == 4


def test_the_saved_form_matches_the_sizes_above(pg, motions_dir):
    """What `saved_form` holds at the GPU config, by shape alone (no compile)."""
    import jax

    from mjxrestore.config import load_config
    from mjxrestore.rl import run as R
    from mjxrestore.rl.checkpoint import train_state_nbytes

    cfg = load_config(overrides=pg.DEFAULTS + ["env.num_envs=8192", "humanoid.contact_mode=floor",
                                               "env.impl=jax"])
    trainer, _ = R.build(cfg)
    shape = jax.eval_shape(lambda: pg.saved_form(trainer, trainer.init(jax.random.PRNGKey(0))))
    assert train_state_nbytes(shape) == GPU_SIZES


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
    n = s.env_state.steps.shape[0]  # envs part-way through their episodes
    state = trainer.place(s._replace(opt_state=set_learning_rate(s.opt_state, 3e-3),
                                     iteration=np.int32(5), env_state=s.env_state.replace(
                                         steps=np.arange(3, 3 + n, dtype=np.int32))))
    full = tmp_path / "full"
    save_train_state(full, pg.saved_form(trainer, state),
                     {"clip_names": ["humanoid3d_walk"], "clip_weights": [1.0], "omitted": []})
    got, w, note = pg.resume_state(trainer, cfg, clips, trainer.init_placed(jax.random.PRNGKey(1)),
                                   str(full), True)
    for f in state._fields:
        if f in ("env_state", "amp_hist"):
            continue
        for a, b in zip(jax.tree_util.tree_leaves(getattr(got, f)),
                        jax.tree_util.tree_leaves(getattr(state, f))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the envs continue: same physics state, clip, time, step count; observations recomputed
    for name in ("clip_id", "time", "steps", "rng"):
        np.testing.assert_array_equal(np.asarray(getattr(got.env_state, name)),
                                      np.asarray(getattr(state.env_state, name)), err_msg=name)
    for name in ("obs", "amp_obs"):  # recomputed outside the jitted init: float rounding
        np.testing.assert_allclose(np.asarray(getattr(got.env_state, name)),
                                   np.asarray(getattr(state.env_state, name)), atol=1e-4,
                                   err_msg=name)
    for name in ("qpos", "qvel"):
        np.testing.assert_array_equal(np.asarray(getattr(got.env_state.data, name)),
                                      np.asarray(getattr(state.env_state.data, name)))
    for a, b in zip(jax.tree_util.tree_leaves(got.amp_hist), jax.tree_util.tree_leaves(
            state.amp_hist)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)
    assert w.tolist() == [1.0] and "whole training state at iteration 5" in note
    assert "the envs continue their episodes" in note
    after, _ = trainer.compile(got)(got)  # the iteration donates the state: no shared buffers
    assert int(after.iteration) == 6

    # a state saved without the snapshot (the GPU's at --state-mib 48) starts its envs anew
    bare = tmp_path / "bare"
    save_train_state(bare, pg.saved_form(trainer, state), {"omitted": ["env_state"]},
                     omit=("env_state",))
    fresh = trainer.init_placed(jax.random.PRNGKey(1))
    got, _, note = pg.resume_state(trainer, cfg, clips, fresh, str(bare), False)
    np.testing.assert_array_equal(np.asarray(got.env_state.data.qpos),
                                  np.asarray(fresh.env_state.data.qpos))
    assert "except env_state (fresh)" in note and int(got.iteration) == 5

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
