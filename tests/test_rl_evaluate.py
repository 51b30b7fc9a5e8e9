"""Evaluating a policy export (`mjxrestore eval-policy`): the humanoid and control rate the policy
was trained with, and the command's table, JSON and errors on a controller that cannot track."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.adaptation.settings import DEFAULT_POLICY
from mjxrestore.cli import main
from mjxrestore.config import load_config, to_dict
from mjxrestore.env.observation import obs_size
from mjxrestore.rl import normalization as N
from mjxrestore.metrics.imitation import imitation_metrics
from mjxrestore.motion.library import build_library
from mjxrestore.rl.evaluate import export_eval_setup, tracking_metrics
from mjxrestore.rl.export import (PolicyExport, PolicyHeader, PolicyParams, load_policy_export,
                                  save_policy, trained_humanoid)
from mjxrestore.rl.networks import ppo_networks_from_config

TINY = ["ppo.policy_sizes=[32,32]", "ppo.value_sizes=[32,32]"]


def offset_export(path, *overrides, offset=1.0):
    """A policy export of the config `overrides` (its header) whose PD-target offsets are all
    `offset` x action_scale rad (0.5 rad at 1.0): it cannot track a clip."""
    cfg = load_config(overrides=TINY + list(overrides))
    nets = ppo_networks_from_config(cfg.ppo, obs_size(cfg.env.future_frames), 69)
    params = nets.init(jax.random.PRNGKey(3))
    policy = jax.tree_util.tree_map(np.asarray, params.policy)
    out = policy["params"]["mean"]["out"]
    out["kernel"] = np.zeros_like(out["kernel"])
    out["bias"] = np.full_like(out["bias"], offset)
    stats = jax.tree_util.tree_map(np.asarray, N.init((obs_size(cfg.env.future_frames),)))
    header = PolicyHeader(0, obs_size(cfg.env.future_frames), 69, to_dict(cfg))
    value = jax.tree_util.tree_map(np.asarray, params.value)
    return save_policy(path, PolicyExport(PolicyParams(policy, value, stats), header))


def test_tracking_metrics_are_those_of_the_old_padded_reference():
    """The flat library's padded view (`clip_frames`) gives `tracking_metrics` the reference the
    padded library was (bit for bit: test_library), so the same figures (to float32 rounding of
    two compiled programs) for a rollout that loses clip 0 midway and runs past clip 0's end
    (frames there masked out)."""
    from test_library import old_padded, rows_of, smooth_clip

    lib = build_library([smooth_clip(40, 0), smooth_clip(70, 1)], bucket=32)
    steps = lib.max_length - 1
    old = old_padded([rows_of(lib, 0), rows_of(lib, 1)], lib.max_length)["joint_pos"]  # [2, 96, ..]
    noise = np.random.default_rng(0).normal(0.0, 0.02, old.shape).astype(np.float32)
    sim = old + noise
    sim[0, 25:] += np.float32(0.8)  # clip 0 lost at frame 25
    out = {"joint_pos": jnp.asarray(np.swapaxes(sim, 0, 1))}  # [steps + 1, B, 24, 3]
    m, mask = jax.jit(tracking_metrics, static_argnums=(2,))(out, lib, steps)
    want_mask = (np.arange(steps + 1)[None] < np.array([40, 70])[:, None]).astype(np.float32)
    want = jax.vmap(imitation_metrics)(jnp.asarray(sim), jnp.asarray(old),
                                       jnp.asarray(want_mask))
    np.testing.assert_array_equal(mask, want_mask)
    for k in want:
        np.testing.assert_allclose(m[k], want[k], rtol=1e-6, err_msg=k)
    assert m["success"].tolist() == [0.0, 1.0] and int(m["fail_frame"][0]) == 25


def test_setup_simulates_the_humanoid_and_rate_the_policy_was_trained_with(tmp_path, motions_dir):
    """A policy trained with body-floor contacts at 60 Hz is evaluated on that humanoid at that
    rate, whatever the config says (feet contacts, 30 Hz), unless the config's humanoid is asked
    for; more geoms collide with the floor in the trained one (their conaffinity has the floor
    bit)."""
    path = offset_export(tmp_path / "p.msgpack", "humanoid.contact_mode=floor", "env.control_hz=60")
    walk = [str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")]
    cfg = load_config(overrides=["humanoid.contact_mode=feet", "env.control_hz=30"])
    trained = export_eval_setup(path, walk, cfg)
    mine = export_eval_setup(path, walk, cfg, humanoid_from_policy=False)
    assert trained.humanoid.contact_mode == "floor" and mine.humanoid.contact_mode == "feet"
    assert trained.env_params.lib.fps == 60.0 and mine.env_params.lib.fps == 60.0
    colliding = [int(np.count_nonzero(np.asarray(s.env_params.model.geom_conaffinity)))
                 for s in (trained, mine)]
    assert colliding[0] > colliding[1] == 4, colliding  # feet: the four foot/toe boxes
    assert trained.names == ["humanoid3d_walk"]


def test_a_header_older_than_the_contact_options_keeps_the_contacts_it_was_trained_with():
    """The shipped controller's header predates humanoid.solref/solimp/cone/impratio: it trained
    on MuJoCo's defaults, so a config with other contact settings must not change its physics,
    while a header that records them gets its own."""
    base = load_config(overrides=["humanoid.solref=[0.01,1.5]", "humanoid.impratio=5",
                                  "humanoid.cone=elliptic"]).humanoid
    old = load_policy_export(DEFAULT_POLICY).header
    assert "solref" not in old.config["humanoid"]
    h = trained_humanoid(old, base)
    assert (list(h.solref), list(h.solimp), h.cone, h.impratio) == (
        [0.02, 1.0], [0.9, 0.95, 0.001], "pyramidal", 1.0)
    assert h.kp == old.config["humanoid"]["kp"]
    new = dataclasses.replace(old, config={**old.config, "humanoid": {
        **old.config["humanoid"], "solref": [0.015, 1.0], "impratio": 3.0}})
    h = trained_humanoid(new, base)
    assert (list(h.solref), h.impratio, h.cone) == ([0.015, 1.0], 3.0, "pyramidal")


def test_adaptation_can_simulate_the_trained_body_on_the_configs_solver():
    """A controller trained at 1/120 s on soft contacts restores on its whole training physics
    by default; `adapt.solver_from_policy=false` simulates its body (gains, contact mode) with
    the config's step and contact softness; eval-policy's humanoid stays the training's."""
    from mjxrestore.adaptation.settings import adaptation_humanoid

    old = load_policy_export(DEFAULT_POLICY).header
    trained = old.config["humanoid"]
    over = ["humanoid.contact_mode=feet", "humanoid.kp.legs=123"]
    cfg = load_config(overrides=over)
    h = adaptation_humanoid(cfg, cfg.adapt, old)
    assert (h.contact_mode, h.kp["legs"]) == (trained["contact_mode"], trained["kp"]["legs"])
    assert (h.timestep, list(h.solref)) == (trained["timestep"], [0.02, 1.0])
    cfg2 = load_config(overrides=over + ["adapt.solver_from_policy=false"])
    h2 = adaptation_humanoid(cfg2, cfg2.adapt, old)
    assert (h2.contact_mode, h2.kp["legs"]) == (trained["contact_mode"], trained["kp"]["legs"])
    assert (h2.timestep, list(h2.solref)) == (cfg.humanoid.timestep, list(cfg.humanoid.solref))
    assert trained["timestep"] != h2.timestep
    h3 = trained_humanoid(old, cfg2.humanoid)
    assert (h3.timestep, list(h3.solref)) == (trained["timestep"], [0.02, 1.0])


