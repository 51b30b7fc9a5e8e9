"""PPO loss terms against hand-derived values, the KL-adaptive learning rate and the optimiser."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjxrestore.rl.config import PPOConfig, ppo_hparams
from mjxrestore.rl.networks import make_ppo_networks, sample_action, log_prob
from mjxrestore.rl.optim import get_learning_rate, make_optimizer, set_learning_rate
from mjxrestore.rl.ppo_loss import (PPOBatch, gaussian_kl, kl_adaptive_lr,
                                    normalize_advantages, ppo_loss, ppo_loss_terms)

# Three samples; clip_eps 0.2, value_clip 0.2, value_coef 0.5, entropy_coef 0.01, bounds_coef 0.1.
# ratios 1.5, 0.5, 1.1; advantages 1, -2, 3 (not normalised):
#   s0: min(1.5*1, 1.2*1) = 1.2   s1: min(0.5*-2, 0.8*-2) = -1.6   s2: min(3.3, 3.3) = 3.3
#   policy_loss = -(1.2 - 1.6 + 3.3) / 3 = -0.9666667; clip_frac = 2/3 (s0, s1 outside 1 +- 0.2)
#   approx_kl = mean((r - 1) - log r) = (0.0945349 + 0.1931472 + 0.0046898) / 3 = 0.0974573
# values 1, 2, 0; old values 0.5, 2.1, 0; targets 2, 2, 1:
#   s0: (1-2)^2 = 1, clipped 0.5+0.2 = 0.7: (0.7-2)^2 = 1.69 -> 1.69
#   s1: 0 and (2.0-2)^2 = 0 -> 0            s2: 1 and 1 -> 1
#   value_loss = 0.5 * (1.69 + 0 + 1) / 3 = 0.4483333
# entropies 1, 2, 3 -> 2.   action means [1.5, 0], [-2, 0.5], [0, 0], bound 1:
#   bounds_loss = (0.25 + 1.0 + 0) / 3 = 0.4166667
# loss = -0.9666667 + 0.5*0.4483333 - 0.01*2 + 0.1*0.4166667 = -0.7208333
RATIOS = np.array([1.5, 0.5, 1.1], np.float32)
OLD_LP = np.array([-1.0, -2.0, -0.5], np.float32)
NEW_LP = OLD_LP + np.log(RATIOS)
ADV = np.array([1.0, -2.0, 3.0], np.float32)
VAL = np.array([1.0, 2.0, 0.0], np.float32)
OLD_VAL = np.array([0.5, 2.1, 0.0], np.float32)
TGT = np.array([2.0, 2.0, 1.0], np.float32)
ENT = np.array([1.0, 2.0, 3.0], np.float32)
MEAN = np.array([[1.5, 0.0], [-2.0, 0.5], [0.0, 0.0]], np.float32)


def _hp(**kw):
    base = dict(clip_eps=0.2, value_clip=0.2, value_coef=0.5, entropy_coef=0.01, bounds_coef=0.1,
                action_bound=1.0)
    base.update(kw)
    return ppo_hparams(PPOConfig(**base))


def test_hand_derived_terms():
    loss, m = ppo_loss_terms(NEW_LP, OLD_LP, ADV, VAL, OLD_VAL, TGT, ENT, _hp(),
                             normalize_adv=False, action_mean=MEAN)
    np.testing.assert_allclose(m["policy_loss"], -2.9 / 3, rtol=1e-5)
    np.testing.assert_allclose(m["value_loss"], 0.5 * 2.69 / 3, rtol=1e-5)
    np.testing.assert_allclose(m["entropy"], 2.0, rtol=1e-6)
    np.testing.assert_allclose(m["bounds_loss"], 1.25 / 3, rtol=1e-5)
    np.testing.assert_allclose(m["clip_frac"], 2 / 3, rtol=1e-6)
    kl = np.mean((RATIOS - 1) - np.log(RATIOS))
    np.testing.assert_allclose(m["approx_kl"], kl, rtol=1e-4)
    np.testing.assert_allclose(m["approx_kl"], 0.0974573, rtol=1e-4)
    np.testing.assert_allclose(loss, -0.7208333, rtol=1e-5)


def test_unclipped_value_loss_and_masks():
    _, m = ppo_loss_terms(NEW_LP, OLD_LP, ADV, VAL, OLD_VAL, TGT, ENT, _hp(value_clip=0.0),
                          normalize_adv=False)
    # (1 + 0 + 1) / 3 / 2 = 1/3; no bounds term without action means.
    np.testing.assert_allclose(m["value_loss"], 1 / 3, rtol=1e-5)
    assert float(m["bounds_loss"]) == 0.0
    # Masking sample 2 out: policy -(1.2 - 1.6)/2 = 0.2.
    _, mm = ppo_loss_terms(NEW_LP, OLD_LP, ADV, VAL, OLD_VAL, TGT, ENT, _hp(),
                           normalize_adv=False, mask=np.array([1, 1, 0], np.float32))
    np.testing.assert_allclose(mm["policy_loss"], 0.2, rtol=1e-5)
    np.testing.assert_allclose(mm["clip_frac"], 1.0, rtol=1e-6)


def test_normalized_advantages_and_gradients():
    a = normalize_advantages(jnp.asarray(ADV))
    # mean 2/3, population std sqrt(114/27)
    np.testing.assert_allclose(a, (ADV - 2 / 3) / math.sqrt(114 / 27), rtol=1e-5)
    # Gradient wrt the new log-probs: zero where the clip is active and the min picks it
    # (s0: ratio 1.5 > 1.2 with A > 0; s1: ratio 0.5 < 0.8 with A < 0), -ratio*A/3 elsewhere.
    g = jax.grad(lambda lp: ppo_loss_terms(lp, OLD_LP, ADV, VAL, OLD_VAL, TGT, ENT, _hp(),
                                           normalize_adv=False)[0])(jnp.asarray(NEW_LP))
    np.testing.assert_allclose(g, [0.0, 0.0, -1.1 * 3.0 / 3], rtol=1e-5, atol=1e-7)


def test_gaussian_kl_by_hand():
    """Per action dimension: equal stds, means 0 and 1 -> 1/2; std 1 -> 2, equal means ->
    log 2 + 1/8 - 1/2 = 0.3181472; summed over the action axis, zero for equal policies, and
    not symmetric (KL(old || new) is the update's)."""
    m0, m1 = jnp.zeros((2, 2)), jnp.array([[1.0, 0.0], [0.0, 0.0]])
    ls0, ls1 = jnp.zeros((2, 2)), jnp.array([[0.0, 0.0], [math.log(2.0), 0.0]])
    np.testing.assert_allclose(gaussian_kl(m0, ls0, m1, ls1), [0.5, 0.3181472], rtol=1e-6)
    np.testing.assert_allclose(gaussian_kl(m1, ls1, m1, ls1), [0.0, 0.0], atol=1e-7)
    # std 2 -> 1: log(1/2) + 4/2 - 1/2 = 0.8068528, not 0.3181472
    np.testing.assert_allclose(gaussian_kl(m0, ls1, m0, ls0)[1], 0.8068528, rtol=1e-6)


def test_kl_adaptive_lr():
    f = jax.jit(kl_adaptive_lr)
    np.testing.assert_allclose(f(1e-3, 0.05, 0.01, 1.5, 1e-6, 1e-2), 1e-3 / 1.5, rtol=1e-6)
    np.testing.assert_allclose(f(1e-3, 0.004, 0.01, 1.5, 1e-6, 1e-2), 1.5e-3, rtol=1e-6)
    np.testing.assert_allclose(f(1e-3, 0.01, 0.01, 1.5, 1e-6, 1e-2), 1e-3, rtol=1e-6)
    np.testing.assert_allclose(f(9e-3, 0.0, 0.01, 1.5, 1e-6, 1e-2), 1e-2, rtol=1e-6)  # clipped
    np.testing.assert_allclose(f(1e-6, 1.0, 0.01, 1.5, 1e-6, 1e-2), 1e-6, rtol=1e-6)


def test_optimizer_learning_rate_in_state():
    opt = make_optimizer(1e-3, max_grad_norm=1.0)
    p = {"w": jnp.zeros(4)}
    s = opt.init(p)
    np.testing.assert_allclose(get_learning_rate(s), 1e-3, rtol=1e-6)
    upd = jax.jit(opt.update)
    g = {"w": jnp.full(4, 10.0)}
    u1, _ = upd(g, s, p)
    u2, _ = upd(g, set_learning_rate(s, 0.1), p)
    # Adam's first step moves every coordinate by lr (sign of the gradient), whatever the clip.
    np.testing.assert_allclose(u1["w"], -1e-3, rtol=1e-3)
    np.testing.assert_allclose(u2["w"], -0.1, rtol=1e-3)


def test_full_loss_decreases_on_a_minibatch():
    """A few Adam steps on ppo_loss raise the likelihood of positive-advantage actions."""
    nets = make_ppo_networks(6, 2, (16,), (16,), "silu", log_std_init=-0.5, learn_log_std=True)
    params = nets.init(jax.random.PRNGKey(0))
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    obs = jax.random.normal(k1, (64, 6))
    mean, log_std = nets.policy_apply(params.policy, obs)
    act = sample_action(k2, mean, log_std)
    lp = log_prob(act, mean, log_std)
    adv = act[:, 0]  # reward the first action coordinate
    batch = PPOBatch(obs=obs, action=act, log_prob=lp, value=jnp.zeros(64), advantage=adv,
                     target=jnp.ones(64))
    hp = ppo_hparams(dataclasses.replace(PPOConfig(), bounds_coef=0.0))
    opt = make_optimizer(3e-3, 1.0)
    st = opt.init(params)

    @jax.jit
    def step(params, st):
        (loss, m), g = jax.value_and_grad(ppo_loss, has_aux=True)(params, nets, batch, hp, True)
        u, st = opt.update(g, st, params)
        return optax.apply_updates(params, u), st, m

    _, _, m0 = step(params, st)
    np.testing.assert_allclose(m0["approx_kl"], 0.0, atol=1e-6)
    np.testing.assert_allclose(m0["ratio"], 1.0, atol=1e-6)
    for _ in range(10):
        params, st, m = step(params, st)
    assert float(m["policy_loss"]) < float(m0["policy_loss"]) - 0.05
    assert float(m["value_loss"]) < float(m0["value_loss"])
    assert float(m["approx_kl"]) > 0.0


def test_ppo_probe_contextual_bandit():
    """Probe with a known answer, composed from the building blocks (normaliser, networks, GAE,
    PPO loss, optimiser): one-step episodes with reward -|a - a*(s)|^2, a*(s) = (s_0, -0.5). The
    policy mean must move to a*(s)."""
    from mjxrestore.rl import normalization as nz
    from mjxrestore.rl.gae import gae

    N, O, A = 256, 3, 2
    nets = make_ppo_networks(O, A, (32, 32), (32,), "silu", log_std_init=-1.0, learn_log_std=True)
    cfg = dataclasses.replace(PPOConfig(), bounds_coef=0.0, value_coef=0.5)
    hp = ppo_hparams(cfg)
    opt = make_optimizer(3e-3, 1.0)
    best = lambda s: jnp.stack([s[:, 0], jnp.full(s.shape[:1], -0.5)], -1)  # noqa: E731

    def iteration(carry, key):
        params, st, stats = carry
        k_obs, k_act = jax.random.split(key)
        raw = 3.0 + 2.0 * jax.random.normal(k_obs, (N, O))  # far from 0: normalising matters
        stats = nz.update(stats, raw)
        obs = nz.normalize(stats, raw, clip=5.0)
        mean, log_std = nets.policy_apply(params.policy, obs)
        act = sample_action(k_act, mean, log_std)
        rew = -jnp.sum(jnp.square(act - best(obs)), -1)
        val = nets.value_apply(params.value, obs)
        one = jnp.ones((1, N))
        adv, tgt = gae(rew[None], val[None], 0 * one, jnp.zeros(N), one, 0 * one, hp.gamma,
                       hp.gae_lambda)
        batch = PPOBatch(obs, act, log_prob(act, mean, log_std), val, adv[0], tgt[0])
        for _ in range(2):  # epochs of one full-batch step
            (_, m), g = jax.value_and_grad(ppo_loss, has_aux=True)(params, nets, batch, hp, True)
            u, st = opt.update(g, st, params)
            params = optax.apply_updates(params, u)
        return (params, st, stats), -jnp.mean(jnp.sum(jnp.square(mean - best(obs)), -1))

    params = nets.init(jax.random.PRNGKey(0))
    carry = (params, opt.init(params), nz.init(O))
    (params, _, stats), score = jax.jit(lambda c, k: jax.lax.scan(iteration, c, k))(
        carry, jax.random.split(jax.random.PRNGKey(1), 150))
    obs = nz.normalize(stats, 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(7), (512, O)), 5.0)
    mean, _ = nets.policy_apply(params.policy, obs)
    err = float(jnp.mean(jnp.sum(jnp.square(mean - best(obs)), -1)))
    assert err < 0.05 * float(-score[0]), (err, float(score[0]))
    assert err < 0.05
