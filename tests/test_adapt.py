"""Test-time adaptation on a tiny config: it improves tracking of a degraded real clip over the
controller it starts from, returns a valid clip of the input's length and fps, logs the residual
force and its penalty, and rejects bad input before compiling anything."""

import dataclasses

import jax
import numpy as np
import pytest

from mjxrestore.adaptation import adapt, adapt_many
from mjxrestore.adaptation.settings import adaptation_settings, validate_clip
from mjxrestore.config import load_config
from mjxrestore.degrade import degrade, preset
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.io import load_clip

# These tests repair a controller broken by 0.5 rad on every hinge (`offset_controller`) in 12
# iterations at a step of 3e-3: a policy change far beyond the trust region that keeps a
# pretrained prior (adapt.kl_stop), so it is off here, with a fixed step; the trust region is
# tested in test_trust_region.py and by `test_default_adaptation_bounds_every_update` below.
OVERRIDES = ["adapt.num_envs=8", "adapt.max_iters=12", "adapt.eval_every=4",
             "adapt.unroll_length=8", "adapt.num_minibatches=2", "adapt.num_epochs=2",
             "adapt.learning_rate=3e-3", "adapt.kl_stop=0", "adapt.lr_schedule=fixed",
             "ppo.policy_sizes=[64,64]", "ppo.value_sizes=[64,64]",
             "ppo.log_std_init=-1.5", "humanoid.contact_mode=feet"]


@pytest.fixture(scope="module")
def degraded_walk(motions_dir):
    walk = load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30).slice(0, 24)
    clip, _ = degrade(walk, preset("mild"), jax.random.PRNGKey(0))
    return clip


def offset_controller(cfg):
    """A 'pretrained' controller without residual-force outputs whose PD targets are all off by
    0.5 rad: it cannot track the clip, so adaptation has something to repair."""
    from mjxrestore.config import to_dict
    from mjxrestore.env.observation import obs_size
    from mjxrestore.rl import normalization as N
    from mjxrestore.rl.export import PolicyExport, PolicyHeader, PolicyParams
    from mjxrestore.rl.networks import ppo_networks_from_config

    _, ppo, _ = adaptation_settings(cfg, cfg.adapt, None)
    nets = ppo_networks_from_config(ppo, obs_size(1), 69)
    params = nets.init(jax.random.PRNGKey(5))
    policy = jax.tree_util.tree_map(np.asarray, params.policy)
    policy["params"]["mean"]["out"]["bias"] = policy["params"]["mean"]["out"]["bias"] + 1.0
    header = PolicyHeader(0, obs_size(1), 69, to_dict(cfg))
    stats = jax.tree_util.tree_map(np.asarray, N.init((obs_size(1),)))
    value = jax.tree_util.tree_map(np.asarray, params.value)
    return PolicyExport(PolicyParams(policy, value, stats), header)


# Training runs in one program, the two-clip one (`adapt_many` of two clips padded to one bucket):
# every test that trains shares it, and the one-clip `adapt` (the same code with a clip axis of
# 1) is run with adapt.max_iters=0, which compiles only its evaluation. Each MJX program takes
# minutes to compile on this CPU; a one-clip training program would add one more.
def two_clips(walk):
    return [walk, walk.slice(4, 24)]


@pytest.fixture(scope="module")
def result(degraded_walk):
    """The walk's result from 12 iterations of `adapt_many` on the walk and a part of it."""
    cfg = load_config(overrides=OVERRIDES)
    return adapt_many(two_clips(degraded_walk), policy=offset_controller(cfg), config=cfg,
                      progress=False)[0]


def test_result_is_a_valid_clip_of_the_input(result, degraded_walk, tmp_path):
    out = result.clip
    assert out.num_frames == degraded_walk.num_frames and out.fps == degraded_walk.fps
    assert np.all(np.isfinite(np.asarray(out.local_rot)))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(out.local_rot), axis=-1), 1.0, atol=1e-4)
    path = out.save(tmp_path / "restored.npz")
    back = load_clip(path)
    np.testing.assert_allclose(np.asarray(back.root_pos), np.asarray(out.root_pos), atol=1e-6)
    # The first frame is the reference state the rollout starts from.
    np.testing.assert_allclose(np.asarray(out.root_pos[0]), np.asarray(degraded_walk.root_pos[0]),
                               atol=1e-3)


def test_training_step_compiles_once_and_its_compile_time_is_counted(result):
    """The 12 iterations ran one compiled training step: the initial states and the step's own
    outputs reach it placed alike. Its compile time (the first call less a later one) is in
    compile_time_s, not in the adaptation time."""
    from mjxrestore.adaptation import programs

    assert programs.train_step._cache_size() == 1
    assert result.compile_time_s > 0.0 and result.wall_time_s > 0.0
    assert result.compile_time_s > result.wall_time_s / result.iterations
    # One clip: its own time in the slot is the call's (less the few lines after it left).
    assert result.wall_time_s <= result.batch_wall_time_s
    assert result.wall_time_s == pytest.approx(result.batch_wall_time_s, rel=0.05)


