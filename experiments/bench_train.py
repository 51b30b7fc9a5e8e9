"""Training throughput against env-only throughput at the same batch.

For each env count: env steps/s of the training program itself (`Trainer.compile`: the full jitted
PPO+AMP iteration, rollout + GAE + PPO epochs + discriminator, chained over iterations), beside env
steps/s of its rollout alone (policy forward + env steps, the same `unroll_length`, every output
kept) from the trained state; their ratio is the share of time not spent learning. The run fails
if the iterations left the policy unchanged (a benchmark whose outputs nobody reads can have its
learning step removed by XLA: the first version of this script timed exactly that).
Prints a table and writes JSON.

  python experiments/bench_train.py --batches 4096,8192,16384 --impl warp

Scale (`--library-hours H`): the same figures for two libraries in one run, the 34-clip shipped
library (the 17 shipped clips and their mirrors) and one of H hours built from it (`scaled_clips`:
copies played 0.8-1.25x as fast, at random headings and floor positions, until they hold H hours;
AMASS is about 40 h), each with its build time (augmentation apart), its size on the device, and
the cost of the library reads one env step makes for every env (`sampling_cost`: start draws and
interpolated frames, timed alone), also as a share of the training step:

  python experiments/bench_train.py --library-hours 40 --batches 8192 --impl warp
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp

import numpy as np

from mjxrestore.config import load_config
from mjxrestore.motion.augment import time_scale
from mjxrestore.motion.clip_set import load_training_clips
from mjxrestore.motion.library import FIELDS, sample, sample_clip_ids, sample_times
from mjxrestore.motion.processing import transform_world
from mjxrestore.outputs import atomic_write_text
from mjxrestore.rl.run import build, training_library


def timed(compiled, state, repeats: int):
    """Seconds per call of `compiled` (state -> (state, ...)), chained the way training chains
    iterations: each call takes the previous one's state (its buffers may be donated). The first
    call is a warm-up. Every output is waited for, so XLA cannot drop work nobody reads."""
    state, out = compiled(state)
    jax.block_until_ready((state, out))
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, out = compiled(state)
    jax.block_until_ready((state, out))
    return (time.perf_counter() - t0) / repeats, state


def compile_timed(fn, *args):
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def max_change(a, b) -> float:
    return max(float(jnp.max(jnp.abs(x - y))) for x, y in
               zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def scaled_clips(base, hours: float, seed: int = 0) -> list:
    """Copies of the clips `base` until they hold `hours` of motion (the last round cut short
    there): each played `augment.time_scale` 0.8-1.25x as fast, turned to a random heading and
    moved up to 5 m on the floor (`processing.transform_world`). The turn and the move change
    nothing the policy observes (`motion.augment`), but every copy's frames are distinct data,
    as a corpus of that size's would be. Deterministic in `seed`."""
    rng = np.random.default_rng(seed)
    out, total, target = [], 0.0, 3600.0 * float(hours)
    while total < target:
        for c in base:
            if total >= target:
                break
            yaw = rng.uniform(-np.pi, np.pi)
            rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0],
                            [0.0, 0.0, 1.0]])
            shift = np.append(rng.uniform(-5.0, 5.0, 2), 0.0)
            copy = transform_world(time_scale(c, rng.uniform(0.8, 1.25)), rot, shift)
            out.append(copy.replace(meta={"name": f"{c.name}_{len(out)}"}))
            total += copy.duration
    return out


