"""PPO/AMP configs: YAML files hold every field at its default, validation, numeric hparams."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from mjxrestore.config import ConfigError, load_config
from mjxrestore.rl.config import AMPConfig, PPOConfig, amp_hparams, ppo_hparams
from mjxrestore.rl.gae import gae


@dataclasses.dataclass
class _Root:
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    amp: AMPConfig = dataclasses.field(default_factory=AMPConfig)


@pytest.mark.parametrize("name,cls", [("ppo", PPOConfig), ("amp", AMPConfig)])
def test_yaml_holds_every_field_at_default(repo_root, name, cls):
    data = yaml.safe_load((repo_root / "configs" / f"{name}.yaml").read_text())
    assert list(data) == [name]
    assert set(data[name]) == {f.name for f in dataclasses.fields(cls)}
    assert cls(**data[name]) == cls()


def test_load_config_overrides_and_errors():
    cfg = load_config("ppo", "amp", overrides=["ppo.gamma=0.9", "amp.disc_sizes=[64,32]"],
                      schema=_Root)
    assert cfg.ppo.gamma == 0.9 and cfg.amp.disc_sizes == [64, 32]
    assert cfg.ppo.clip_eps == 0.2 and cfg.amp.loss == "lsgan"
    with pytest.raises(ConfigError, match="gamma"):
        load_config("ppo", overrides=["ppo.gamma=1.5"], schema=_Root)
    with pytest.raises(ConfigError, match="loss"):
        load_config(overrides=["amp.loss=wgan"], schema=_Root)
    with pytest.raises(ConfigError, match="clip_epsilon"):
        load_config(overrides=["ppo.clip_epsilon=0.1"], schema=_Root)


def test_validation():
    for bad in (dict(num_minibatches=0), dict(policy_sizes=[]), dict(activation="gelu"),
                dict(lr_min=1e-2, lr_max=1e-3), dict(value_clip=-1.0), dict(lr_schedule="cos")):
        with pytest.raises(ValueError, match="ppo\\."):
            PPOConfig(**bad)
    for bad in (dict(num_frames=0), dict(replay_mode="lifo"), dict(replay_fraction=1.5),
                dict(w_gp=-1.0), dict(disc_sizes=[0])):
        with pytest.raises(ValueError, match="amp\\."):
            AMPConfig(**bad)


def test_hparams_are_float32_and_sweepable():
    hp = ppo_hparams(PPOConfig(gamma=0.5, gae_lambda=0.5))
    assert all(v.dtype == jnp.float32 and v.shape == () for v in hp)
    assert float(hp.gamma) == 0.5
    a = amp_hparams(AMPConfig(w_gp=2.0))
    assert float(a.w_gp) == 2.0 and a.w_gp.dtype == jnp.float32
    # Two gammas stacked into one hparams pytree run as one vmapped program.
    hps = jax.tree_util.tree_map(lambda *x: jnp.stack(x), hp, ppo_hparams(PPOConfig(gamma=0.99)))
    r = jnp.ones((4, 2))
    z = jnp.zeros((4, 2))
    adv = jax.vmap(lambda h: gae(r, z, z, jnp.zeros(2), z, z, h.gamma, h.gae_lambda)[0])(hps)
    # gamma=0.5, lambda=0.5, V=0: A_t = sum_k 0.25^k over the rest: 1, 1.25, 1.3125, 1.328125
    np.testing.assert_allclose(adv[0, :, 0], [1.328125, 1.3125, 1.25, 1.0], rtol=1e-6)
