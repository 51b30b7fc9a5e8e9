"""What a vmapped sweep is: the config keys one program can vary (`sweepable_keys`), the check that
a grid varies only those, its members (grid point x seed) with their traced hyperparameters, and
how the best seed of each point is picked (`scores`). `rl.run.pretrain_many` runs them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.config import to_dict
from mjxrestore.env import imitation as E
from mjxrestore.rl import evaluate as EV
from mjxrestore.rl.config import AMPHP, PPOHP, amp_hparams, ppo_hparams
from mjxrestore.rl.export import Inference, PolicyParams
from mjxrestore.rl.trainer import MemberHP

if TYPE_CHECKING:
    from mjxrestore.rl.trainer import Trainer, TrainState

# Numeric hyperparameters that live in the optimiser states (`rl.optim`), not in PPOHP / AMPHP.
OPTIMIZER_KEYS = ("ppo.learning_rate", "ppo.max_grad_norm", "amp.learning_rate",
                  "amp.max_grad_norm")


def sweepable_keys() -> dict[str, str]:
    """Config keys one vmapped program can sweep -> where they go: `ppo` (PPOHP), `amp` (AMPHP),
    `env` (EnvHP) or `optimizer` (the learning rates and gradient clips in the optimiser states).
    Every other key shapes the program or the host loop."""
    keys = {f"ppo.{f}": "ppo" for f in PPOHP._fields}
    keys.update({f"amp.{f}": "amp" for f in AMPHP._fields})
    keys.update({f"env.{k}": "env" for k in E.HP_KEYS.values()})
    keys.update({k: "optimizer" for k in OPTIMIZER_KEYS})
    return keys


def _get(cfg, key: str):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_vmap_grid(cfgs: Sequence, labels: Sequence[str] | None = None) -> None:
    """Raise ValueError, naming the key, when grid points differ in anything one vmapped program
    cannot take as a traced argument (network sizes, env counts, unroll length, seeds, ...)."""
    allowed = sweepable_keys()
    base = _flat(to_dict(cfgs[0]))
    for i, cfg in enumerate(cfgs[1:], 1):
        flat = _flat(to_dict(cfg))
        where = f"grid point {i}" + (f" ({' '.join(labels[i])})" if labels else "")
        for key in sorted(set(base) | set(flat)):
            if base.get(key) != flat.get(key) and key not in allowed:
                raise ValueError(
                    f"train.vmap_sweep=true: {where} changes {key} ({base.get(key)!r} -> "
                    f"{flat.get(key)!r}), which shapes the compiled program or the host loop; one "
                    f"vmapped program sweeps only numeric hyperparameters (PPOHP, AMPHP, EnvHP "
                    f"fields and the learning rates / gradient clips: "
                    f"mjxrestore.rl.sweep.sweepable_keys()). Drop train.vmap_sweep to run the "
                    f"points one after another.")
    for key in ("ppo.max_grad_norm", "amp.max_grad_norm"):  # clipping on/off is static
        if len({_get(c, key) > 0 for c in cfgs}) > 1:
            raise ValueError(f"train.vmap_sweep=true: {key} is 0 (no clipping) at some grid "
                             f"points and > 0 at others; clipping on/off shapes the program")


@dataclasses.dataclass(frozen=True)
class Member:
    """One training of a vmapped run: grid point, seed, its config, its output folder."""

    point: int
    seed: int
    cfg: Any
    folder: pathlib.Path

    @property
    def tag(self) -> str:
        return f"point{self.point}_seed{self.seed}"


def member_hparams(members: Sequence[Member]) -> MemberHP:
    """The members' traced hyperparameters, stacked [B]."""
    one = [MemberHP(ppo_hparams(m.cfg.ppo), amp_hparams(m.cfg.amp), E.env_hparams(m.cfg.env))
           for m in members]
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v, np.float32) for v in x]),
                                  *one)


def with_optimizer_hparams(state: TrainState, members: Sequence[Member]) -> TrainState:
    """Stacked states whose optimisers use each member's learning rate and gradient clip."""

    def put(opt_state, section):
        hp = dict(opt_state.hyperparams)
        for name in ("learning_rate", "max_grad_norm"):
            vals = [getattr(getattr(m.cfg, section), name) for m in members]
            hp[name] = jnp.asarray(np.asarray(vals, np.float32), hp[name].dtype)
        return opt_state._replace(hyperparams=hp)

    return state._replace(opt_state=put(state.opt_state, "ppo"),
                          disc_opt_state=put(state.disc_opt_state, "amp"))


def layout(members: Sequence[Member], labels) -> dict:
    return {"points": [list(p) for p in labels],
            "members": [{"point": m.point, "seed": m.seed} for m in members]}


def member_policy(states: TrainState, b: int) -> PolicyParams:
    """Member b's controller, on the host."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x[b]), PolicyParams.of_state(states))


def logged_task_rewards(members: Sequence[Member]) -> list[list[float]]:
    """Per member, `reward/task` of every row its metrics.jsonl holds (resumed runs included)."""
    out: list[list[float]] = [[] for _ in members]
    index = {(m.point, m.seed): b for b, m in enumerate(members)}
    for folder in sorted({m.folder for m in members}):
        path = folder / "metrics.jsonl"
        for line in path.read_text().splitlines() if path.exists() else []:
            row = json.loads(line)
            b = index.get((row.get("point"), row.get("seed")))
            if b is not None and members[b].folder == folder:
                out[b].append(float(row.get("reward/task", math.nan)))
    return out


def scores(trainer: Trainer, members, states, how: str) -> list[dict]:
    """Per member, the numbers the best one is picked by (higher `key` is better).

    eval: deterministic rollouts of every training clip from frame 0 (`rl.evaluate`) with the
      member's env hyperparameters: success rate, then lower MPJPE-G.
    reward: the task reward (`reward/task`) averaged over the last three logged iterations (not
      comparable across points that change the env's reward weights)."""
    out = []
    history = logged_task_rewards(members) if how == "reward" else None
    for b, m in enumerate(members):
        if how == "reward":
            r = float(np.mean(history[b][-3:])) if history[b] else -math.inf
            out.append({"reward_task": r, "key": (r,)})
            continue
        ep = trainer.env_params.replace(hp=E.env_hparams(m.cfg.env))
        res = EV.evaluate(ep, Inference.of_config(trainer.nets, m.cfg.ppo),
                          member_policy(states, b))
        out.append({"success_rate": res["success_rate"], "mean_mpjpe_g": res["mean_mpjpe_g"],
                    "key": (res["success_rate"], -res["mean_mpjpe_g"])})
    return out
