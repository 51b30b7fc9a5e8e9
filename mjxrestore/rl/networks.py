"""Flax (linen) networks for PPO+AMP: Gaussian policy, value MLP, AMP discriminator, and the
diagonal Gaussian's sample / log-prob / entropy.

Why linen: parameters are plain nested dicts, so orbax checkpoints them, jit/vmap/shard them, and a
sweep can vmap over them without any module state to split.

Why no tanh squashing: the env maps actions affinely to PD targets and MuJoCo clamps controls to
their ranges, so an unbounded Gaussian is enough; keeping it unsquashed makes log-prob and entropy
exact closed forms (no Jacobian correction, no sampled entropy estimate), and `ppo_loss`'s bounds
term keeps the mean inside [-1, 1] as PHC/ASE do.

The log-std is one state-independent parameter vector [A]. When it is not learned it still lives in
the params (so a trainer may anneal it and a checkpoint records it) but receives no gradient.
Observations are normalised outside (`rl.normalization`); the networks see normalised inputs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATION_FNS: dict[str, Callable] = {"relu": nn.relu, "silu": nn.silu, "elu": nn.elu,
                                       "tanh": nn.tanh}
_LOG_2PI = math.log(2.0 * math.pi)


def activation_fn(name: str) -> Callable:
    if name not in ACTIVATION_FNS:
        raise ValueError(f"activation must be one of {tuple(ACTIVATION_FNS)}, got {name!r}")
    return ACTIVATION_FNS[name]


class MLP(nn.Module):
    """Dense layers `hidden` with `activation`, then a linear layer of `out` units named "out".

    `out_scale` is the variance scale of the last layer's init: 0.01 for a policy mean (initial
    actions near 0), 1 for values and logits. [.., in] -> [.., out].
    """

    hidden: Sequence[int]
    out: int
    activation: str = "relu"
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        act = activation_fn(self.activation)
        for i, h in enumerate(self.hidden):
            x = act(nn.Dense(h, kernel_init=nn.initializers.lecun_normal(), name=f"hidden_{i}")(x))
        init = nn.initializers.variance_scaling(self.out_scale, "fan_in", "truncated_normal")
        return nn.Dense(self.out, kernel_init=init, name="out")(x)


class GaussianPolicy(nn.Module):
    """obs [.., O] -> (mean [.., A], log_std [.., A]) with a state-independent log-std."""

    hidden: Sequence[int]
    action_size: int
    activation: str = "silu"
    log_std_init: float = -2.9
    learn_log_std: bool = False

    @nn.compact
    def __call__(self, obs):
        mean = MLP(self.hidden, self.action_size, self.activation, out_scale=0.01, name="mean")(obs)
        log_std = self.param("log_std", nn.initializers.constant(self.log_std_init),
                             (self.action_size,))
        if not self.learn_log_std:
            log_std = jax.lax.stop_gradient(log_std)
        return mean, jnp.broadcast_to(log_std, mean.shape)


class ScalarMLP(nn.Module):
    """[.., I] -> [..]: a value function or a discriminator logit."""

    hidden: Sequence[int]
    activation: str = "relu"

    @nn.compact
    def __call__(self, x):
        return MLP(self.hidden, 1, self.activation, out_scale=1.0, name="mlp")(x)[..., 0]


class PPOParams(NamedTuple):
    policy: dict
    value: dict


@dataclasses.dataclass(frozen=True)
class PPONetworks:
    """The policy and value modules with pure apply functions (hashable: close over it in jit)."""

    policy: GaussianPolicy
    value: ScalarMLP
    obs_size: int
    action_size: int

    def init(self, rng) -> PPOParams:
        r_pi, r_v = jax.random.split(rng)
        x = jnp.zeros((1, self.obs_size), jnp.float32)
        return PPOParams(policy=self.policy.init(r_pi, x), value=self.value.init(r_v, x))

    def policy_apply(self, policy_params, obs):
        """(mean [.., A], log_std [.., A]) of the action distribution at normalised `obs`."""
        return self.policy.apply(policy_params, obs)

    def value_apply(self, value_params, obs):
        """V(obs) [..]."""
        return self.value.apply(value_params, obs)


def make_ppo_networks(obs_size: int, action_size: int, policy_sizes=(1024, 1024, 512),
                      value_sizes=(1024, 1024, 512), activation: str = "silu",
                      log_std_init: float = -2.9, learn_log_std: bool = False) -> PPONetworks:
    """Networks for PPO (`make_ppo_networks(obs, act, **net_kwargs(cfg))` from a PPOConfig)."""
    activation_fn(activation)
    return PPONetworks(
        policy=GaussianPolicy(tuple(policy_sizes), int(action_size), activation,
                              float(log_std_init), bool(learn_log_std)),
        value=ScalarMLP(tuple(value_sizes), activation),
        obs_size=int(obs_size), action_size=int(action_size))


def ppo_networks_from_config(cfg, obs_size: int, action_size: int) -> PPONetworks:
    """`make_ppo_networks` with the sizes, activation and log-std of a `PPOConfig`."""
    return make_ppo_networks(obs_size, action_size, cfg.policy_sizes, cfg.value_sizes,
                             cfg.activation, cfg.log_std_init, cfg.learn_log_std)


def make_discriminator(sizes=(1024, 512), activation: str = "relu") -> ScalarMLP:
    """AMP discriminator: flattened K-frame input [.., K*D] -> logit [..]."""
    activation_fn(activation)
    return ScalarMLP(tuple(sizes), activation)


# Diagonal Gaussian. mean, log_std: [.., A]; actions [.., A]; results reduce the last axis.

def sample_action(rng, mean, log_std):
    """a = mean + exp(log_std) * eps, eps ~ N(0, I). [.., A]."""
    eps = jax.random.normal(rng, mean.shape, mean.dtype)
    return mean + jnp.exp(log_std) * eps


def log_prob(action, mean, log_std):
    """log N(action; mean, diag(exp(2 log_std))) [..]."""
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * _LOG_2PI, axis=-1)


def entropy(log_std):
    """Differential entropy of the diagonal Gaussian, sum(log_std + (1 + log 2 pi) / 2) [..]."""
    return jnp.sum(log_std + 0.5 * (1.0 + _LOG_2PI), axis=-1)
