"""Networks: Gaussian log-prob / entropy against closed forms, sampling statistics, fixed vs learned
log-std, jit without recompiles, finite outputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mjxrestore.rl.config import PPOConfig
from mjxrestore.rl.networks import (entropy, log_prob, make_discriminator, make_ppo_networks,
                                    ppo_networks_from_config, sample_action)


def test_log_prob_and_entropy_closed_form():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(5, 4)).astype(np.float32)
    log_std = rng.normal(scale=0.5, size=(5, 4)).astype(np.float32)
    x = rng.normal(size=(5, 4)).astype(np.float32)
    want = stats.norm.logpdf(x, mean, np.exp(log_std)).sum(-1)
    np.testing.assert_allclose(log_prob(x, mean, log_std), want, rtol=1e-5)
    np.testing.assert_allclose(entropy(log_std), stats.norm.entropy(0, np.exp(log_std)).sum(-1),
                               rtol=1e-5)
    # Standard normal in 1 D at its mean: -log(2 pi)/2; entropy (1 + log 2 pi)/2 = 1.4189385.
    np.testing.assert_allclose(log_prob(jnp.zeros((1,)), jnp.zeros((1,)), jnp.zeros((1,))),
                               -0.9189385, rtol=1e-6)
    np.testing.assert_allclose(entropy(jnp.zeros((1,))), 1.4189385, rtol=1e-6)


def test_sample_statistics():
    mean = jnp.array([1.0, -2.0, 0.0])
    log_std = jnp.log(jnp.array([0.1, 1.0, 2.0]))
    a = sample_action(jax.random.PRNGKey(0), jnp.broadcast_to(mean, (20000, 3)),
                      jnp.broadcast_to(log_std, (20000, 3)))
    np.testing.assert_allclose(a.mean(0), mean, atol=0.05)
    np.testing.assert_allclose(a.std(0), [0.1, 1.0, 2.0], rtol=0.03)
    # The average log-prob of own samples estimates minus the entropy.
    np.testing.assert_allclose(-log_prob(a, mean, log_std).mean(), entropy(log_std), rtol=0.02)


@pytest.mark.parametrize("learn", [False, True])
def test_policy_log_std_fixed_or_learned(learn):
    nets = make_ppo_networks(7, 3, (16, 16), (16,), "silu", log_std_init=-1.0, learn_log_std=learn)
    params = nets.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (4, 7))
    mean, log_std = jax.jit(nets.policy_apply)(params.policy, obs)
    assert mean.shape == (4, 3) and log_std.shape == (4, 3)
    np.testing.assert_allclose(log_std, -1.0)
    assert float(jnp.abs(mean).max()) < 0.2  # small last-layer init: initial actions near 0
    g = jax.grad(lambda p: jnp.sum(log_prob(jnp.ones((4, 3)), *nets.policy_apply(p, obs))))(
        params.policy)
    gs = float(jnp.abs(g["params"]["log_std"]).sum())
    assert (gs > 0) == learn
    assert float(jnp.abs(g["params"]["mean"]["out"]["kernel"]).sum()) > 0


def test_networks_jit_finite_no_recompile():
    cfg = PPOConfig(policy_sizes=[32, 32, 16], value_sizes=[32, 16], activation="relu")
    nets = ppo_networks_from_config(cfg, 11, 5)
    params = nets.init(jax.random.PRNGKey(0))
    value = jax.jit(nets.value_apply)
    for seed in range(2):
        obs = 10.0 * jax.random.normal(jax.random.PRNGKey(seed), (6, 11))
        v = value(params.value, obs)
        assert v.shape == (6,) and bool(jnp.all(jnp.isfinite(v)))
    assert value._cache_size() == 1
    disc = make_discriminator((16, 8), "elu")
    dp = disc.init(jax.random.PRNGKey(2), jnp.zeros((1, 2 * 166)))
    logit = jax.jit(disc.apply)(dp, jax.random.normal(jax.random.PRNGKey(3), (9, 2 * 166)))
    assert logit.shape == (9,) and bool(jnp.all(jnp.isfinite(logit)))
    assert float(jnp.std(logit)) > 0  # depends on the input
    with pytest.raises(ValueError, match="activation"):
        make_discriminator((8,), "gelu")