def test_adaptation_improves_tracking(result):
    """Over the controller it started from: a higher tracking reward in the training rollouts
    (averaged over envs and steps), and a result never worse than the start: without success
    the best evaluated controller is returned (PPO on one clip does not improve monotonically,
    and which of the tiny config's evaluations is best depends on rounding)."""
    assert result.iterations >= 4 and len(result.evaluations) >= 2
    first = np.mean([h["reward/task"] for h in result.history[:2]])
    last = np.mean([h["reward/task"] for h in result.history[-3:]])
    assert last > first + 0.03, (first, last)
    key = lambda e: (e["success"], e["tracked"], -e["mpjpe_g"])  # noqa: E731
    best = max(result.evaluations, key=key)
    assert result.best_iteration == best["iteration"]
    assert result.tracked_fraction == best["tracked"] >= result.evaluations[0]["tracked"]
    assert result.success == best["success"]
    assert 0.0 < result.tracked_fraction <= 1.0
    # The restored clip is that controller's rollout: its frames up to the failure are simulated.
    k = max(result.clip.meta["tracked_frames"] - 6, 1)  # before the cross-fade to the input
    np.testing.assert_allclose(np.asarray(result.clip.root_pos[:k]),
                               np.asarray(result.simulated.root_pos[:k]), atol=1e-6)


def test_residual_force_is_used_penalised_and_logged(result):
    h = result.history[-1]
    assert h["env/residual_force"] > 0.0
    assert h["env/reward/residual"] < 0.0


def test_ablation_switches_reach_the_env():
    cfg = load_config(overrides=["adapt.residual_forces=false", "adapt.relative_reward=false",
                                 "adapt.relative_termination=false"])
    env, ppo, amp = adaptation_settings(cfg, cfg.adapt, None)
    assert not env.residual.enabled and env.reward.mode == "full"
    assert env.termination.mode == "strict" and not amp.enabled
    env, _, _ = adaptation_settings(load_config(), load_config().adapt, None)
    assert env.residual.enabled and env.reward.mode == "relative"
    assert env.termination.mode == "relative"


def test_bad_input_fails_before_compiling(degraded_walk):
    with pytest.raises(ClipError, match="too short"):
        validate_clip(degraded_walk.slice(0, 2), 30.0)
    slow = Clip(5.0, np.zeros((10, 3)), np.broadcast_to([1.0, 0, 0, 0], (10, 24, 4)),
                meta={"source": "slow.npz"})
    with pytest.raises(ClipError, match="slow.npz.*fps"):
        adapt(slow, config=load_config(overrides=OVERRIDES), progress=False)
    with pytest.raises(ClipError, match="expected a mjxrestore Clip"):
        validate_clip(np.zeros((3, 3)), 30.0)


def test_adapt_many_restores_each_clip(degraded_walk):
    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=3", "adapt.eval_every=1",
                                             "adapt.critic_warmup=1"])
    clips = [degraded_walk.slice(0, 16), degraded_walk.slice(4, 24)]
    results = adapt_many(clips, policy=offset_controller(cfg), config=cfg, progress=False)
    assert len(results) == 2
    for clip, res in zip(clips, results):
        assert res.clip.num_frames == clip.num_frames and res.clip.fps == clip.fps
        assert np.all(np.isfinite(np.asarray(res.clip.root_pos)))
        assert res.iterations in (0, 1, 2, 3) and 0.0 <= res.tracked_fraction <= 1.0
        np.testing.assert_allclose(np.asarray(res.clip.root_pos[0]), np.asarray(clip.root_pos[0]),
                                   atol=1e-3)
        # Its best evaluated controller, as `adapt` returns (success, tracked share, MPJPE_g).
        evs = res.evaluations
        # Iteration 1 trained the critic only: its unchanged controller is not evaluated.
        its = [e["iteration"] for e in evs]
        assert its == [0] if evs[0]["success"] else its[:2] == [0, 2], its
        key = lambda e: (e["success"], e["tracked"], -e["mpjpe_g"])  # noqa: E731
        top = max(evs, key=key)
        assert res.best_iteration in [e["iteration"] for e in evs if key(e) == key(top)]
        assert res.success == top["success"]
        assert res.tracked_fraction == pytest.approx(top["tracked"])
    # A clip's start does not depend on its batch: every clip gets the same seed, so the first
    # evaluation equals that of the clip adapted alone.
    alone = adapt(clips[1], policy=offset_controller(cfg), config=load_config(
        overrides=OVERRIDES + ["adapt.max_iters=0"]), progress=False)
    assert alone.evaluations[0]["tracked"] == results[1].evaluations[0]["tracked"]
    assert alone.evaluations[0]["mpjpe_g"] == pytest.approx(results[1].evaluations[0]["mpjpe_g"],
                                                            rel=1e-4)
    # Each clip trained its own parameters (a clip frozen at success keeps its own).
    if results[0].best_iteration and results[1].best_iteration:
        a = results[0].policy.params.policy["params"]["mean"]["out"]["bias"]
        b = results[1].policy.params.policy["params"]["mean"]["out"]["bias"]
        assert np.abs(a - b).max() > 0.0


