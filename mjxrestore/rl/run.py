"""The pre-training job: build env and trainer from a config, run the jitted iteration, log,
checkpoint, resume, export the policy. Python only at the edges."""

from __future__ import annotations

import dataclasses
import glob
import json
import math
import os
import pathlib
import sys
import time
from typing import Any

import jax
import numpy as np

from mjxrestore.env import imitation as E
from mjxrestore.rl.checkpoint import Checkpointer, save_policy
from mjxrestore.rl.trainer import Trainer, TrainState, make_mesh

SHIPPED_MOTIONS = pathlib.Path(__file__).resolve().parent.parent / "data" / "motions"


@dataclasses.dataclass
class TrainConfig:
    """The host loop of pre-training."""

    iterations: int = 2000
    log_every: int = 10
    checkpoint_every: int = 100       # iterations; 0: only at the end
    keep_checkpoints: int = 3
    run_dir: str = "runs/pretrain"
    resume: bool = False              # continue from the latest complete checkpoint in run_dir
    num_devices: int = 0              # 0: all local devices (all global devices when distributed)
    distributed: bool = False         # call jax.distributed.initialize() (multi-host launch)
    clips: list[str] = dataclasses.field(default_factory=list)  # files or globs; empty: shipped
    mirror: bool = True               # add left/right mirrored copies of every clip
    tensorboard: bool = True

    def __post_init__(self):
        if self.iterations < 0 or self.log_every < 1 or self.checkpoint_every < 0:
            raise ValueError(f"train: iterations >= 0, log_every >= 1, checkpoint_every >= 0 "
                             f"required, got {self.iterations}, {self.log_every}, "
                             f"{self.checkpoint_every}")


def shipped_clip_paths() -> list[str]:
    return (sorted(glob.glob(str(SHIPPED_MOTIONS / "deepmimic" / "humanoid3d_*.txt")))
            + sorted(glob.glob(str(SHIPPED_MOTIONS / "cmu" / "*.bvh"))))


def load_training_clips(cfg) -> list:
    """The clips named by cfg.train.clips (files or globs; default all shipped clips), at the
    control rate, ground-aligned, plus mirrored copies when cfg.train.mirror."""
    from mjxrestore.motion.io import load_clip
    from mjxrestore.motion.processing import mirror

    paths: list[str] = []
    for pattern in cfg.train.clips or shipped_clip_paths():
        found = sorted(glob.glob(os.path.expanduser(pattern)))
        if not found:
            raise FileNotFoundError(f"train.clips: no file matches {pattern!r}")
        paths.extend(found)
    clips = [load_clip(p, fps=cfg.env.control_hz, ground_align=True) for p in paths]
    if cfg.train.mirror:
        clips += [mirror(c).replace(meta={"name": c.name + "_mirror"}) for c in clips]
    return clips


def build(cfg, clips=None):
    """(Trainer, clips) for a root config."""
    from mjxrestore.motion.library import build_library

    clips = clips if clips is not None else load_training_clips(cfg)
    lib = build_library(clips, fps=cfg.env.control_hz)
    env_params = E.make_params(cfg.env, lib, cfg.humanoid)
    mesh = make_mesh(cfg.train.num_devices)
    return Trainer(env_params, cfg.ppo, cfg.amp, cfg.env.num_envs, mesh), clips


def policy_header(trainer: Trainer, cfg, iteration: int) -> dict:
    from mjxrestore.config import to_dict

    st = trainer.env_params.static
    return {"format": "mjxrestore.policy", "version": 1, "iteration": int(iteration),
            "observation_size": st.observation_size, "action_size": st.action_size,
            "config": to_dict(cfg)}


def export_policy(path, trainer: Trainer, state: TrainState, cfg) -> str:
    """The policy and its observation normaliser (what inference needs), a few MiB."""
    params = {"policy": state.params.policy, "value": state.params.value,
              "obs_stats": state.obs_stats._asdict()}
    return save_policy(path, params, policy_header(trainer, cfg, int(state.iteration)))