def sampling_cost(lib, num_envs: int, reads: int, dt: float, steps: int = 20,
                  repeats: int = 3) -> float:
    """Seconds per env step of the library reads `num_envs` envs make: a clip and start time drawn
    for each (auto-reset draws them every step and keeps them where an episode ended) and
    `reads` interpolated frames `dt` apart (the step's next and current reference, the future
    frames observed after the step and after a reset, the reset's state, the AMP window). Timed as
    one jitted scan of `steps` steps with fresh draws each, the library an argument (as in
    training), every frame summed so nothing is left out."""

    @jax.jit
    def run(lib, keys):
        def one(acc, key):
            k_id, k_t = jax.random.split(key)
            ids = sample_clip_ids(lib, k_id, (num_envs,))
            t = sample_times(lib, k_t, ids)[:, None] + dt * jnp.arange(reads, dtype=jnp.float32)
            f = sample(lib, jnp.broadcast_to(ids[:, None], t.shape), t)
            return acc + sum(jnp.sum(x) for x in f), None

        return jax.lax.scan(one, jnp.zeros((), jnp.float32), keys)[0]

    keys = jax.random.split(jax.random.PRNGKey(0), steps)
    jax.block_until_ready(run(lib, keys))
    best = float("inf")
    for r in range(repeats):
        keys = jax.random.split(jax.random.PRNGKey(r + 1), steps)
        t0 = time.perf_counter()
        jax.block_until_ready(run(lib, keys))
        best = min(best, time.perf_counter() - t0)
    return best / steps


def libraries(args, cfg):
    """(name, clips, library, build facts) of the libraries to measure, each built when its turn
    comes (the one before it freed): the config's (`train.mirror=false` unless overridden)
    without `--library-hours`; else the one of that many hours first (a call cut short keeps
    the figure that matters), then the 34-clip shipped library it is built from. The library
    kinematics program is compiled before the builds are timed."""
    shipped = load_training_clips(dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, clips=[], holdout=[], time_scales=[], mirror=True)))
    jax.block_until_ready(training_library(cfg, shipped[:1]))  # compiles the kinematics
    names = (f"{args.library_hours:g} h", "shipped") if args.library_hours else ("config",)
    for name in names:
        t0 = time.perf_counter()
        clips = {"shipped": lambda: shipped, "config": lambda: load_training_clips(cfg)}.get(
            name, lambda: scaled_clips(shipped, args.library_hours))()
        augment_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        lib = jax.block_until_ready(training_library(cfg, clips))
        build_s = time.perf_counter() - t0
        padded = padded_layout_bytes(lib)
        print(f"library {name}: {len(clips)} clips, {lib.num_frames:,} frames, "
              f"{lib.nbytes / 2 ** 20:,.1f} MiB ({padded / 2 ** 20:,.1f} MiB padded to the longest "
              f"clip), loaded/augmented in {augment_s:.1f} s, built in {build_s:.1f} s",
              flush=True)
        yield name, clips, lib, {"clips_s": augment_s, "build_s": build_s}
        del clips, lib


def padded_layout_bytes(lib) -> int:
    """Bytes the library would take padded to its longest clip ([N, max_length, ...] per field,
    the layout before it went flat)."""
    per_frame = sum(int(np.prod(getattr(lib, k).shape[1:])) * getattr(lib, k).dtype.itemsize
                    for k in FIELDS)
    return lib.num_clips * lib.max_length * per_frame + lib.nbytes - lib.num_frames * per_frame