def test_adapt_many_with_fewer_slots_than_clips_queues_them(degraded_walk):
    """Three clips through two slots: the third enters the slot the first clip to finish leaves,
    from the pretrained controller, and gets what it gets adapted without a queue (same seed,
    same program); each clip runs its own max_iters."""
    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=3", "adapt.eval_every=1",
                                             "adapt.critic_warmup=1"])
    clips = [degraded_walk.slice(0, 16), degraded_walk.slice(4, 24), degraded_walk.slice(2, 20)]
    start = offset_controller(cfg)
    queued = adapt_many(clips, policy=start, config=cfg, progress=False, slots=2)
    alone = adapt_many([clips[2], clips[0]], policy=start, config=cfg, progress=False)[0]
    assert len(queued) == 3
    for clip, res in zip(clips, queued):
        assert res.clip.num_frames == clip.num_frames
        assert np.all(np.isfinite(np.asarray(res.clip.root_pos)))
        won = [e["iteration"] for e in res.evaluations if e["success"]]
        assert res.iterations == (min(won) if won else 3)
        assert len(res.history) == res.iterations
    # Times: one for the call, and each clip's own time in its slot within it; the third clip
    # entered after the first had left, and a clip that adapted spent time on it.
    batch = queued[0].batch_wall_time_s
    assert all(r.batch_wall_time_s == batch for r in queued) and batch > 0.0
    assert all(0.0 <= r.wall_time_s <= batch for r in queued)
    assert all(r.wall_time_s > 0.0 for r in queued if r.iterations)
    third = queued[2]
    assert third.wall_time_s < batch
    assert [e["iteration"] for e in third.evaluations] == \
        [e["iteration"] for e in alone.evaluations]
    assert [e["tracked"] for e in third.evaluations] == [e["tracked"] for e in alone.evaluations]
    np.testing.assert_allclose([e["mpjpe_g"] for e in third.evaluations],
                               [e["mpjpe_g"] for e in alone.evaluations], rtol=2e-3)
    assert third.iterations == alone.iterations and third.success == alone.success
    # Its warm-up iteration trained the critic only, as it does from the start of a call.
    if third.history:
        assert third.history[0]["adapt/policy_update"] == 0.0
        assert third.history[0]["adapt/value_update"] > 0.0
    with pytest.raises(ValueError, match="slots must be an int >= 1"):
        adapt_many(clips, policy=start, config=cfg, progress=False, slots=0)


def test_restore_command_writes_clip_bvh_and_summary(degraded_walk, motions_dir, tmp_path,
                                                     capsys):
    """The main job through the command line: a clip file and a policy export in, the restored
    npz + BVH and a summary out (what the README's first command does with the shipped files)."""
    import json

    from mjxrestore.cli import main
    from mjxrestore.rl.export import save_policy

    overrides = OVERRIDES + ["adapt.max_iters=0"]  # training is tested above (see two_clips)
    policy = save_policy(tmp_path / "policy.msgpack",
                         offset_controller(load_config(overrides=overrides)))
    clip_file = tmp_path / "walk.npz"
    degraded_walk.save(clip_file)
    out = tmp_path / "out"
    assert main(["restore", str(clip_file), "--policy", policy, "--out", str(out)] + overrides) == 0
    printed = capsys.readouterr()  # progress is logged on stderr, the results on stdout
    assert "correction skipped" in printed.err or "no masks" in printed.err.lower()
    assert "success" in printed.out
    files = sorted(p.name for p in out.iterdir())
    npz = [f for f in files if f.endswith(".npz")]
    bvh = [f for f in files if f.endswith(".bvh")]
    assert len(npz) == 1 and len(bvh) == 1, files
    back = load_clip(out / npz[0])
    assert back.num_frames == degraded_walk.num_frames and back.fps == degraded_walk.fps
    assert load_clip(out / bvh[0], fps=30).num_frames == degraded_walk.num_frames
    summary = json.loads((out / "summary.json").read_text())
    for key in ("success", "iterations", "physical_before", "physical_after"):
        assert key in summary
    assert set(summary["physical_before"]) == set(summary["physical_after"])
    assert summary["physical_before"] != summary["physical_after"]
    assert summary["corrected"] is False and summary["correction"] is None
    assert summary["elevated_spans_s"] == []  # the floor carries the walk throughout
    # The residual root force the result's rollout used (issue 36): the controller's new residual
    # outputs start at 0 N; and the metrics of the simulated frames alone.
    force = summary["residual_force_n"]
    assert 0.0 <= force["mean"] <= force["max"] < 1.0, force
    sim = summary["physical_simulated"]
    assert 2 <= sim["frames"] <= summary["frames"]
    assert set(sim) == set(summary["physical_after"]) | {"frames"}
    if sim["frames"] == summary["frames"]:
        assert sim["gp"] == summary["physical_after"]["gp"]
    # What the run was (issue 38): version, policy, the config beside it, every figure's unit.
    from mjxrestore import __version__

    assert summary["version"] == __version__ and summary["policy"] == policy
    assert summary["config"] == "config.yaml"
    assert load_config(out / "config.yaml").adapt.num_envs == 8
    units = summary["units"]
    assert units["physical.gp"] == "mm" and units["physical.fs"] == "mm/frame"
    figures = [k for k, v in summary.items() if isinstance(v, (int, float)) and
               not isinstance(v, bool)] + [f"physical.{k}" for k, v in
                                           summary["physical_before"].items()
                                           if isinstance(v, float)]
    assert set(figures) <= set(units), set(figures) - set(units)

    # With the video's keypoints (the camera from the clip's extras): MCM runs with the config's
    # `correct` section first (programs compiled above are reused: same settings and bucket).
    walk = load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30).slice(0, 24)
    _, info = degrade(walk, preset("mild"), jax.random.PRNGKey(0))
    kp = np.asarray(info["keypoints"]).copy()
    kp[8:14, :, :2] += np.array([25.0, -10.0], np.float32) * np.linspace(-1, 1, 17)[:, None]
    np.savez(tmp_path / "kp.npz", keypoints=kp)  # detections that disagree on frames 8-13
    out2 = tmp_path / "out2"
    args = ["restore", str(clip_file), "--keypoints", str(tmp_path / "kp.npz"), "--policy",
            policy, "--out", str(out2)] + overrides
    assert main(args + ["correct.method=interpolate", "correct.align_window=0"]) == 0
    assert "motion correction:" in capsys.readouterr().err
    summary = json.loads((out2 / "summary.json").read_text())
    corr = summary["correction"]
    assert summary["corrected"] is True and corr["method"] == "interpolate"
    assert corr["flagged_frames"] > 0 and corr["video_fit"]["frames"] == corr["flagged_frames"]
    assert set(summary["physical_corrected"]) == set(summary["physical_before"])


