"""The policy export as one typed value: its files round-trip (the shipped one byte for byte, so
every export written before still loads), and `make_policy` acts as the networks do by hand,
normalising only when the header says the policy was trained so."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from mjxrestore.adaptation.settings import DEFAULT_POLICY, resolve_policy
from mjxrestore.config import load_config, to_dict
from mjxrestore.rl import normalization as N
from mjxrestore.rl.export import (Inference, PolicyExport, PolicyHeader, PolicyParams,
                                  load_policy_export, make_policy, save_policy)

OBS, ACT = 10, 3


def tiny_export(normalize_obs=True, obs_clip=2.0, seed=0) -> PolicyExport:
    """An export of an 8x8 silu policy on 10 observations whose normaliser is far from the
    identity (mean 3, std about 0.5 to 2), so that applying it or not changes the actions."""
    cfg = load_config(overrides=["ppo.policy_sizes=[8,8]", "ppo.value_sizes=[8]",
                                 "ppo.activation=silu", f"ppo.normalize_obs={normalize_obs}",
                                 f"ppo.obs_clip={obs_clip}"])
    header = PolicyHeader(7, OBS, ACT, to_dict(cfg), {"seed": 3})
    params = header.networks().init(jax.random.PRNGKey(seed))
    rng = np.random.default_rng(seed)
    count = np.float32(50.0)
    stats = N.RunningStats(count=count, mean=np.full(OBS, 3.0, np.float32),
                           m2=(rng.uniform(0.25, 4.0, OBS) * count).astype(np.float32))
    host = jax.tree_util.tree_map(np.asarray, PolicyParams(params.policy, params.value, stats))
    return PolicyExport(host, header)


def mlp_by_hand(policy, x) -> np.ndarray:
    """The policy mean with NumPy: silu hidden layers, then the linear output."""
    p = policy["params"]["mean"]
    for k in range(len(p) - 1):
        x = x @ p[f"hidden_{k}"]["kernel"] + p[f"hidden_{k}"]["bias"]
        x = x / (1.0 + np.exp(-x))
    return x @ p["out"]["kernel"] + p["out"]["bias"]


def observations() -> np.ndarray:
    return np.random.default_rng(1).normal(3.0, 4.0, (6, OBS)).astype(np.float32)


def test_save_and_load_keep_every_array_and_header_field(tmp_path):
    export = tiny_export()
    path = save_policy(tmp_path / "sub" / "p.msgpack", export)
    back = load_policy_export(path)
    assert isinstance(back, PolicyExport)
    as_json = json.loads(json.dumps(export.header.to_json()))  # tuples come back as lists
    assert back.header == PolicyHeader.from_json(as_json) and back.header.to_json() == as_json
    assert back.header.extra == {"seed": 3} and back.header.iteration == 7
    assert isinstance(back.params.obs_stats, N.RunningStats)
    got = jax.tree_util.tree_leaves_with_path(back.params)
    want = jax.tree_util.tree_leaves(export.params)
    assert len(got) == len(want) == 5 + 6 + 3  # policy (3 layers + log_std), value (2), stats
    for (where, a), b in zip(got, want):
        assert a.dtype == b.dtype, jax.tree_util.keystr(where)
        np.testing.assert_array_equal(a, b, err_msg=jax.tree_util.keystr(where))
    written = json.loads((tmp_path / "sub" / "p.msgpack.json").read_text())
    assert written == as_json
    assert {k: written[k] for k in ("format", "version", "seed")} == {
        "format": "mjxrestore.policy", "version": 1, "seed": 3}


def test_the_shipped_export_loads_and_writes_back_unchanged(tmp_path):
    """The default controller's files come back byte for byte: the JSON header and the msgpack
    payload keep their layout."""
    export = load_policy_export(DEFAULT_POLICY)
    on_disk = json.loads(DEFAULT_POLICY.with_name(DEFAULT_POLICY.name + ".json").read_text())
    assert export.header.to_json() == on_disk
    assert export.header.network_settings()["policy_sizes"] == on_disk["config"]["ppo"][
        "policy_sizes"]
    assert export.params.obs_stats.mean.shape == (on_disk["observation_size"],)
    path = save_policy(tmp_path / "default.msgpack", export)
    assert (tmp_path / "default.msgpack").read_bytes() == DEFAULT_POLICY.read_bytes()
    assert (tmp_path / "default.msgpack.json").read_text() == \
        DEFAULT_POLICY.with_name(DEFAULT_POLICY.name + ".json").read_text()
    assert resolve_policy(path).header == export.header
    assert resolve_policy(export) is export


def test_make_policy_normalises_and_clips_as_training_did():
    """The action is the policy mean at (obs - mean) / sqrt(var + 1e-5) clipped to +-obs_clip:
    computed by hand, and different from the action at the raw observations."""
    export = tiny_export(normalize_obs=True, obs_clip=2.0)
    obs = observations()
    s = export.params.obs_stats
    x = (obs - s.mean) / np.sqrt(s.m2 / s.count + 1e-5)
    assert np.abs(x).max() > 2.0  # the clip matters for these observations
    want = mlp_by_hand(export.params.policy, np.clip(x, -2.0, 2.0))
    act = jax.jit(make_policy(export))
    got = np.asarray(act(obs))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert np.abs(got - mlp_by_hand(export.params.policy, obs)).max() > 1e-2
    unclipped = mlp_by_hand(export.params.policy, x)
    assert np.abs(got - unclipped).max() > 1e-4


def test_an_export_trained_without_normalisation_ignores_its_stats():
    export = tiny_export(normalize_obs=False)
    obs = observations()
    got = np.asarray(jax.jit(make_policy(export))(obs))
    np.testing.assert_allclose(got, mlp_by_hand(export.params.policy, obs), rtol=1e-5,
                               atol=1e-6)
    normalised = np.asarray(make_policy(tiny_export(normalize_obs=True, obs_clip=100.0))(obs))
    assert np.abs(got - normalised).max() > 1e-2  # the stats would have changed the actions
    assert Inference.of_header(export.header).obs_clip is None


def test_a_stochastic_policy_samples_around_the_mean():
    export = tiny_export()
    obs = observations()
    mean = np.asarray(make_policy(export)(obs))
    sample = make_policy(export, deterministic=False)
    key = jax.random.PRNGKey(4)
    log_std = export.params.policy["params"]["log_std"]
    eps = np.asarray(jax.random.normal(key, mean.shape))
    np.testing.assert_allclose(np.asarray(sample(obs, key)), mean + np.exp(log_std) * eps,
                               rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="rng"):
        sample(obs)


def test_a_file_that_is_not_a_policy_export_is_refused(tmp_path):
    export = tiny_export()
    path = save_policy(tmp_path / "p.msgpack", export)
    bad = dict(export.header.to_json(), format="something.else")
    (tmp_path / "p.msgpack.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="not an mjxrestore policy header"):
        load_policy_export(path)
    with pytest.raises(FileNotFoundError, match="policy export not found"):
        load_policy_export(tmp_path / "missing.msgpack")
    with pytest.raises(TypeError, match="PolicyExport"):
        resolve_policy((export.params, export.header))
    assert dataclasses.replace(export.header, extra={}).to_json().keys() == {
        "format", "version", "iteration", "observation_size", "action_size", "config"}
