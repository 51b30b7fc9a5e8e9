"""Checkpoints of the full training state with Orbax, and small policy-only exports.

Orbax writes each step into a temporary folder and renames it when complete, so a run killed
mid-save leaves the previous checkpoint as the latest complete one; `latest_step` only ever sees
finished ones. The resolved config is stored beside the checkpoints (`config.yaml`) by the trainer.

Policy exports (`save_policy` / `load_policy`) are one msgpack file of the policy parameters and
observation normaliser, plus a JSON header with the network description, small enough to ship inside
the package.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization

from mjxrestore.motion.clip import atomic_write_text


class Checkpointer:
    """Save/restore a training-state pytree every `every` iterations, keeping the last `keep`."""

    def __init__(self, directory: str | os.PathLike, every: int = 50, keep: int = 3):
        self.directory = pathlib.Path(directory).absolute()
        self.every = int(every)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                               enable_async_checkpointing=False)
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def should_save(self, step: int) -> bool:
        return self.every > 0 and step % self.every == 0

    def save(self, step: int, state: Any, force: bool = False) -> bool:
        if not (force or self.should_save(step)):
            return False
        payload = _payload(jax.device_get(state))
        self._manager.save(step, args=ocp.args.StandardSave(payload), force=True)
        self._manager.wait_until_finished()
        return True

    def restore(self, like: Any, step: int | None = None) -> tuple[int, Any]:
        """Restore `step` (default: latest) into the structure of `like`."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{self.directory}: no complete checkpoint to resume from")
        leaves, treedef = jax.tree_util.tree_flatten(jax.device_get(like))
        abstract = _payload(jax.device_get(like))
        restored = self._manager.restore(step, args=ocp.args.StandardRestore(abstract))
        out = [restored[str(i)] if str(i) in restored
               else np.zeros(np.shape(x), np.asarray(x).dtype) for i, x in enumerate(leaves)]
        return step, jax.tree_util.tree_unflatten(treedef, out)

    def close(self):
        self._manager.close()


def _payload(state) -> dict:
    """The state's leaves by position, without empty arrays (Orbax cannot store those; mjx.Data
    has some, e.g. `act` of a model without actuator state). `restore` refills them from the
    structure it is given."""
    leaves = jax.tree_util.tree_leaves(state)
    return {str(i): np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}


def save_policy(path: str | os.PathLike, params: Any, header: dict) -> str:
    """Write policy parameters (any pytree of arrays) and a JSON-able header atomically."""
    path = os.fspath(path)
    blob = serialization.to_bytes(jax.device_get(params))
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = path + ".tmp"
    try:
        with open(tmp, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    atomic_write_text(path + ".json", json.dumps(header, indent=2, sort_keys=True))
    return path


def load_policy(path: str | os.PathLike, like: Any) -> tuple[Any, dict]:
    """Read a policy export into the structure of `like`; returns (params, header)."""
    path = os.fspath(path)
    if not os.path.exists(path) or not os.path.exists(path + ".json"):
        raise FileNotFoundError(f"{path}: policy export not found (expected {path} and "
                                f"{path}.json)")
    with open(path + ".json") as f:
        header = json.load(f)
    with open(path, "rb") as f:
        params = serialization.from_bytes(jax.device_get(like), f.read())
    return params, header


def policy_like(header: dict):
    """Zero parameters with the structure of a policy export described by `header`
    ({policy, value, obs_stats})."""
    from mjxrestore.rl import normalization as N
    from mjxrestore.rl.networks import make_ppo_networks

    p = header["config"]["ppo"]
    nets = make_ppo_networks(header["observation_size"], header["action_size"],
                             p["policy_sizes"], p["value_sizes"], p["activation"],
                             p["log_std_init"], p["learn_log_std"])
    params = jax.eval_shape(nets.init, jax.random.PRNGKey(0))
    zeros = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), params)
    obs = N.init((header["observation_size"],))
    return {"policy": zeros.policy, "value": zeros.value,
            "obs_stats": jax.tree_util.tree_map(np.asarray, obs._asdict())}


def load_policy_export(path: str | os.PathLike) -> tuple[Any, dict]:
    """(params {policy, value, obs_stats}, header) of a file written by `save_policy` from a
    training run or an adaptation."""
    path = os.fspath(path)
    if not os.path.exists(path + ".json"):
        raise FileNotFoundError(f"{path}: policy export not found (expected {path} and "
                                f"{path}.json)")
    with open(path + ".json") as f:
        header = json.load(f)
    if header.get("format") != "mjxrestore.policy":
        raise ValueError(f"{path}.json: not an mjxrestore policy header (format "
                         f"{header.get('format')!r})")
    return load_policy(path, policy_like(header))


def trained_humanoid(header: dict | None, base):
    """`base` (a HumanoidConfig) with the fields of the humanoid a policy export was trained on
    (its header's `humanoid` section: contact mode, gains, limits), so that the policy meets the
    dynamics it learned; `base` itself when the header has no such section."""
    saved = (header or {}).get("config", {}).get("humanoid")
    if not saved:
        return base
    names = {f.name for f in dataclasses.fields(base)}
    return dataclasses.replace(base, **{k: v for k, v in saved.items() if k in names})