def test_restore_many_command_restores_a_folder_through_slots(degraded_walk, tmp_path, capsys):
    """A folder of clips (with a licence file beside them) and one more file, two slots: every
    clip is restored into its own folder (a repeated name made unique) with a summary, and a
    summary over all of them; a missing input fails before anything compiles."""
    import json

    from mjxrestore.cli import main
    from mjxrestore.rl.export import save_policy

    overrides = OVERRIDES + ["adapt.max_iters=1"]
    policy = save_policy(tmp_path / "policy.msgpack",
                         offset_controller(load_config(overrides=overrides)))
    (tmp_path / "data").mkdir()
    (tmp_path / "more").mkdir()
    degraded_walk.slice(0, 16).save(tmp_path / "data" / "walk_a.npz")
    degraded_walk.slice(4, 24).save(tmp_path / "data" / "walk_b.npz")
    (tmp_path / "data" / "LICENSE.txt").write_text("not a motion")
    degraded_walk.slice(2, 20).save(tmp_path / "more" / "walk_a.npz")
    out = tmp_path / "out"
    # Overrides may follow the inputs directly (all positional) or come after the options.
    args = ["restore-many", str(tmp_path / "data"), str(tmp_path / "more" / "walk_a.npz")]
    args += overrides[:-1] + ["--out", str(out), "--slots", "2", "--policy", policy]
    assert main(args + overrides[-1:]) == 0
    printed = capsys.readouterr()
    assert "LICENSE.txt" in printed.err and "restored 3 clips" in printed.out
    assert "3/3 clips done" in printed.err  # a line as each clip leaves its slot
    total = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in total["clips"]] == ["walk_a", "walk_b", "walk_a_2"]
    assert total["slots"] == 2
    for row, frames in zip(total["clips"], (16, 20, 18)):
        d = out / row["name"]
        assert sorted(p.name for p in d.iterdir()) == ["config.yaml", "restored.bvh",
                                                       "restored.npz", "summary.json"]
        back = load_clip(d / "restored.npz")
        assert back.num_frames == frames == row["frames"] and back.fps == degraded_walk.fps
        assert row["iterations"] in (0, 1) and row["corrected"] is False
        assert json.loads((d / "summary.json").read_text())["input"] == row["input"]
    assert total["success_rate"] == np.mean([r["success"] for r in total["clips"]])

    # Again with --skip-existing after two clips' results were lost (two: the two-slot program
    # compiled above serves): only those are adapted, the other's row is read back; then
    # nothing is left to do.
    import shutil

    shutil.rmtree(out / "walk_b")
    (out / "walk_a_2" / "summary.json").unlink()  # written last: the clip counts as not done
    again = ["restore-many", str(tmp_path / "data"), str(tmp_path / "more" / "walk_a.npz"),
             "--out", str(out), "--policy", policy, "--skip-existing"] + overrides
    assert main(again) == 0
    printed = capsys.readouterr()
    assert "1 restored before (skipped)" in printed.err and "restored 2 clips" in printed.out
    redo = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in redo["clips"]] == ["walk_a", "walk_b", "walk_a_2"]
    assert redo["clips"][0] == total["clips"][0] and redo["adapted_now"] == 2
    assert (out / "walk_b" / "restored.npz").is_file()
    assert main(again) == 0
    assert "nothing to do" in capsys.readouterr().out

    assert main(["restore-many", str(tmp_path / "nope"), "--out", str(tmp_path / "o2")]) == 2
    assert "nope" in capsys.readouterr().err and not (tmp_path / "o2").exists()


