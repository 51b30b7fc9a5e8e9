"""The pre-training job: build env and trainer from a config, run the jitted iteration, log,
checkpoint, resume, export the policy. Python only at the edges.

Several trainings in one program (`pretrain_many`): `train.vmap_seeds=N` trains seeds
seed..seed+N-1 side by side, and `train.vmap_sweep=true` runs the points of a grid that varies
only numeric hyperparameters (`sweepable_keys`) as one vmapped program, points x seeds members,
each with its own parameters, optimiser state and envs (`Trainer.iteration_many`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import math
import pathlib
import time
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from tensorboardX import SummaryWriter

from mjxrestore.config import expand_grid, load_config, load_sweep_file, save_config
from mjxrestore.env import imitation as E
from mjxrestore.metrics.host import to_host
from mjxrestore.motion.clip_set import load_training_clips
from mjxrestore.motion.library import build_library
from mjxrestore.outputs import atomic_write_text, claim_run_dir
from mjxrestore.progress import bar
from mjxrestore.rl import sampling
from mjxrestore.rl import sweep as SW
from mjxrestore.rl.checkpoint import Checkpointer
from mjxrestore.rl.export import PolicyExport, export_policy, policy_header, save_policy
from mjxrestore.rl.trainer import Trainer, make_mesh
from mjxrestore.stopping import GracefulStop, early_stops, note_early_stop

log = logging.getLogger(__name__)


def build(cfg, clips=None, copies: int = 1, lib=None):
    """(Trainer, clips) for a root config; `copies`: trainings vmapped in one program (sizes
    MuJoCo Warp's contact buffer, `E.make_params`); `lib`: the library of `clips` when the
    caller built it already (`training_library`; a benchmark times the build apart)."""
    clips = clips if clips is not None else load_training_clips(cfg)
    lib = lib if lib is not None else training_library(cfg, clips)
    env_params = E.make_params(cfg.env, lib, cfg.humanoid, copies=copies)
    mesh = make_mesh(cfg.train.num_devices)
    return Trainer(env_params, cfg.ppo, cfg.amp, cfg.env.num_envs, mesh), clips


def training_library(cfg, clips):
    """The motion library pre-training samples: `clips` at the control rate, start weights by
    `train.clip_weighting`."""

    return build_library(clips, fps=cfg.env.control_hz,
                         weights=sampling.base_weights([c.duration for c in clips],
                                                       cfg.train.clip_weighting))


def _stat(m: dict, spread: dict | None, key: str, digits: int) -> str:
    text = f"{m.get(key, math.nan):.{digits}f}"
    return text if spread is None else f"{text}\u00b1{spread.get(key, math.nan):.{digits}f}"


class _Progress:
    """One log line per log interval: iteration, env steps/s, ETA and the main statistics (with
    `spread`: mean +- standard deviation over the members of a vmapped run)."""

    def __init__(self, total: int, steps_per_iter: int):
        self.total, self.steps_per_iter = total, steps_per_iter
        self.t0 = time.perf_counter()
        self.last_t, self.last_i = self.t0, 0

    def __call__(self, i: int, m: dict, spread: dict | None = None):
        now = time.perf_counter()
        sps = (i - self.last_i) * self.steps_per_iter / max(now - self.last_t, 1e-9)
        eta = (self.total - i) * (now - self.last_t) / max(i - self.last_i, 1)
        self.last_t, self.last_i = now, i
        s = functools.partial(_stat, m, spread)
        log.info(f"{i}/{self.total} | {sps:,.0f} env steps/s | ETA {eta / 60:.1f} min | "
                 f"reward {s('reward/total', 3)} (task {s('reward/task', 3)}, style "
                 f"{s('reward/style', 3)}) | episode {s('episode/length', 2)} s | terminated "
                 f"{s('episode/terminated_rate', 2)} | disc acc {s('amp/accuracy', 2)}")
        return sps


def pretrain(cfg, clips=None, progress: bool = True) -> str:
    """Run (or resume) pre-training; returns the path of the exported policy.

    Writes to cfg.train.run_dir: config.yaml (resolved), checkpoints/ (full state, Orbax),
    metrics.jsonl, TensorBoard events (tb/), policy.msgpack (+ .json header). With
    `train.vmap_seeds > 1` see `pretrain_many` (one policy per seed, the best as policy.msgpack).
    """
    if cfg.train.vmap_seeds > 1:  # several seeds in one program: policy.msgpack is the best
        return pretrain_many([cfg], clips, progress)[0]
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
        log.info(f"resumed from {ckpt.directory} at iteration {start}")
    step_fn = trainer.compile(state)
    t0 = time.perf_counter()
    compiled = step_fn.lower(state).compile()
    compile_s = time.perf_counter() - t0
    log.info(f"compiled the training iteration in {compile_s:.1f} s "
             f"({trainer.num_envs} envs x {cfg.ppo.unroll_length} steps, "
             f"{trainer.mesh.devices.size} device(s), {len(clips)} clips)")
    evals_path = run_dir / "evals.jsonl"
    if start and cfg.train.reweight_every:  # go on with the start weights the last eval set
        last = sampling.last_clip_weights(evals_path, trainer.env_params.lib.num_clips)
        if last is not None:
            compiled = compiled.with_env_params(trainer.replicated_env_params(
                sampling.with_clip_weights(trainer.env_params, last)))
    writer = _tensorboard(run_dir / "tb") if cfg.train.tensorboard else None
    show = _Progress(cfg.train.iterations, trainer.num_envs * cfg.ppo.unroll_length)
    show.last_i = start

    def reweight(i, state):
        ep = sampling.reweight(trainer, cfg, state, clips, i, evals_path, progress)
        return trainer.replicated_env_params(ep)

    with open(run_dir / "metrics.jsonl", "a") as rows:
        state, stop, it = _host_loop(
            compiled, state, start, cfg.train, ckpt,
            functools.partial(_log_one, rows, writer, show if progress else None), reweight,
            progress=progress)
    if writer is not None:
        writer.close()
    _note_stop(stop, it, cfg.train.iterations, run_dir)
    return export_policy(run_dir / "policy.msgpack", trainer, state, cfg)


def _host_loop(compiled, state, start: int, tc, ckpt: Checkpointer, log_rows, reweight=None,
               progress: bool = True):
    """The host loop of every training, one or several in one program: the compiled iteration
    from `start` + 1 to `tc.iterations`; `log_rows(i, metrics)` every `tc.log_every`
    iterations, at the last and on a stop; a checkpoint when due and at the end;
    `reweight(i, state)` (new env params for the compiled iteration) every
    `tc.reweight_every`; a bar of the iterations (`progress.bar`). A signal ends it after the
    iteration under way (`GracefulStop`). Returns (state, stop, last iteration)."""
    with (GracefulStop("pre-training") as stop,
          bar(total=tc.iterations, initial=start, desc="pre-training", unit="iter",
              enabled=progress) as shown):
        for i in range(start + 1, tc.iterations + 1):
            state, metrics = compiled(state)
            shown.update(1)
            if reweight is not None and tc.reweight_every and i % tc.reweight_every == 0 \
                    and not stop.requested:
                compiled = compiled.with_env_params(reweight(i, state))
            if i % tc.log_every == 0 or i == tc.iterations or stop.requested:
                log_rows(i, metrics)
            ckpt.save(i, state)
            if stop.requested:
                break
    it = int(np.asarray(state.iteration).reshape(-1)[0])  # stacked: the members' common count
    if ckpt.latest_step() != it:  # Orbax refuses to write a step twice
        ckpt.save(it, state, force=True)
    ckpt.close()
    return state, stop, it


def _log_one(rows, writer, show, i: int, metrics) -> None:
    """A single training's row: metrics.jsonl, the progress line (`show`, None: none), tb/."""
    m = to_host(metrics)
    m["iteration"] = i
    m["sps"] = show(i, m) if show is not None else float("nan")
    rows.write(json.dumps(m) + "\n")
    rows.flush()
    if writer is not None:
        for k, v in m.items():
            if isinstance(v, float) and math.isfinite(v):
                writer.add_scalar(k, v, i)


def _log_members(logs, writer, show, members, i: int, metrics) -> None:
    """A vmapped run's rows: one per member in its point's metrics.jsonl (with `seed` and
    `point`), the progress line of the members' mean +- spread, tb/ per member and the mean."""
    host = to_host(metrics)  # {key: [B]}
    mean = {k: float(np.mean(v)) for k, v in host.items()}
    spread = {k: float(np.std(v)) for k, v in host.items()}
    sps = show(i, mean, spread) if show is not None else float("nan")
    for b, m in enumerate(members):
        row = {k: v[b] for k, v in host.items()}
        row.update(iteration=i, sps=sps, seed=m.seed, point=m.point)
        logs[m.point].write(json.dumps(row) + "\n")
        if writer is not None:
            for k, v in row.items():
                if k not in ("seed", "point") and isinstance(v, float) and math.isfinite(v):
                    writer.add_scalar(f"{k}/{m.tag}", v, i)
    for rows in logs:
        rows.flush()
    if writer is not None:
        for k, v in mean.items():
            if math.isfinite(v):
                writer.add_scalar(k, v, i)


def _note_stop(stop: GracefulStop, it: int, total: int, run_dir) -> None:
    """A run stopped by a signal before its last iteration: the command line exits 130 / 143
    (a script can tell it from a finished run) and says how to go on."""
    if stop.requested and it < total:
        note_early_stop(stop, f"iteration {it} of {total} saved in {run_dir}/checkpoints and "
                        f"exported as {run_dir}/policy.msgpack; go on with the same command "
                        f"and train.resume=true")


def _has_checkpoint(folder: pathlib.Path) -> bool:
    if not folder.is_dir():
        return False
    ckpt = Checkpointer(folder)
    try:
        return ckpt.latest_step() is not None
    finally:
        ckpt.close()


def pretrain_many(cfgs: Sequence, clips=None, progress: bool = True,
                  labels: Sequence[Sequence[str]] | None = None) -> list[str]:
    """Train grid points x `train.vmap_seeds` seeds as one vmapped program on one device.

    `cfgs`: one root config per grid point (one for a seeds-only run); they may differ only in
    `rl.sweep.sweepable_keys()` (checked first, before anything is built or written). `labels`: each
    point's overrides, for logs. Member (point p, seed s) trains with seed cfg.seed + s.

    Writes to train.run_dir: checkpoints/ (the stacked state), members.json (the layout a resume
    must match), tb/; and per point (run_dir itself for one point, else run_dir/run{p:03d}/):
    config.yaml, metrics.jsonl (one row per seed per logged iteration, with `seed` and `point`),
    policy_seed{seed}.msgpack per seed when vmap_seeds > 1, selection.json and policy.msgpack, the
    point's best seed by `train.vmap_select`. A sweep adds run_dir/sweep.json. Returns each
    point's policy.msgpack path.
    """
    cfgs = list(cfgs)
    base, tc = cfgs[0], cfgs[0].train
    labels = [list(x) for x in labels] if labels is not None else [[] for _ in cfgs]
    if len(labels) != len(cfgs):
        raise ValueError(f"pretrain_many: {len(labels)} labels for {len(cfgs)} grid points")
    if tc.distributed or tc.num_devices > 1:
        raise ValueError(f"train.vmap_seeds={tc.vmap_seeds} / train.vmap_sweep: several trainings "
                         f"in one program run on a single device for now; got "
                         f"train.num_devices={tc.num_devices}, train.distributed="
                         f"{tc.distributed} (use train.num_devices=1, or one run per device)")
    if tc.reweight_every:
        raise ValueError(f"train.reweight_every={tc.reweight_every}: reweighting clip starts "
                         f"by evaluation runs in single trainings only (train.vmap_seeds=1, no "
                         f"train.vmap_sweep); set train.reweight_every=0 here")
    if len(cfgs) > 1:
        SW.check_vmap_grid(cfgs, labels)
    run_dir = pathlib.Path(tc.run_dir)
    sweep = len(cfgs) > 1
    folders = [run_dir / f"run{p:03d}" for p in range(len(cfgs))] if sweep else [run_dir]
    point_cfgs = [dataclasses.replace(c, train=dataclasses.replace(c.train, run_dir=str(f)))
                  for c, f in zip(cfgs, folders)]
    S = tc.vmap_seeds
    members = [SW.Member(p, c.seed + k, dataclasses.replace(c, seed=c.seed + k), folders[p])
               for p, c in enumerate(point_cfgs) for k in range(S)]
    B = len(members)
    layout = SW.layout(members, labels)
    layout_path = run_dir / "members.json"
    resume = tc.resume and _has_checkpoint(run_dir / "checkpoints")
    if resume:  # before anything is built or overwritten
        saved = json.loads(layout_path.read_text()) if layout_path.exists() else None
        if saved != layout:
            raise ValueError(f"{run_dir}: train.resume=true, but its checkpoints hold "
                             f"{'a single training' if saved is None else saved} and this run "
                             f"is {layout}")

    one_device = dataclasses.replace(base, train=dataclasses.replace(tc, num_devices=1))
    trainer, clips = build(one_device, clips, copies=B)
    for f, c in zip(folders, point_cfgs):
        f.mkdir(parents=True, exist_ok=True)
        save_config(c, f)
    ckpt = Checkpointer(run_dir / "checkpoints", every=tc.checkpoint_every,
                        keep=tc.keep_checkpoints)
    states = trainer.init_many([jax.random.PRNGKey(m.seed) for m in members])
    states = SW.with_optimizer_hparams(states, members)
    start = 0
    if resume:
        start, restored = ckpt.restore(states)
        states = trainer.place_many(jax.tree_util.tree_map(np.asarray, restored))
        log.info(f"resumed from {ckpt.directory} at iteration {start}")
    atomic_write_text(str(layout_path), json.dumps(layout, indent=1))
    compiled = None
    if start < tc.iterations:  # a finished run that is resumed only exports again
        step_fn = trainer.compile_many(states, SW.member_hparams(members))
        t0 = time.perf_counter()
        compiled = step_fn.lower(states).compile()
        log.info(f"compiled the training iteration in {time.perf_counter() - t0:.1f} s "
                 f"({B} trainings = {len(cfgs)} point(s) x {S} seed(s), each {trainer.num_envs} "
                 f"envs x {base.ppo.unroll_length} steps, 1 device, {len(clips)} clips)")
    writer = _tensorboard(run_dir / "tb") if tc.tensorboard else None
    show = _Progress(tc.iterations, B * trainer.num_envs * base.ppo.unroll_length)
    show.last_i = start
    with contextlib.ExitStack() as stack:
        logs = [stack.enter_context(open(f / "metrics.jsonl", "a")) for f in folders]
        rows = functools.partial(_log_members, logs, writer, show if progress else None, members)
        states, stop, it = _host_loop(compiled, states, start, tc, ckpt, rows, progress=progress)
    if writer is not None:
        writer.close()
    if compiled is not None:
        _note_stop(stop, it, tc.iterations, run_dir)
    return _export_members(trainer, members, states, point_cfgs, labels, it, sweep, run_dir)


def _export_members(trainer, members, states, point_cfgs, labels, it, sweep,
                    run_dir) -> list[str]:
    """policy_seed{s}.msgpack per seed (several seeds), selection.json and the best seed's
    policy.msgpack per point; sweep.json for a sweep."""
    how = point_cfgs[0].train.vmap_select
    scores = SW.scores(trainer, members, states, how)
    several = point_cfgs[0].train.vmap_seeds > 1
    paths, summary = [], []
    for p, cfg in enumerate(point_cfgs):
        idx = [b for b, m in enumerate(members) if m.point == p]
        best = max(idx, key=lambda b: scores[b]["key"])
        table = []
        for b in idx:
            m = members[b]
            score = {k: v for k, v in scores[b].items() if k != "key"}
            header = policy_header(trainer, m.cfg, it).with_extra(seed=m.seed, selection=score)
            if several:
                save_policy(m.folder / f"policy_seed{m.seed}.msgpack",
                            PolicyExport(SW.member_policy(states, b), header))
            table.append({"seed": m.seed, **score})
        m = members[best]
        header = policy_header(trainer, m.cfg, it).with_extra(
            seed=m.seed, selection={"by": how, "seed": m.seed, "members": table})
        paths.append(save_policy(m.folder / "policy.msgpack",
                                 PolicyExport(SW.member_policy(states, best), header)))
        atomic_write_text(str(m.folder / "selection.json"),
                          json.dumps({"by": how, "best_seed": m.seed, "members": table},
                                     indent=1))
        summary.append({"point": p, "overrides": labels[p], "folder": str(m.folder),
                        "best_seed": m.seed, **{k: v for k, v in scores[best].items()
                                                if k != "key"}})
    if sweep:
        atomic_write_text(str(run_dir / "sweep.json"),
                          json.dumps({"by": how, "points": summary}, indent=1))
    return paths


# What a training writes into its run_dir (`pretrain`, `pretrain_many`; a serial sweep's
# runNNN/ folders hold the same): a run_dir holding any of these holds a run.
RUN_FILES = ("checkpoints", "metrics.jsonl", "evals.jsonl", "tb", "config.yaml", "members.json",
             "policy.msgpack", "policy.msgpack.json", "selection.json", "sweep.json")


def run_files(run_dir) -> list[pathlib.Path]:
    """The files and folders of an earlier training in `run_dir` (`RUN_FILES`, the per-seed
    exports and a sweep's runNNN/ folders)."""
    d = pathlib.Path(run_dir)
    if not d.is_dir():
        return []
    found = [d / n for n in RUN_FILES if (d / n).exists()]
    found += sorted(d.glob("policy_seed*.msgpack*")) + sorted(
        p for p in d.glob("run[0-9][0-9][0-9]") if p.is_dir() and run_files(p))
    return found


def pretrain_grid(config_files: Sequence[str] = (), overrides: Sequence[str] = (),
                  progress: bool = True, force: bool = False,
                  sweep_file: str | None = None) -> list[str]:
    """`mjxrestore pretrain`: one run per point of the override grid (`key=a,b`, crossed with
    the runs of `sweep_file`, `config.load_sweep_file`), each in run_dir/run{i:03d}, or, with
    train.vmap_sweep=true, all points as one vmapped program (`pretrain_many`). Returns the
    policy path of every point. A run_dir that holds a run is refused before anything compiles
    unless train.resume=true or `force` (`outputs.claim_run_dir`).
    A run stopped by a signal ends the sweep (`stopping.note_early_stop`)."""
    runs = load_sweep_file(sweep_file) if sweep_file else [[]]
    points = [r + o for r in runs for o in expand_grid(overrides)]
    cfgs = [load_config(*config_files, overrides=p) for p in points]
    claim_run_dir(cfgs[0].train.run_dir, cfgs[0].train.resume, force, run_files)
    stops = early_stops()
    if len(points) > 1 and cfgs[0].train.vmap_sweep:
        if progress:
            log.info(f"[vmapped sweep] {len(points)} points x {cfgs[0].train.vmap_seeds} seed(s) "
                     f"in one program")
        paths = pretrain_many(cfgs, progress=progress, labels=points)
        for point, path in zip(points, paths):
            log.info(f"policy: {path}  ({' '.join(point)})")
        return paths
    paths = []
    for i, (point, cfg) in enumerate(zip(points, cfgs)):
        if len(points) > 1:  # one run per grid point, each in its own folder
            cfg.train.run_dir = f"{cfg.train.run_dir}/run{i:03d}"
            log.info(f"[sweep {i + 1}/{len(points)}] {' '.join(point)}")
        paths.append(pretrain(cfg, progress=progress))
        log.info(f"policy: {paths[-1]}")
        if early_stops() > stops:  # stopped by a signal: the later points do not start
            break
    return paths


def _tensorboard(path) -> Any:
    return SummaryWriter(str(path))
