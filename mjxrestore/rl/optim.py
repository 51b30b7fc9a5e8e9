"""Adam with global-norm clipping whose learning rate lives in the optimiser state.

`optax.inject_hyperparams` keeps `learning_rate` (and `max_grad_norm`) as arrays in the state, so
the KL-adaptive rule (`ppo_loss.kl_adaptive_lr`) can change the step size inside the jitted
iteration without recompiling, and a checkpoint of the state records the current value.
"""

from __future__ import annotations

import jax.numpy as jnp
import optax


def make_optimizer(learning_rate: float, max_grad_norm: float = 0.0,
                   eps: float = 1e-8) -> optax.GradientTransformation:
    """clip_by_global_norm(max_grad_norm) (skipped when 0) then Adam(learning_rate)."""
    if learning_rate <= 0 or max_grad_norm < 0:
        raise ValueError(f"make_optimizer: learning_rate > 0 and max_grad_norm >= 0 required, got "
                         f"{learning_rate}, {max_grad_norm}")
    clip = max_grad_norm > 0

    def factory(learning_rate, max_grad_norm):
        parts = [optax.clip_by_global_norm(max_grad_norm)] if clip else []
        return optax.chain(*parts, optax.adam(learning_rate, eps=eps))

    return optax.inject_hyperparams(factory)(learning_rate=learning_rate,
                                             max_grad_norm=max_grad_norm)


def get_learning_rate(opt_state):
    return opt_state.hyperparams["learning_rate"]


def set_learning_rate(opt_state, lr):
    """A copy of `opt_state` whose next updates use `lr` (a scalar, traced or not)."""
    hp = dict(opt_state.hyperparams)
    hp["learning_rate"] = jnp.asarray(lr, hp["learning_rate"].dtype)
    return opt_state._replace(hyperparams=hp)