def test_restore_many_resume_rejects_a_broken_earlier_summary(degraded_walk, tmp_path):
    """--skip-existing reads the earlier clips' summaries before anything compiles: a broken one
    is an error naming it, and resuming needs the output folder."""
    from mjxrestore.pipeline import restore_many

    degraded_walk.save(tmp_path / "walk_a.npz")
    (tmp_path / "out" / "walk_a").mkdir(parents=True)
    (tmp_path / "out" / "walk_a" / "summary.json").write_text("{broken")
    with pytest.raises(ValueError, match="walk_a/summary.json: cannot read"):
        restore_many([tmp_path / "walk_a.npz"], out_dir=tmp_path / "out", skip_existing=True,
                     progress=False)
    with pytest.raises(ValueError, match="skip_existing needs out_dir"):
        restore_many([tmp_path / "walk_a.npz"], skip_existing=True, progress=False)


def test_a_long_clip_is_adapted_as_windows_and_stitched(degraded_walk, tmp_path):
    """adapt.window_s: the 24-frame walk as three windows of 12 frames sharing at least 4 (0.4 s
    and 0.134 s at 30 fps; the queue test's settings, so its programs serve), two at a time.
    The result has the input's length and fps, takes each window's frames where only that window
    covers them, blends them where two do, succeeds only if every window did, re-imports, and
    has no single policy to save; a clip no longer than a window is not split."""
    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=3", "adapt.eval_every=1",
                                             "adapt.critic_warmup=1", "adapt.window_s=0.4",
                                             "adapt.window_overlap_s=0.134"])
    start = offset_controller(cfg)
    res, short = adapt_many([degraded_walk, degraded_walk.slice(0, 12)], policy=start,
                            config=cfg, progress=False, slots=2)
    assert len(res.windows) == 3 and short.windows is None
    assert res.clip.num_frames == degraded_walk.num_frames and res.clip.fps == degraded_walk.fps
    assert res.clip.meta["windows"] == 3
    assert [w.clip.num_frames for w in res.windows] == [12, 12, 12]
    root = np.asarray(res.clip.root_pos)
    w0, w1, w2 = (np.asarray(w.clip.root_pos) for w in res.windows)
    np.testing.assert_allclose(root[:8], w0[:8], atol=1e-5)    # frames of window 0 alone
    np.testing.assert_allclose(root[20:], w2[8:], atol=1e-5)   # of window 2 alone
    t = np.arange(1, 5)[:, None] / 5.0
    np.testing.assert_allclose(root[8:12], (1 - t) * w0[8:] + t * w1[:4], atol=1e-5)
    # The simulated motion cuts (does not blend) after a window that was not tracked to its end.
    sim = np.asarray(res.simulated.root_pos)
    heads = [np.asarray(w.simulated.root_pos) for w in res.windows]
    for k, (s, done) in enumerate([(8, 12), (12, 20)], start=1):
        if not res.windows[k - 1].success:
            np.testing.assert_allclose(sim[s:done], heads[k][:done - s], atol=1e-5)
    # Every window started from the reference state at its own first frame.
    np.testing.assert_allclose(w1[0], np.asarray(degraded_walk.root_pos)[8], atol=0.05)
    assert res.success == all(w.success for w in res.windows)
    assert res.iterations == max(w.iterations for w in res.windows)
    assert 0.0 < res.tracked_fraction <= 1.0
    # The clip's time spans its windows' slot times (they overlap in one call): from the first
    # window's entry to the last one's exit, never over the call's own.
    spans = [w.slot_span_s for w in res.windows]
    assert all(0.0 <= s <= e for s, e in spans)
    assert res.slot_span_s == (min(s for s, _ in spans), max(e for _, e in spans))
    assert max(w.wall_time_s for w in res.windows) <= res.wall_time_s
    assert res.wall_time_s <= res.batch_wall_time_s + 1e-6
    assert res.wall_time_s <= res.slot_span_s[1] - res.slot_span_s[0] + 1e-9
    with pytest.raises(ValueError, match="one policy per window"):
        res.save_policy(tmp_path / "p.msgpack")
    from mjxrestore.rl.export import load_policy_export

    saved = res.windows[1].save_policy(tmp_path / "p.window1.msgpack")  # what `adapt` CLI does
    assert load_policy_export(saved).header.iteration == res.windows[1].iterations
    assert res.policy is None
    res.clip.save(tmp_path / "walk_restored.npz")
    back = load_clip(tmp_path / "walk_restored.npz")
    assert back.num_frames == 24 and back.fps == degraded_walk.fps
    with pytest.raises(ValueError, match="window_overlap_s"):
        load_config(overrides=["adapt.window_s=1.0", "adapt.window_overlap_s=1.0"])