def device_bytes():
    """(bytes in use, peak bytes of the process so far) on the first device, None where the
    backend does not say (CPU)."""
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("bytes_in_use"), stats.get("peak_bytes_in_use")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batches", default="4096,8192,16384")
    ap.add_argument("--impl", default="auto")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls after one warm-up")
    ap.add_argument("--library-hours", type=float, default=0.0,
                    help="also measure a library of this many hours beside the 34-clip shipped "
                         "one (0: the config's library alone)")
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--out", default=os.path.join(os.environ.get("OUT", "."), "bench_train.json"))
    args = ap.parse_args()
    rows = []
    base = load_config(overrides=[f"env.impl={args.impl}", "train.mirror=false", *args.overrides])
    print(f"{'library':>10} {'clips':>6} {'hours':>6} {'lib MiB':>8} {'build s':>7} {'envs':>6} "
          f"{'sample us/step':>14} {'sample %':>8} {'train steps/s':>14} {'rollout steps/s':>16} "
          f"{'train/rollout':>13} {'learning %':>10} {'compile s':>9}", flush=True)
    for (name, clips, lib, facts), n in ((x, int(b)) for x in libraries(args, base)
                                         for b in args.batches.split(",")):
        cfg = load_config(overrides=[f"env.num_envs={n}", f"env.impl={args.impl}",
                                     "train.mirror=false", *args.overrides])
        trainer, _ = build(cfg, clips, lib=lib)
        steps = n * cfg.ppo.unroll_length
        # The frames one env step reads (`sampling_cost`): next and current reference, future
        # frames after the step and after a reset, the reset state, the AMP window.
        reads = 3 + 2 * cfg.env.future_frames + (cfg.amp.num_frames if cfg.amp.enabled else 0)
        sample_s = sampling_cost(trainer.replicated_env_params().lib, n, reads,
                                 1.0 / cfg.env.control_hz)
        # The training program itself (`Trainer.compile`: env params as arguments, the state's
        # buffers donated), chained over iterations.
        state = trainer.init_placed(jax.random.PRNGKey(0))
        before = jax.tree_util.tree_map(jnp.copy, state.params.policy)
        it, compile_s = compile_timed(trainer.compile(state), state)
        it_s, state = timed(it, state, args.repeats)
        changed = max_change(before, state.params.policy)
        if not changed > 0.0:
            raise SystemExit(f"bench_train: {args.repeats + 1} iterations at {n} envs left the "
                             "policy unchanged: the learning step did not run")
        # Its rollout alone from the trained state: the same policy forward and env steps,
        # every output (env state, AMP history, trajectory) kept.
        ep = trainer.replicated_env_params()

        def rollout(ep, s):
            rng, key = jax.random.split(s.rng)
            env_state, amp_hist, traj = trainer.rollout(s, key, ep)
            return s._replace(env_state=env_state, amp_hist=amp_hist, rng=rng), traj

        roll, roll_compile_s = compile_timed(jax.jit(rollout, donate_argnums=(1,)), ep, state)
        roll_s, state = timed(lambda s: roll(ep, s), state, args.repeats)
        r = {"library": name, "clips": lib.num_clips,
             "hours": float(np.sum(np.asarray(lib.durations()))) / 3600.0,
             "library_frames": lib.num_frames, "library_bytes": lib.nbytes,
             "padded_layout_bytes": padded_layout_bytes(lib),
             "library_build_s": facts["build_s"], "clips_s": facts["clips_s"],
             "sample_s_per_step": sample_s, "sample_reads_per_env": reads,
             "sample_share": sample_s * cfg.ppo.unroll_length / it_s,
             "device_bytes_in_use": device_bytes()[0], "peak_device_bytes": device_bytes()[1],
             "num_envs": n, "train_steps_per_s": steps / it_s,
             "rollout_steps_per_s": steps / roll_s,
             "train_over_rollout": roll_s / it_s, "learning_share": 1.0 - roll_s / it_s,
             "iteration_s": it_s, "rollout_s": roll_s, "compile_s": compile_s,
             "rollout_compile_s": roll_compile_s, "policy_change": changed,
             "repeats": args.repeats, "device": jax.devices()[0].device_kind,
             "impl": trainer.env_params.static.impl, "unroll_length": cfg.ppo.unroll_length,
             "num_minibatches": cfg.ppo.num_minibatches, "num_epochs": cfg.ppo.num_epochs,
             "overrides": args.overrides}
        rows.append(r)
        print(f"{name:>10} {r['clips']:>6} {r['hours']:>6.2f} {lib.nbytes / 2 ** 20:>8,.1f} "
              f"{facts['build_s']:>7.1f} {n:>6} {1e6 * sample_s:>14,.0f} "
              f"{100 * r['sample_share']:>8.2f} "
              f"{r['train_steps_per_s']:>14,.0f} {r['rollout_steps_per_s']:>16,.0f} "
              f"{r['train_over_rollout']:>13.2f} {100 * r['learning_share']:>10.1f} "
              f"{compile_s:>9.1f}", flush=True)
        atomic_write_text(args.out, json.dumps(rows, indent=2))  # a killed call keeps the rows


if __name__ == "__main__":
    main()
