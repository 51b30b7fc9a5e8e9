"""A policy export: the trained controller as one typed value (`PolicyExport`), its files, and the
one way to act with it (`Inference`, `make_policy`).

An export is the policy and value parameters with the observation normaliser (`PolicyParams`)
and a header (`PolicyHeader`: the iteration, the sizes and the resolved root config it was
trained or adapted with). On disk it is one msgpack file of the parameters (`policy`, `value`,
`obs_stats` as a dict of `count`, `mean`, `m2`) and a JSON header beside it (`<path>.json`),
small enough to ship inside the package; both layouts are fixed, so every export ever written
(the shipped `data/policies/default.msgpack` too) still loads.

Inference follows Brax's `make_inference_fn`: the static part (`Inference`: the networks and
whether and how observations are normalised, hashable so that jit caches on it by value) is
kept apart from the parameters (traced), so one compiled rollout serves every controller of the
same shape; `make_policy(export)` binds the two for a caller holding an export.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
import json
import os
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import jax
import numpy as np
from flax import serialization

from mjxrestore.outputs import atomic_write_bytes, atomic_write_text
from mjxrestore.rl import normalization as N
from mjxrestore.rl.networks import PPONetworks, make_ppo_networks, sample_action

if TYPE_CHECKING:
    from mjxrestore.rl.trainer import Trainer, TrainState

FORMAT = "mjxrestore.policy"
VERSION = 1


class PolicyParams(NamedTuple):
    """What inference and a restart of training need of a controller: the policy's and the value
    function's parameters (Flax dicts) and the observation normaliser's statistics."""

    policy: Any
    value: Any
    obs_stats: N.RunningStats

    @classmethod
    def of_state(cls, state) -> PolicyParams:
        """The controller of a TrainState (or a batch of them: the leaves keep their axes)."""
        return cls(state.params.policy, state.params.value, state.obs_stats)

    def payload(self) -> dict:
        """The msgpack file's layout: {policy, value, obs_stats: {count, mean, m2}}."""
        return {"policy": self.policy, "value": self.value, "obs_stats": self.obs_stats._asdict()}

    @classmethod
    def from_payload(cls, d: dict) -> PolicyParams:
        return cls(d["policy"], d["value"], N.RunningStats(**d["obs_stats"]))


@dataclasses.dataclass(frozen=True)
class PolicyHeader:
    """The JSON header of an export. `config` is the resolved root config as a dict (sections
    `ppo`, `env`, `humanoid`, ...), kept whole: a later reader may need any of it. `extra`: the
    other keys a writer added (a sweep's `seed` and `selection`), written back as they were."""

    iteration: int
    observation_size: int
    action_size: int
    config: dict
    extra: dict = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "iteration": int(self.iteration),
                "observation_size": int(self.observation_size),
                "action_size": int(self.action_size), "config": self.config, **self.extra}

    @classmethod
    def from_json(cls, d: dict, where: str = "policy header") -> PolicyHeader:
        if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("version") != VERSION:
            got = (d.get("format"), d.get("version")) if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"{where}: not an mjxrestore policy header (format, version "
                             f"{got!r}; expected {FORMAT!r}, {VERSION})")
        missing = [k for k in ("iteration", "observation_size", "action_size", "config")
                   if k not in d]
        if missing:
            raise ValueError(f"{where}: policy header without {', '.join(missing)}")
        known = ("format", "version", "iteration", "observation_size", "action_size", "config")
        return cls(int(d["iteration"]), int(d["observation_size"]), int(d["action_size"]),
                   d["config"], {k: v for k, v in d.items() if k not in known})

    def with_extra(self, **extra) -> PolicyHeader:
        return dataclasses.replace(self, extra={**self.extra, **extra})

    @property
    def ppo(self) -> dict:
        return self.config["ppo"]

    def network_settings(self) -> dict:
        """The PPO settings that shape the networks (sizes, activation, initial log-std): what a
        network that holds these parameters must be built with."""
        p = self.ppo
        return {"policy_sizes": list(p["policy_sizes"]), "value_sizes": list(p["value_sizes"]),
                "activation": p["activation"], "log_std_init": p["log_std_init"]}

    def observation_settings(self) -> dict:
        """`normalize_obs` and `obs_clip` of the training: how its observations were seen."""
        return {"normalize_obs": bool(self.ppo["normalize_obs"]), "obs_clip": self.ppo["obs_clip"]}

    def env_settings(self) -> dict:
        """The env settings that define the observations and actions (action mode and scale,
        future frames) and the control rate (absent from the oldest headers: left out then)."""
        e = self.config["env"]
        out = {k: e[k] for k in ("action_mode", "action_scale", "future_frames")}
        if "control_hz" in e:
            out["control_hz"] = e["control_hz"]
        return out

    def networks(self) -> PPONetworks:
        return make_ppo_networks(self.observation_size, self.action_size,
                                 **self.network_settings(),
                                 learn_log_std=self.ppo["learn_log_std"])


@dataclasses.dataclass(frozen=True)
class PolicyExport:
    """A controller and what it was trained with: the value `load_policy_export` returns and
    `save_policy` writes."""

    params: PolicyParams
    header: PolicyHeader