def test_length_groups_pad_each_clip_less_than_twice():
    from mjxrestore.adaptation import length_groups

    assert length_groups([25, 39, 64, 65, 128, 129, 688, 150], 64) == \
        [[0, 1, 2], [3, 4], [5, 7], [6]]
    assert length_groups([], 64) == []
    lengths = np.random.default_rng(0).integers(10, 2000, 200)
    for g in length_groups(lengths, 32):
        longest = -(-max(lengths[g]) // 32) * 32  # the call's padded length
        assert all(longest < 2 * max(n, 32) for n in lengths[g])


def summary_name(total: dict, frames: int) -> str:
    """The folder name of the clip of `frames` frames in a restore-many summary."""
    return next(r["name"] for r in total["clips"] if r["frames"] == frames)


def test_restore_many_runs_one_adapt_many_call_per_length_class(degraded_walk, motions_dir,
                                                                tmp_path, monkeypatch):
    """The orchestration alone (adapt_many replaced by a recorder that returns the inputs as
    their restored clips): clips of 16, 20, 24 and 39 frames at bucket 16 go to three calls,
    shortest class first, each written under its own name; the summary keeps input order and
    records the calls. Every clip is checked before the first call: one too short to adapt
    among them stops the run with nothing adapted or written."""
    import json

    import mjxrestore.adaptation as A
    from mjxrestore.adaptation.result import AdaptResult
    from mjxrestore.pipeline import restore_many

    calls = []

    programs = []

    def recorder(clips, policy=None, config=None, progress=True, where="", slots=None,
                 on_result=None, pad_to=0, min_slots=0):
        calls.append([c.num_frames for c in clips])
        programs.append((pad_to, min_slots))
        out = [AdaptResult(clip=c, success=True, iterations=0, wall_time_s=0.5,
                           compile_time_s=2.0, tracked_fraction=1.0, history=[],
                           evaluations=[], policy=None, simulated=c,
                           best_iteration=0, batch_wall_time_s=1.5) for c in clips]
        for j, r in enumerate(out):
            on_result(j, r)
        return out

    monkeypatch.setattr(A, "adapt_many", recorder)
    walk = load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30)
    clips = [degraded_walk.slice(4, 24), walk, degraded_walk.slice(0, 16), degraded_walk]
    cfg = load_config(overrides=["adapt.bucket=16"])
    got = restore_many(clips, config=cfg, out_dir=tmp_path / "out", slots=2, progress=False)
    assert calls == [[16], [20, 24], [39]]
    assert [r.clip.num_frames for r in got] == [20, 39, 16, 24]  # input order
    total = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [r["frames"] for r in total["clips"]] == [20, 39, 16, 24]
    assert [g["padded_to"] for g in total["groups"]] == [16, 32, 48]
    assert [g["slots"] for g in total["groups"]] == [1, 2, 1]
    assert programs == [(16, 1), (32, 2), (48, 1)]  # each call's program: padding, slots
    assert total["adapt_wall_time_s"] == 3 * 1.5 and total["compile_time_s"] == 3 * 2.0
    one = restore_many(clips, config=cfg, slots=2, progress=False, group_lengths=False)
    assert calls[3:] == [[20, 39, 16, 24]] and len(one) == 4
    # Going on (skip_existing) with the 20- and 39-frame clips' results lost: the 20-frame clip
    # is adapted alone, yet in its class's program (two slots, padded to 32), which the
    # compilation cache holds from the first run.
    calls.clear()
    programs.clear()
    restore_many(clips, config=cfg, out_dir=tmp_path / "out", slots=2, progress=False,
                 skip_existing=True)
    assert calls == [] and programs == []  # all four were done
    import shutil

    shutil.rmtree(tmp_path / "out" / summary_name(total, 39))
    (tmp_path / "out" / summary_name(total, 20) / "summary.json").unlink()
    restore_many(clips, config=cfg, out_dir=tmp_path / "out", slots=2, progress=False,
                 skip_existing=True)
    assert calls == [[20], [39]] and programs == [(32, 2), (48, 1)]

    calls.clear()
    with pytest.raises(ClipError, match="clip too short: 2 frames"):
        restore_many([degraded_walk.slice(0, 16), walk, degraded_walk.slice(0, 2)], config=cfg,
                     out_dir=tmp_path / "out2", progress=False)
    assert calls == [] and not (tmp_path / "out2").exists()


