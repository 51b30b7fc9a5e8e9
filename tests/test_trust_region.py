"""PPO's trust region (`ppo.kl_stop`): an update with a far too large step size leaves the policy
within the bound while the value function still learns; without it the same update moves the
policy far. Only the learning half of the iteration is compiled (a synthetic rollout of the
right shapes: no MJX step), so this runs in seconds."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.config import load_config
from mjxrestore.env.observation import AMP_DIM
from mjxrestore.rl import normalization as N
from mjxrestore.rl import replay as RB
from mjxrestore.rl import run as R
from mjxrestore.rl.networks import log_prob
from mjxrestore.rl.trainer import Trainer, Transition, TrainState
from tiny_training import tiny_overrides

T, NENV = 8, 16
KL_STOP = 0.05


class _EnvAfter(NamedTuple):
    """What `learn` reads of the env state after the rollout: the observation to bootstrap at."""

    obs: jax.Array


@pytest.fixture(scope="module")
def base(motions_dir):
    cfg = load_config(overrides=tiny_overrides(motions_dir, "amp.enabled=false",
                                                "ppo.learning_rate=0.01", "ppo.num_epochs=3"))
    trainer, _ = R.build(cfg)
    return trainer


def _state_and_rollout(trainer: Trainer, seed: int):
    """A fresh state (no env state: `learn` only passes it through) and a rollout of its policy
    on random observations, with random rewards."""
    k_net, k_obs, k_act, k_rew = jax.random.split(jax.random.PRNGKey(seed), 4)
    params = trainer.nets.init(k_net)
    O = trainer.env_params.static.observation_size
    K = trainer.amp.num_frames
    state = TrainState(params=params, opt_state=trainer.optimizer.init(params),
                       disc_params=None, disc_opt_state=None, obs_stats=N.init((O,)),
                       amp_stats=N.init((AMP_DIM,)),
                       replay=RB.init(1, jax.ShapeDtypeStruct((K, AMP_DIM), jnp.float32)),
                       env_state=None, amp_hist=None, rng=jax.random.PRNGKey(seed + 1),
                       iteration=jnp.zeros((), jnp.int32))
    obs = jax.random.normal(k_obs, (T, NENV, O))
    mean, log_std = trainer.nets.policy_apply(params.policy, obs)
    action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape)
    traj = Transition(obs=obs, action=action, log_prob=log_prob(action, mean, log_std),
                      value=trainer.nets.value_apply(params.value, obs),
                      reward=jax.random.normal(k_rew, (T, NENV)),
                      terminated=jnp.zeros((T, NENV)), truncated=jnp.zeros((T, NENV)),
                      final_obs=obs, amp_sample=jnp.zeros((T, NENV, K, AMP_DIM)),
                      metrics={"episode_len": jnp.ones((T, NENV))})
    return state, (traj, _EnvAfter(obs=obs[-1]))


def _learn(trainer, state, rollout):
    traj, after = rollout
    return jax.jit(lambda s, tr, e: trainer.learn(s, e, None, tr))(state, traj, after)


def _moved(a, b):
    return max(float(jnp.abs(x - y).max()) for x, y in
               zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def test_trust_region_bounds_the_policy_change(base):
    free = base
    bounded = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, kl_stop=KL_STOP))
    state, traj = _state_and_rollout(base, 0)
    new_free, m_free = _learn(free, state, traj)
    new_b, m_b = _learn(bounded, state, traj)
    # At lr 0.01 the unbounded update moves the policy by far more than the bound ...
    assert float(m_free["ppo/update_kl"]) > 20 * KL_STOP, float(m_free["ppo/update_kl"])
    assert float(m_free["ppo/policy_step"]) == 1.0
    # ... the bounded one keeps the exact KL near it (the bound is on each minibatch's approx KL):
    # its first step scaled back inside, then no more policy steps; the value function learns in
    # both, and the policy did move.
    assert float(m_b["ppo/update_kl"]) < 2 * KL_STOP, float(m_b["ppo/update_kl"])
    assert float(m_b["ppo/policy_step"]) < 1.0
    assert _moved(state.params.value, new_b.params.value) > 1e-3
    assert float(m_b["ppo/update_kl"]) > 1e-5  # cut back, not undone (that would be 0)
    assert float(m_b["ppo/update_kl"]) < float(m_free["ppo/update_kl"])


def test_trust_region_lowers_the_kl_adaptive_step(base):
    """With the KL-adaptive schedule, the epoch whose step left the trust region divides the
    learning rate once (0.01 / 1.5), and the held epochs after it change it no further."""
    ppo = dataclasses.replace(base.ppo, kl_stop=KL_STOP, lr_schedule="kl_adaptive",
                              lr_factor=1.5)
    trainer = dataclasses.replace(base, ppo=ppo)
    state, traj = _state_and_rollout(base, 1)
    _, m = _learn(trainer, state, traj)
    np.testing.assert_allclose(float(m["ppo/lr"]), 0.01 / 1.5, rtol=1e-5)


def test_trust_region_off_changes_nothing(base):
    """kl_stop 0 (the default) is the plain PPO update: same parameters as a trainer without it."""
    state, traj = _state_and_rollout(base, 2)
    a, _ = _learn(base, state, traj)
    assert base.ppo.kl_stop == 0.0
    b, m = _learn(dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, kl_stop=1e9)),
                  state, traj)
    assert float(m["ppo/policy_step"]) == 1.0  # never stopped: the same steps
    np.testing.assert_allclose(np.asarray(jax.tree_util.tree_leaves(a.params)[0]),
                               np.asarray(jax.tree_util.tree_leaves(b.params)[0]), rtol=1e-6)
