"""Generalised advantage estimation (Schulman et al. 2016) with terminations and truncations apart.

An episode that fails (`terminated`) has no future: its last step is not bootstrapped. An episode
cut by time (`truncated`: the clip ran out) would have gone on, so its last step bootstraps from the
value of the state it reached, V(final_obs), which the env keeps in `final_obs` because the
observation after an auto-reset belongs to the next episode. Either way the advantage recursion
stops at the episode boundary.

    v'_t    = final_value_t          if truncated_t and not terminated_t
              value_{t+1}            otherwise (bootstrap_value after the last step)
    delta_t = r_t + gamma (1 - terminated_t) v'_t - value_t
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},  A_T = 0,  done = terminated or truncated
    target_t = A_t + value_t
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards, values, final_values, bootstrap_value, terminated, truncated, gamma, gae_lambda):
    """Advantages and value targets over a rollout (time-major).

    Args:
      rewards: [T, N] reward of step t.
      values: [T, N] V(obs_t), the observation step t acted on.
      final_values: [T, N] V(final_obs_t), the state step t reached before any auto-reset; read
        only where truncated (elsewhere any finite value will do).
      bootstrap_value: [N] V(obs_T), the observation after the last step.
      terminated, truncated: [T, N] flags (0/1 or bool) of step t.
      gamma, gae_lambda: scalars (Python floats or traced arrays).
    Returns:
      (advantages [T, N], targets [T, N]), float32, with gradients stopped.
    """
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    rewards, values, final_values = f32(rewards), f32(values), f32(final_values)
    term = f32(terminated) > 0
    trunc = (f32(truncated) > 0) & ~term
    if rewards.ndim < 1 or values.shape != rewards.shape or final_values.shape != rewards.shape \
            or term.shape != rewards.shape or trunc.shape != rewards.shape:
        raise ValueError(f"gae: rewards, values, final_values, terminated and truncated must share "
                         f"one shape [T, N], got {rewards.shape}, {values.shape}, "
                         f"{final_values.shape}, {term.shape}, {trunc.shape}")
    bootstrap_value = f32(bootstrap_value)
    if bootstrap_value.shape != rewards.shape[1:]:
        raise ValueError(f"gae: bootstrap_value must have shape {rewards.shape[1:]}, got "
                         f"{bootstrap_value.shape}")
    gamma, lam = f32(gamma), f32(gae_lambda)
    next_values = jnp.concatenate([values[1:], bootstrap_value[None]], axis=0)
    next_values = jnp.where(trunc, final_values, next_values)
    not_term = 1.0 - term.astype(jnp.float32)
    deltas = rewards + gamma * not_term * next_values - values
    carry_on = gamma * lam * (1.0 - (term | trunc).astype(jnp.float32))

    def back(adv_next, x):
        delta, c = x
        adv = delta + c * adv_next
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(bootstrap_value), (deltas, carry_on),
                          reverse=True)
    adv = jax.lax.stop_gradient(adv)
    return adv, jax.lax.stop_gradient(adv + values)
