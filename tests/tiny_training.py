"""The one tiny pre-training config every trainer test uses (16 envs x 8 steps, 64-unit nets).

A PPO+AMP iteration over an MJX env takes minutes to compile on a CPU; tests that share this
config share that program (in memory through the `tiny_training` session fixture, across
processes through the persistent compilation cache), so the suite pays for it once.
"""

from __future__ import annotations

import pathlib

NUM_ENVS = 16
UNROLL = 8
EPOCHS = 2
MINIBATCHES = 2
LR = 1e-3

TINY_TRAINING = [
    f"env.num_envs={NUM_ENVS}", f"ppo.unroll_length={UNROLL}", f"ppo.num_minibatches={MINIBATCHES}",
    f"ppo.num_epochs={EPOCHS}", "ppo.policy_sizes=[64,64]", "ppo.value_sizes=[64,64]",
    f"ppo.learning_rate={LR}", "ppo.log_std_init=-1.5", "amp.disc_sizes=[32]",
    "amp.batch_size=16", "amp.num_minibatches=2", "amp.replay_size=256",
    "humanoid.contact_mode=feet", "train.mirror=false", "train.tensorboard=false",
    "train.num_devices=1",
]


def tiny_overrides(motions_dir, *extra: str) -> list[str]:
    """The tiny config on the real DeepMimic walk, then `extra` (later overrides win)."""
    walk = pathlib.Path(motions_dir) / "deepmimic" / "humanoid3d_walk.txt"
    return [*TINY_TRAINING, f"train.clips=[{walk}]", *extra]


def tiny_trainer(motions_dir, *extra: str):
    """A Trainer of the tiny config (e.g. extra `env.num_envs=8`, `train.num_devices=2`)."""
    from mjxrestore.config import load_config
    from mjxrestore.rl import run as R

    return R.build(load_config(overrides=tiny_overrides(motions_dir, *extra)))[0]
