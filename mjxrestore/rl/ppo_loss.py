"""PPO's loss (Schulman et al. 2017) as pure functions, and the KL-adaptive learning-rate rule.

`ppo_loss_terms` works on already computed quantities, so it is tested by hand; `ppo_loss` applies
the networks to a minibatch and calls it (the function a trainer differentiates).

    ratio  = exp(log pi(a|s) - log pi_old(a|s))
    L_pi   = -E[min(ratio A, clip(ratio, 1 - eps, 1 + eps) A)]
    L_V    = 1/2 E[max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2)]   (c = 0: unclipped)
    L_b    = E[sum_a relu(mu - b)^2 + relu(-b - mu)^2]                      (action bounds, PHC/ASE)
    loss   = L_pi + value_coef L_V - entropy_coef E[H] + bounds_coef L_b
    approx_kl = E[(ratio - 1) - log ratio]   (non-negative, unbiased estimate of KL(old || new))

`gaussian_kl` is the exact KL between two diagonal Gaussian policies (what an update moved).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjxrestore.rl.config import PPOHP
from mjxrestore.rl.networks import PPONetworks, PPOParams, entropy, log_prob


class PPOBatch(NamedTuple):
    """One minibatch, leading axes [B] (or any, consistently)."""

    obs: jax.Array        # [B, O] normalised observations
    action: jax.Array     # [B, A] sampled (unsquashed) actions
    log_prob: jax.Array   # [B] log-prob under the behaviour policy
    value: jax.Array      # [B] V_old(obs)
    advantage: jax.Array  # [B] from `gae`
    target: jax.Array     # [B] value target from `gae`


def _wmean(x, w):
    if w is None:
        return jnp.mean(x)
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def normalize_advantages(adv, mask=None, eps: float = 1e-8):
    """(A - mean) / (std + eps) over the (masked) batch."""
    m = _wmean(adv, mask)
    s = jnp.sqrt(_wmean(jnp.square(adv - m), mask))
    return (adv - m) / (s + eps)


def ppo_loss_terms(new_log_prob, old_log_prob, advantages, values, old_values, targets,
                   entropies, hp: PPOHP, normalize_adv: bool = True, action_mean=None, mask=None):
    """The clipped PPO objective from per-sample quantities (all [B]; action_mean [B, A]).

    Args:
      hp: numeric hyperparameters (clip_eps, value_clip, value_coef, entropy_coef, bounds_coef,
        action_bound are read).
      normalize_adv: standardise advantages over this batch (static).
      action_mean: policy means for the bounds term (None: no bounds term).
      mask: [B] sample weights (1 valid, 0 padding); None: all samples count.
    Returns:
      (loss [], dict of per-term scalars: policy_loss, value_loss, entropy, bounds_loss,
      approx_kl, clip_frac, ratio).
    """
    w = None if mask is None else jnp.asarray(mask, jnp.float32)
    adv = jax.lax.stop_gradient(advantages)
    if normalize_adv:
        adv = normalize_advantages(adv, w)
    log_ratio = new_log_prob - jax.lax.stop_gradient(old_log_prob)
    ratio = jnp.exp(log_ratio)
    eps = hp.clip_eps
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * adv)
    policy_loss = -_wmean(surrogate, w)

    targets = jax.lax.stop_gradient(targets)
    old_values = jax.lax.stop_gradient(old_values)
    err = jnp.square(values - targets)
    v_clipped = old_values + jnp.clip(values - old_values, -hp.value_clip, hp.value_clip)
    err_clipped = jnp.where(hp.value_clip > 0, jnp.square(v_clipped - targets), err)
    value_loss = 0.5 * _wmean(jnp.maximum(err, err_clipped), w)

    ent = _wmean(entropies, w)
    if action_mean is None:
        bounds_loss = jnp.zeros((), jnp.float32)
    else:
        b = hp.action_bound
        over = jnp.square(jax.nn.relu(action_mean - b)) + jnp.square(jax.nn.relu(-b - action_mean))
        bounds_loss = _wmean(jnp.sum(over, axis=-1), w)

    loss = (policy_loss + hp.value_coef * value_loss - hp.entropy_coef * ent
            + hp.bounds_coef * bounds_loss)
    ratio_sg = jax.lax.stop_gradient(ratio)
    metrics = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": ent,
        "bounds_loss": bounds_loss,
        "approx_kl": _wmean((ratio_sg - 1.0) - jax.lax.stop_gradient(log_ratio), w),
        "clip_frac": _wmean((jnp.abs(ratio_sg - 1.0) > eps).astype(jnp.float32), w),
        "ratio": _wmean(ratio_sg, w),
    }
    return loss, jax.tree_util.tree_map(jax.lax.stop_gradient, metrics)


def ppo_loss(params: PPOParams, nets: PPONetworks, batch: PPOBatch, hp: PPOHP,
             normalize_adv: bool = True, mask=None):
    """PPO loss of `params` on one minibatch: `jax.grad(ppo_loss, has_aux=True)` is the update."""
    mean, log_std = nets.policy_apply(params.policy, batch.obs)
    values = nets.value_apply(params.value, batch.obs)
    return ppo_loss_terms(log_prob(batch.action, mean, log_std), batch.log_prob, batch.advantage,
                          values, batch.value, batch.target, entropy(log_std), hp,
                          normalize_adv=normalize_adv, action_mean=mean, mask=mask)


def gaussian_kl(mean0, log_std0, mean1, log_std1):
    """KL(N(mean0, std0^2) || N(mean1, std1^2)) of diagonal Gaussians, summed over the last
    (action) axis: sum_a log(std1/std0) + (std0^2 + (mean0 - mean1)^2) / (2 std1^2) - 1/2.
    [..., A] -> [...]. The exact policy change of an update (the old policy first)."""
    var0, var1 = jnp.exp(2.0 * log_std0), jnp.exp(2.0 * log_std1)
    return jnp.sum(log_std1 - log_std0 + (var0 + jnp.square(mean0 - mean1)) / (2.0 * var1) - 0.5,
                   axis=-1)


def kl_adaptive_lr(lr, kl, kl_target, factor=1.5, lr_min=1e-6, lr_max=1e-2):
    """PPO's KL-adaptive step size: lr / factor when kl > 2 kl_target, lr x factor when
    kl < kl_target / 2, unchanged in between; clipped to [lr_min, lr_max]. Scalars, jit-able."""
    lr = jnp.asarray(lr, jnp.float32)
    lr = jnp.where(kl > 2.0 * kl_target, lr / factor, jnp.where(kl < 0.5 * kl_target,
                                                                lr * factor, lr))
    return jnp.clip(lr, lr_min, lr_max)