@dataclasses.dataclass(frozen=True)
class Inference:
    """The static part of acting with a controller: its networks and its observation
    normalisation (`obs_clip` None: none). Hashable and equal by value, so a jitted rollout takes
    it as a static argument and the parameters as traced ones."""

    nets: PPONetworks
    normalize_obs: bool
    obs_clip: float | None = None

    @classmethod
    def of_config(cls, nets: PPONetworks, ppo) -> Inference:
        """As a trainer with PPO config `ppo` acts (its rollouts and evaluations)."""
        normalize = bool(ppo.normalize_obs)
        return cls(nets, normalize, ppo.obs_clip if normalize else None)

    @classmethod
    def of_header(cls, header: PolicyHeader) -> Inference:
        o = header.observation_settings()
        return cls(header.networks(), o["normalize_obs"],
                   o["obs_clip"] if o["normalize_obs"] else None)

    def policy(self, params: PolicyParams, deterministic: bool = True) -> Callable:
        """`act(obs [.., O], rng=None) -> action [.., A]`, pure and jittable: the Gaussian's mean
        (deterministic) or a sample of it (needs `rng`), at observations normalised (and
        clipped) as in training."""

        def act(obs, rng=None):
            x = N.normalize(params.obs_stats, obs, clip=self.obs_clip) \
                if self.normalize_obs else obs
            mean, log_std = self.nets.policy_apply(params.policy, x)
            if deterministic:
                return mean
            if rng is None:
                raise ValueError("a stochastic policy needs an rng")
            return sample_action(rng, mean, log_std)

        return act


def make_policy(export: PolicyExport, deterministic: bool = True) -> Callable:
    """`act(obs, rng=None) -> action` of an export (see `Inference.policy`)."""
    return Inference.of_header(export.header).policy(export.params, deterministic)


def policy_header(trainer: Trainer, cfg, iteration: int) -> PolicyHeader:
    """The header of a trainer's export: the iteration, its sizes and the resolved root config
    it was trained (or adapted) with."""
    # local: cycle mjxrestore.config -> adaptation (its __init__) -> adaptation.settings -> here
    from mjxrestore.config import to_dict

    st = trainer.env_params.static
    return PolicyHeader(int(iteration), st.observation_size, st.action_size, to_dict(cfg))


def export_policy(path, trainer: Trainer, state: TrainState, cfg) -> str:
    """Save the controller of a training state (what inference needs, a few MiB)."""
    return save_policy(path, PolicyExport(PolicyParams.of_state(state),
                                          policy_header(trainer, cfg, int(state.iteration))))


def save_policy(path: str | os.PathLike, export: PolicyExport) -> str:
    """Write an export atomically: `path` (msgpack) and `path.json` (the header)."""
    path = os.fspath(path)
    atomic_write_bytes(path, serialization.to_bytes(jax.device_get(export.params.payload())))
    atomic_write_text(path + ".json", json.dumps(export.header.to_json(), indent=2,
                                                 sort_keys=True))
    return path


def _zero_params(header: PolicyHeader) -> PolicyParams:
    """Zeros in the structure the header describes: what msgpack restores into."""
    nets = header.networks()
    params = jax.eval_shape(nets.init, jax.random.PRNGKey(0))
    zeros = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), params)
    stats = jax.tree_util.tree_map(np.asarray, N.init((header.observation_size,)))
    return PolicyParams(zeros.policy, zeros.value, stats)


def load_policy_export(path: str | os.PathLike) -> PolicyExport:
    """The export written by `save_policy` at `path` (a training run's or an adaptation's)."""
    path = os.fspath(path)
    if not os.path.exists(path) or not os.path.exists(path + ".json"):
        raise FileNotFoundError(f"{path}: policy export not found (expected {path} and "
                                f"{path}.json)")
    with open(path + ".json") as f:
        header = PolicyHeader.from_json(json.load(f), f"{path}.json")
    like = jax.device_get(_zero_params(header).payload())
    with open(path, "rb") as f:
        params = PolicyParams.from_payload(serialization.from_bytes(like, f.read()))
    return PolicyExport(params, header)


# Humanoid settings that policy headers record only since they became options (2026-12-24): a
# header without them was trained with these values (MuJoCo's defaults, which the model used
# before), so that a later change of the defaults never changes an older controller's physics.
UNRECORDED_HUMANOID = {"solref": [0.02, 1.0], "solimp": [0.9, 0.95, 0.001], "cone": "pyramidal",
                       "impratio": 1.0, "refsafe": True}


def trained_humanoid_section(header: PolicyHeader | None) -> dict:
    """The header's `humanoid` section with the settings it predates filled in
    (`UNRECORDED_HUMANOID`); empty when there is no header or it has no such section."""
    saved = header.config.get("humanoid") if header is not None else None
    return {**UNRECORDED_HUMANOID, **saved} if saved else {}


def trained_humanoid(header: PolicyHeader | None, base, keep: Sequence[str] = ()):
    """`base` (a HumanoidConfig) with the fields of the humanoid a policy export was trained on
    (its header's `humanoid` section: contact mode, gains, limits, contact softness), so that the
    policy meets the dynamics it learned; `base` itself when the header has no such section.
    Fields named in `keep` stay `base`'s (adaptation with `adapt.solver_from_policy=false` keeps
    the config's solver settings, `mjxrestore.humanoid.mjcf.SOLVER_FIELDS`)."""
    saved = trained_humanoid_section(header)
    if not saved:
        return base
    names = {f.name for f in dataclasses.fields(base)} - set(keep)
    return dataclasses.replace(base, **{k: v for k, v in saved.items() if k in names})