class _Progress:
    """One line per log interval: iteration, env steps/s, ETA and the main statistics."""

    def __init__(self, total: int, steps_per_iter: int, stream=sys.stdout):
        self.total, self.steps_per_iter, self.stream = total, steps_per_iter, stream
        self.t0 = time.perf_counter()
        self.last_t, self.last_i = self.t0, 0

    def __call__(self, i: int, m: dict):
        now = time.perf_counter()
        sps = (i - self.last_i) * self.steps_per_iter / max(now - self.last_t, 1e-9)
        eta = (self.total - i) * (now - self.last_t) / max(i - self.last_i, 1)
        self.last_t, self.last_i = now, i
        bar = "#" * int(20 * i / max(self.total, 1))
        print(f"[{bar:<20}] {i}/{self.total} | {sps:,.0f} env steps/s | ETA {eta / 60:.1f} min | "
              f"reward {m.get('reward/total', math.nan):.3f} (task "
              f"{m.get('reward/task', math.nan):.3f}, style {m.get('reward/style', math.nan):.3f}) "
              f"| episode {m.get('episode/length', math.nan):.2f} s | terminated "
              f"{m.get('episode/terminated_rate', math.nan):.2f} | disc acc "
              f"{m.get('amp/accuracy', math.nan):.2f}", file=self.stream, flush=True)
        return sps


def pretrain(cfg, clips=None, progress: bool = True) -> str:
    """Run (or resume) pre-training; returns the path of the exported policy.

    Writes to cfg.train.run_dir: config.yaml (resolved), checkpoints/ (full state, Orbax),
    metrics.jsonl, TensorBoard events (tb/), policy.msgpack (+ .json header).
    """
    from mjxrestore.config import save_config
    from mjxrestore.metrics.host import to_host

    if cfg.train.distributed:
        jax.distributed.initialize()
    run_dir = pathlib.Path(cfg.train.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run_dir)
    trainer, clips = build(cfg, clips)
    ckpt = Checkpointer(run_dir / "checkpoints", every=cfg.train.checkpoint_every,
                        keep=cfg.train.keep_checkpoints)
    state = trainer.init_placed(jax.random.PRNGKey(cfg.seed))
    start = 0
    if cfg.train.resume and ckpt.latest_step() is not None:
        start, restored = ckpt.restore(state)
        state = trainer.place(jax.tree_util.tree_map(np.asarray, restored))
        print(f"resumed from {ckpt.directory} at iteration {start}", flush=True)
    step_fn = trainer.compile(state)
    t0 = time.perf_counter()
    compiled = step_fn.lower(state).compile()
    compile_s = time.perf_counter() - t0
    print(f"compiled the training iteration in {compile_s:.1f} s "
          f"({trainer.num_envs} envs x {cfg.ppo.unroll_length} steps, "
          f"{trainer.mesh.devices.size} device(s), {len(clips)} clips)", flush=True)
    writer = _tensorboard(run_dir / "tb") if cfg.train.tensorboard else None
    show = _Progress(cfg.train.iterations, trainer.num_envs * cfg.ppo.unroll_length)
    show.last_i = start
    with open(run_dir / "metrics.jsonl", "a") as log:
        for i in range(start + 1, cfg.train.iterations + 1):
            state, metrics = compiled(state)
            if i % cfg.train.log_every == 0 or i == cfg.train.iterations:
                m = to_host(metrics)
                m["iteration"] = i
                m["sps"] = show(i, m) if progress else float("nan")
                log.write(json.dumps(m) + "\n")
                log.flush()
                if writer is not None:
                    for k, v in m.items():
                        if isinstance(v, float) and math.isfinite(v):
                            writer.add_scalar(k, v, i)
            ckpt.save(i, state)
    ckpt.save(int(state.iteration), state, force=True)
    ckpt.close()
    if writer is not None:
        writer.close()
    return export_policy(run_dir / "policy.msgpack", trainer, state, cfg)


def _tensorboard(path) -> Any:
    try:
        from tensorboardX import SummaryWriter
    except ImportError:  # pragma: no cover - tensorboardX is a dependency
        return None
    return SummaryWriter(str(path))