def test_restore_command_reports_a_missing_input(tmp_path, capsys):
    from mjxrestore.cli import main

    assert main(["restore", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.npz" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_failed_rollout_falls_back_to_the_input_after_the_failure(degraded_walk):
    """Frames after a tracking failure come from the input (cross-faded), never the fall."""
    from mjxrestore.adaptation.result import restored_clip
    from mjxrestore.motion.kinematics import to_qpos

    clip = degraded_walk
    qpos = np.asarray(to_qpos(clip.root_pos, clip.local_rot))
    fallen = qpos.copy()
    fallen[:, 2] -= np.linspace(0.0, 1.0, len(qpos))  # the simulation sinks away
    out = restored_clip(fallen, clip.num_frames, clip, False, clip.fps, tracked_frames=15, blend=4)
    assert out.meta["tracked_frames"] == 15 and out.num_frames == clip.num_frames
    root = np.asarray(out.root_pos)
    np.testing.assert_allclose(root[15:], np.asarray(clip.root_pos)[15:], atol=1e-5)
    np.testing.assert_allclose(root[:11], fallen[:11, :3], atol=1e-5)
    # Cross-fade: the height moves monotonically from the simulation to the input.
    gap = np.asarray(clip.root_pos)[10:16, 2] - root[10:16, 2]
    assert np.all(np.diff(gap) < 0) and gap[-1] < 1e-5
    ok = restored_clip(fallen, clip.num_frames, clip, True, clip.fps, tracked_frames=15)
    np.testing.assert_allclose(np.asarray(ok.root_pos), fallen[:, :3], atol=1e-5)
    assert ok.meta["tracked_frames"] == clip.num_frames


def test_zero_iterations_evaluates_the_starting_controller(degraded_walk):
    """adapt.max_iters=0 (the ablation's rows without TTA): no training step is compiled or run,
    the starting controller is returned unchanged with its evaluation, and the body simulated is
    the policy's (its header says contact_mode=feet; the config asks for floor). A 60-fps input
    is adapted at the 30-Hz control rate and comes back at 60 fps, with its length."""
    from mjxrestore.adaptation.settings import adaptation_humanoid
    from mjxrestore.motion.processing import resample

    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=0"])
    start = offset_controller(cfg)
    floor = load_config(overrides=OVERRIDES + ["adapt.max_iters=0", "humanoid.contact_mode=floor"])
    assert adaptation_humanoid(floor, floor.adapt, start.header).contact_mode == "feet"
    own = load_config(overrides=OVERRIDES + ["adapt.contact_mode=full"])  # the contacts asked for
    body = adaptation_humanoid(own, own.adapt, start.header)
    assert body.contact_mode == "full" and body.kp == start.header.config["humanoid"]["kp"]
    with pytest.raises(Exception, match="adapt.contact_mode"):
        load_config(overrides=["adapt.contact_mode=self"])
    fast = resample(degraded_walk, 60.0)
    res = adapt(fast, policy=start, config=floor, progress=False)
    assert res.iterations == 0 and len(res.evaluations) == 1 and res.history == []
    np.testing.assert_array_equal(
        res.policy.params.policy["params"]["mean"]["out"]["bias"][:69],
        start.params.policy["params"]["mean"]["out"]["bias"])
    assert not res.success
    for out in (res.clip, res.simulated):
        assert out.fps == 60.0 and out.num_frames == fast.num_frames
    np.testing.assert_allclose(np.asarray(res.clip.root_pos[0]), np.asarray(fast.root_pos[0]),
                               atol=1e-3)
    assert res.clip.meta["tracked_frames"] < degraded_walk.num_frames


def test_smooth_s_makes_adaptation_track_the_smoothed_reference(degraded_walk):
    """adapt.smooth_s: the controller tracks `processing.smoothed` of the clip, so the frames
    after a failure (the reference's own) are the smoothed ones, and the clip's meta says so."""
    from mjxrestore.motion.processing import smoothed

    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=0", "adapt.ground=false",
                                             "adapt.smooth_s=0.05"])
    res = adapt(degraded_walk, policy=offset_controller(cfg), config=cfg, progress=False)
    want = smoothed(degraded_walk, 0.05)
    t = res.clip.meta["tracked_frames"]
    assert not res.success and t <= degraded_walk.num_frames - 3
    np.testing.assert_allclose(np.asarray(res.clip.root_pos)[t:], np.asarray(want.root_pos)[t:],
                               atol=1e-5)
    moved = np.abs(np.asarray(want.root_pos) - np.asarray(degraded_walk.root_pos))[t:-1]
    assert moved.max() > 1e-3  # the smoothing did change those frames
    assert res.clip.meta["smoothed_sigma_s"] == pytest.approx(0.05)
    for bad in ("-0.01", "1.5"):
        with pytest.raises(Exception, match="adapt.smooth_s"):
            load_config(overrides=[f"adapt.smooth_s={bad}"])


def test_critic_warmup_skips_evaluating_the_unchanged_controller(degraded_walk):
    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=3", "adapt.eval_every=1",
                                             "adapt.critic_warmup=2"])
    res = adapt_many(two_clips(degraded_walk), policy=offset_controller(cfg), config=cfg,
                     progress=False)[0]
    assert [e["iteration"] for e in res.evaluations] == [0, 3]
    assert res.iterations == 3 and len(res.history) == 3
    # The warm-up iterations moved the value function only; the third trained the policy too.
    updates = [(h["adapt/policy_update"], h["adapt/value_update"]) for h in res.history]
    assert updates[0][0] == updates[1][0] == 0.0, updates
    assert updates[0][1] > 0.0 and updates[1][1] > 0.0 and updates[2][0] > 0.0, updates
    assert res.best_iteration in (0, 3)
    with pytest.raises(ValueError, match="adapt.critic_warmup"):
        load_config(overrides=["adapt.critic_warmup=-1"])


