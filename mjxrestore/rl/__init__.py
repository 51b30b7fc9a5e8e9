"""RL building blocks for PPO+AMP as pure functions and (init, update) pairs: Flax networks and the
diagonal Gaussian, running normalisation, GAE, the PPO loss, the AMP discriminator and style reward,
the AMP replay buffer, the optimiser, and their configs. The trainer composes them."""

from mjxrestore.rl import amp, normalization, replay
from mjxrestore.rl.config import (AMPHP, PPOHP, AMPConfig, PPOConfig, amp_hparams,
                                  ppo_hparams)
from mjxrestore.rl.gae import gae
from mjxrestore.rl.networks import (GaussianPolicy, PPONetworks, PPOParams, ScalarMLP, entropy,
                                    log_prob, make_discriminator, make_ppo_networks,
                                    ppo_networks_from_config, sample_action)
from mjxrestore.rl.optim import get_learning_rate, make_optimizer, set_learning_rate
from mjxrestore.rl.ppo_loss import (PPOBatch, kl_adaptive_lr, normalize_advantages, ppo_loss,
                                    ppo_loss_terms)

__all__ = ["AMPConfig", "AMPHP", "GaussianPolicy", "PPOBatch", "PPOConfig", "PPOHP", "PPONetworks",
           "PPOParams", "ScalarMLP", "amp", "amp_hparams", "entropy", "gae", "get_learning_rate",
           "kl_adaptive_lr", "log_prob", "make_discriminator", "make_optimizer",
           "make_ppo_networks", "normalization", "normalize_advantages", "ppo_hparams", "ppo_loss",
           "ppo_loss_terms", "ppo_networks_from_config", "replay", "sample_action",
           "set_learning_rate"]
