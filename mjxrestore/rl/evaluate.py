"""Deterministic evaluation of a policy: one rollout from frame 0 of each clip to its end.

The env runs without auto-reset so each rollout is one episode; success is judged afterwards by the
imitation protocol (`metrics.imitation`: the mean joint distance never exceeds 0.5 m), and the
simulated joint positions and qpos are returned so the rollout can be turned back into a clip.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.env import imitation as E
from mjxrestore.env.observation import body_state
from mjxrestore.metrics.imitation import imitation_metrics
from mjxrestore.motion.clip_set import load_training_clips
from mjxrestore.motion.library import build_library, clip_frames
from mjxrestore.rl.export import Inference, PolicyParams, load_policy_export, trained_humanoid


def eval_env(env_params: E.EnvParams) -> E.EnvParams:
    """The same env, episodes from frame 0 and no auto-reset."""
    return env_params.replace(static=dataclasses.replace(env_params.static, auto_reset=False,
                                                         start_zero=True))


@functools.partial(jax.jit, static_argnums=(1, 4))
def rollout(env_params: E.EnvParams, inference: Inference, policy_params: PolicyParams,
            clip_ids, num_steps: int, rng):
    """Roll out the mean policy (`inference.policy(policy_params)`) from frame 0 of each clip in
    `clip_ids` [B] for `num_steps` control steps.

    Returns dict: qpos [num_steps + 1, B, 76] (frame 0 included), joint_pos [num_steps + 1, B, 24,
    3], terminated [num_steps, B] (the env's own termination flags), residual_force [num_steps, B].
    """
    params = eval_env(env_params)
    clip_ids = jnp.asarray(clip_ids, jnp.int32)
    keys = jax.random.split(rng, clip_ids.shape[0])
    state = jax.vmap(E.reset_to, in_axes=(None, 0, 0, None))(params, keys, clip_ids, 0.0)
    vstep = jax.vmap(E.step, in_axes=(None, 0, 0))
    act = inference.policy(policy_params)

    def body(s, _):
        s = vstep(params, s, act(s.obs))
        return s, (s.data.qpos, s.terminated, s.metrics["residual_force"])

    _, (qpos, term, force) = jax.lax.scan(body, state, None, length=num_steps)
    qpos = jnp.concatenate([state.data.qpos[None], qpos], axis=0)
    zeros = jnp.zeros(qpos.shape[:-1] + (75,), qpos.dtype)
    joint_pos = body_state(qpos, zeros).pos
    return {"qpos": qpos, "joint_pos": joint_pos, "terminated": term, "residual_force": force}


def tracking_metrics(out: dict, lib, steps: int, threshold: float = 0.5):
    """Per-clip imitation metrics (traceable) of a `rollout` of clips 0..B-1 of `lib` over
    `steps` control steps, frames past each clip's end masked out. Returns (metrics dict of [B]
    arrays, frame mask [B, steps + 1])."""
    sim = jnp.swapaxes(out["joint_pos"], 0, 1)
    ids = jnp.arange(sim.shape[0])
    ref = clip_frames(lib, "joint_pos", ids, steps + 1)  # [B, T, 24, 3], last frame held
    mask = (jnp.arange(steps + 1)[None, :] < lib.lengths[ids, None]).astype(jnp.float32)
    m = jax.vmap(lambda s, r, w: imitation_metrics(s, r, w, threshold))(sim, ref, mask)
    return m, mask


def evaluate(env_params: E.EnvParams, inference: Inference, policy_params: PolicyParams,
             rng=None, threshold: float = 0.5) -> dict:
    """Evaluate the mean policy on every clip of the env's library from frame 0 to its end
    (`Inference.of_config(trainer.nets, ppo)` and `PolicyParams.of_state(state)` for a training
    state, `Inference.of_header(export.header)` and `export.params` for an export).

    Returns per-clip lists (host floats): success, mpjpe_g, mpjpe, pa_mpjpe (mm), fail_frame,
    env_terminated (the env's own strict or relative condition fired), plus `success_rate` and
    the means; and `rollout` (device arrays, see `rollout`)."""
    lib = env_params.lib
    steps = int(lib.max_length) - 1  # the bucketed longest clip: new clips of the bucket reuse it
    ids = jnp.arange(lib.num_clips)
    out = rollout(env_params, inference, policy_params, ids, steps,
                  rng if rng is not None else jax.random.PRNGKey(0))
    m, mask = tracking_metrics(out, lib, steps, threshold)
    term_mask = mask[:, 1:]
    env_term = jnp.any((jnp.swapaxes(out["terminated"], 0, 1) > 0) & (term_mask > 0), axis=1)
    res = {k: np.asarray(v).tolist() for k, v in m.items()}
    res["env_terminated"] = np.asarray(env_term).astype(float).tolist()
    res["success_rate"] = float(np.mean(res["success"]))
    for k in ("mpjpe_g", "mpjpe", "pa_mpjpe"):
        res[f"mean_{k}"] = float(np.mean(res[k]))
    res["rollout"] = out
    return res


class ExportEval(NamedTuple):
    """Everything `evaluate` needs for a policy export, built on the host by `export_eval_setup`."""

    env_params: E.EnvParams
    inference: Inference
    policy_params: PolicyParams
    humanoid: Any  # the HumanoidConfig simulated
    names: list[str]


def export_eval_setup(path, clip_paths=None, cfg=None, humanoid_from_policy: bool = True
                      ) -> ExportEval:
    """The env, inference and parameters to evaluate a policy export on clips (files; default:
    the shipped ones, unmirrored). The env takes the export's action and observation settings and
    control rate from its header, and, with `humanoid_from_policy`, the humanoid it was trained
    on (contact mode, gains, limits), so the figures match the training run's evaluation;
    otherwise `cfg.humanoid`."""
    # local: cycle mjxrestore.config -> adaptation (its __init__) -> adaptation.programs -> here
    from mjxrestore.config import load_config

    export = load_policy_export(path)
    header = export.header
    cfg = cfg or load_config()
    env_cfg = dataclasses.replace(cfg.env, **header.env_settings())
    if header.action_size > 69:  # trained with residual forces
        env_cfg = dataclasses.replace(env_cfg, residual=dataclasses.replace(
            env_cfg.residual, enabled=True, body_forces=header.action_size > 75))
    humanoid = trained_humanoid(header, cfg.humanoid) if humanoid_from_policy else cfg.humanoid
    cfg = dataclasses.replace(cfg, env=env_cfg, train=dataclasses.replace(
        cfg.train, clips=list(clip_paths or []), mirror=False))
    clips = load_training_clips(cfg)
    lib = build_library(clips, fps=env_cfg.control_hz)
    env_params = E.make_params(dataclasses.replace(env_cfg, num_envs=len(clips)), lib, humanoid)
    return ExportEval(env_params, Inference.of_header(header), export.params, humanoid,
                      [c.name for c in clips])


def evaluate_export(path, clip_paths=None, cfg=None, threshold: float = 0.5,
                    humanoid_from_policy: bool = True) -> dict:
    """`evaluate` of a policy export on clips (see `export_eval_setup`); adds `names` and
    `contact_mode` (of the humanoid simulated)."""
    s = export_eval_setup(path, clip_paths, cfg, humanoid_from_policy)
    res = evaluate(s.env_params, s.inference, s.policy_params, threshold=threshold)
    res["names"] = s.names
    res["contact_mode"] = s.humanoid.contact_mode
    return res