def test_pretrained_policy_gains_residual_outputs_that_start_at_zero():
    """A policy pre-trained without residual forces, fitted to the adaptation network (6 more
    outputs): its joint actions are unchanged and its residual forces are exactly zero for any
    observation, so adaptation starts from the pretrained controller itself."""
    from mjxrestore.adaptation.settings import expand_to
    from mjxrestore.env.observation import obs_size
    from mjxrestore.rl.networks import ppo_networks_from_config

    cfg = load_config(overrides=OVERRIDES)
    _, ppo, _ = adaptation_settings(cfg, cfg.adapt, None)
    small = ppo_networks_from_config(ppo, obs_size(1), 69)
    big = ppo_networks_from_config(ppo, obs_size(1), 75)
    pre = jax.tree_util.tree_map(np.asarray, small.init(jax.random.PRNGKey(1)).policy)
    out = pre["params"]["mean"]["out"]
    out["bias"] = out["bias"] + 0.3  # a trained-looking, nonzero output layer
    target = jax.tree_util.tree_map(np.asarray, big.init(jax.random.PRNGKey(2)).policy)
    fitted = expand_to(pre, target)
    obs = np.random.default_rng(0).normal(size=(5, obs_size(1))).astype(np.float32) * 3.0
    mean_pre, _ = small.policy.apply(pre, obs)
    mean_fit, log_std = big.policy.apply(fitted, obs)
    np.testing.assert_allclose(np.asarray(mean_fit[:, :69]), np.asarray(mean_pre), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(mean_fit[:, 69:]), 0.0)
    np.testing.assert_allclose(np.asarray(log_std[:, 69:]), ppo.log_std_init)
    # The other way round (residual outputs, adapted with them off): the first actions are kept.
    back = expand_to(fitted, pre)
    np.testing.assert_allclose(np.asarray(small.policy.apply(back, obs)[0]), np.asarray(mean_pre),
                               atol=1e-6)


def test_default_adaptation_bounds_every_update():
    """By default adaptation runs PPO with the trust region (every update within a KL of
    adapt.kl_stop of the rollout policy) and the KL-adaptive step; switching them off is one
    override each. (What the bound does to an update: test_trust_region.py.)"""
    cfg = load_config()
    _, ppo, _ = adaptation_settings(cfg, cfg.adapt, None)
    assert ppo.kl_stop == cfg.adapt.kl_stop == 0.05 and ppo.lr_schedule == "kl_adaptive"
    assert cfg.ppo.kl_stop == 0.0  # pre-training's PPO is unchanged
    off = load_config(overrides=["adapt.kl_stop=0", "adapt.lr_schedule=fixed"])
    _, ppo, _ = adaptation_settings(off, off.adapt, None)
    assert ppo.kl_stop == 0.0 and ppo.lr_schedule == "fixed"
    with pytest.raises(ValueError, match="adapt.kl_stop"):
        load_config(overrides=["adapt.kl_stop=-1"])


def test_a_residual_force_that_holds_the_body_up_is_reported(degraded_walk):
    """A controller whose residual output pushes the pelvis up with 1000 N (more than the body's
    weight, ~620 N) lifts the simulated body off the floor: the result reports that force, and
    the simulated frames float (issue 36: help from outside must not pass as physical motion).
    The policy has the adaptation network's shapes, so the evaluation program is the one the
    restore test compiled."""
    cfg = load_config(overrides=OVERRIDES + ["adapt.max_iters=0"])
    start = offset_controller(cfg)
    out = start.params.policy["params"]["mean"]["out"]
    kernel = np.zeros(out["kernel"].shape[:-1] + (75,), np.float32)
    kernel[:, :69] = out["kernel"]
    bias = np.zeros(75, np.float32)
    bias[:69] = out["bias"] - 1.0  # PD targets back on the reference (offset_controller adds 1)
    bias[69 + 2] = 1.0  # root force z: +1 x 1000 N, upwards in the heading frame
    out["kernel"], out["bias"] = kernel, bias
    policy = start.params.policy["params"]
    for k, v in policy.items():
        if k == "log_std":
            policy[k] = np.concatenate([v, np.full(6, v[0], v.dtype)])
    start = dataclasses.replace(start, header=dataclasses.replace(start.header, action_size=75))
    res = adapt(degraded_walk, policy=start, config=cfg, progress=False)
    mean, peak = res.residual_force_n
    assert mean == pytest.approx(1000.0, rel=1e-3) and peak == pytest.approx(1000.0, rel=1e-3)
    from mjxrestore.metrics.physical import clip_physical_metrics

    frames = int(res.clip.meta["tracked_frames"])
    lifted = clip_physical_metrics(res.simulated.slice(0, max(frames, 8)))
    assert lifted["float_rate"] > 0.3 and lifted["float"] > 30.0, lifted