def test_eval_policy_command(tmp_path, motions_dir, capsys):
    """The table and JSON of a controller whose targets are 0.5 rad off on the real walk: it
    loses the clip (no success, a failure frame inside the clip, metres of error); a humanoid
    override without --config-humanoid is refused before anything is built."""
    path = offset_export(tmp_path / "p.msgpack", "humanoid.contact_mode=floor")
    walk = str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    for argv in (["humanoid.contact_mode=full", "--clips", walk],
                 ["--clips", walk, "humanoid.contact_mode=full"]):  # after --clips too
        assert main(["eval-policy", path, *argv]) == 2
        err = capsys.readouterr().err
        assert "humanoid.contact_mode=full" in err and "--config-humanoid" in err
    out_json = tmp_path / "eval.json"
    assert main(["eval-policy", path, "--clips", walk, "--json", str(out_json)]) == 0
    text = capsys.readouterr().out
    assert "contact_mode floor" in text and "humanoid3d_walk" in text
    res = json.loads(out_json.read_text())
    assert res["names"] == ["humanoid3d_walk"] and res["contact_mode"] == "floor"
    assert res["success"] == [0.0] and res["success_rate"] == 0.0
    assert 0 < res["fail_frame"][0] < 39
    assert np.isfinite(res["mpjpe_g"][0]) and res["mpjpe_g"][0] > 200.0
    assert "rollout" not in res
