"""What one adaptation call runs with: the env, PPO and AMP settings and the humanoid of
adaptation, the policy it starts from (resolved and fitted into the adaptation network), and the
clips at the control rate.

All of it is decided before anything compiles, from the config and the policy's header: these
functions change when the ablation switches or the policy format do, not with the loop.
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import numpy as np

from mjxrestore.adaptation.config import AdaptConfig
from mjxrestore.adaptation.result import AdaptResult
from mjxrestore.humanoid.mjcf import SOLVER_FIELDS
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.processing import resample
from mjxrestore.rl.export import (PolicyExport, PolicyHeader, load_policy_export, policy_header,
                                  trained_humanoid)
from mjxrestore.rl.trainer import Trainer

DEFAULT_POLICY = pathlib.Path(__file__).resolve().parent.parent / "data" / "policies" / \
    "default.msgpack"
MIN_FRAMES = 4


def validate_clip(clip: Clip, control_hz: float, where: str = "adapt") -> Clip:
    """The clip at the control rate; clear errors before anything compiles."""
    if not isinstance(clip, Clip):
        raise ClipError(f"{where}: expected a mjxrestore Clip, got {type(clip).__name__}")
    src = str(clip.meta.get("source", clip.name))
    if clip.fps < 10.0:
        raise ClipError(f"{src}: field 'fps': {clip.fps:g} fps is too coarse to simulate; "
                        f"expected >= 10 fps (resampled to the {control_hz:g} Hz control rate)")
    if abs(clip.fps - control_hz) > 1e-6:
        clip = resample(clip, control_hz)
    if clip.num_frames < MIN_FRAMES:
        raise ClipError(f"{src}: clip too short: {clip.num_frames} frames at {control_hz:g} Hz, "
                        f"adaptation needs at least {MIN_FRAMES}")
    for name in ("root_pos", "local_rot"):
        if not np.all(np.isfinite(np.asarray(getattr(clip, name)))):
            raise ClipError(f"{src}: field '{name}': contains NaN/inf")
    return clip


def adaptation_settings(cfg, a: AdaptConfig, header: PolicyHeader | None):
    """(env, ppo, amp) configs of adaptation: the ablation switches of `a` on top of `cfg`, the
    network of the pretrained policy (from its header) when there is one, AMP off."""
    env = dataclasses.replace(
        cfg.env, num_envs=a.num_envs, start="random", auto_reset=True,
        reward=dataclasses.replace(cfg.env.reward,
                                   mode="relative" if a.relative_reward else "full"),
        termination=dataclasses.replace(cfg.env.termination, d_term=a.d_term,
                                        mode="relative" if a.relative_termination else "strict"),
        residual=dataclasses.replace(cfg.env.residual, enabled=a.residual_forces))
    ppo = dataclasses.replace(cfg.ppo, unroll_length=a.unroll_length,
                              num_minibatches=a.num_minibatches, num_epochs=a.num_epochs,
                              learning_rate=a.learning_rate, kl_stop=a.kl_stop,
                              lr_schedule=a.lr_schedule)
    if header is not None:
        ppo = dataclasses.replace(ppo, **header.network_settings(),
                                  **header.observation_settings())
        env = dataclasses.replace(env, **header.env_settings())
    amp = dataclasses.replace(cfg.amp, enabled=False)
    return env, ppo, amp


def adaptation_humanoid(cfg, a: AdaptConfig, header: PolicyHeader | None):
    """The humanoid to adapt on: the one the policy was pre-trained on (its header's `humanoid`
    section: contact mode, gains, limits, step and contact softness), so that the controller
    meets the dynamics it learned; with `adapt.solver_from_policy=false` that body on the
    config's solver settings (`SOLVER_FIELDS`); `cfg.humanoid` when there is no policy or
    `adapt.humanoid_from_policy` is off; in either case with `adapt.contact_mode`'s contacts
    when it names some."""
    body = cfg.humanoid if not a.humanoid_from_policy else trained_humanoid(
        header, cfg.humanoid, keep=() if a.solver_from_policy else SOLVER_FIELDS)
    return dataclasses.replace(body, contact_mode=a.contact_mode) if a.contact_mode else body


def resolve_policy(policy) -> PolicyExport | None:
    """The export of a policy given as a path, an AdaptResult, a PolicyExport, or None / "" for
    the shipped default (None when no default is shipped)."""
    if isinstance(policy, AdaptResult):
        if policy.policy is None:
            raise ValueError(f"a clip adapted as {len(policy.windows or [])} windows has one "
                             f"policy per window: start from result.windows[i]")
        return policy.policy
    if isinstance(policy, PolicyExport):
        return policy
    if isinstance(policy, tuple):
        raise TypeError("a policy is a path, an AdaptResult or a PolicyExport, not a tuple "
                        "(PolicyExport(params, header) holds what a (params, header) pair did)")
    path = policy or (str(DEFAULT_POLICY) if DEFAULT_POLICY.exists() else None)
    if path is None:
        return None
    return load_policy_export(path)


def expand_to(loaded, target):
    """Loaded parameters in the shapes of `target`: equal shapes are copied; an output layer with
    fewer actions (a pretrained policy without residual-force outputs) gets zero weights and bias
    for the new actions, so the adapted controller starts as exactly the pretrained one (no
    residual force: a freshly initialised output, however small, becomes a pelvis force of ~100 N
    at a 1000-N scale and knocked a pretrained walk off its clip), and the new log-std entries
    take the target's initial value; one with more (residual outputs, adapted with residual
    forces off) keeps its first actions."""

    def fit(path, src, dst):
        src, dst = np.asarray(src), np.asarray(dst)
        if src.shape == dst.shape:
            return src.astype(dst.dtype)
        if src.ndim == dst.ndim and src.shape[:-1] == dst.shape[:-1]:
            if src.shape[-1] < dst.shape[-1]:
                name = str(getattr(path[-1], "key", path[-1])) if path else ""
                out = np.zeros_like(dst) if name in ("kernel", "bias") else dst.copy()
                out[..., : src.shape[-1]] = src
                return out
            return src[..., : dst.shape[-1]].astype(dst.dtype)  # residual outputs dropped
        raise ValueError(f"adapt: pretrained parameter of shape {src.shape} does not fit the "
                         f"adaptation network's {dst.shape}")

    return jax.tree_util.tree_map_with_path(fit, loaded, target)


def adapted_header(trainer: Trainer, cfg, iterations: int) -> PolicyHeader:
    """The header the adapted policy is saved with: `cfg` with the env's action mode and the PPO
    settings it was adapted with, after `iterations` iterations."""
    env_cfg = dataclasses.replace(cfg.env, action_mode=trainer.env_params.static.action_mode)
    return policy_header(trainer, dataclasses.replace(cfg, env=env_cfg,
                                                      ppo=trainer.ppo), iterations)
