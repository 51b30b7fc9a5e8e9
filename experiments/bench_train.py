"""Training throughput against env-only throughput at the same batch.

For each env count: env steps/s of the full jitted PPO+AMP iteration (rollout + GAE + PPO epochs +
discriminator), beside env steps/s of the rollout alone (policy forward + env step, the same
`unroll_length`) from the same state; their ratio is the share of time not spent learning.
Prints a table and writes JSON.

  python experiments/bench_train.py --batches 4096,8192,16384 --impl warp
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

from mjxrestore.config import load_config
from mjxrestore.motion.clip import atomic_write_text
from mjxrestore.rl.run import build


def timed(fn, *args, repeats=3):
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(*args)
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batches", default="4096,8192,16384")
    ap.add_argument("--impl", default="auto")
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--out", default=os.path.join(os.environ.get("OUT", "."), "bench_train.json"))
    args = ap.parse_args()
    rows = []
    print(f"{'envs':>6} {'train steps/s':>14} {'rollout steps/s':>16} {'train/rollout':>13} "
          f"{'compile s':>9}", flush=True)
    for n in (int(b) for b in args.batches.split(",")):
        cfg = load_config(overrides=[f"env.num_envs={n}", f"env.impl={args.impl}",
                                     "train.mirror=false", *args.overrides])
        trainer, _ = build(cfg)
        state = trainer.init_placed(jax.random.PRNGKey(0))
        steps = n * cfg.ppo.unroll_length
        rollout = jax.jit(lambda s, k: trainer.rollout(s, k)[2].reward.sum())
        _, roll_s = timed(rollout, state, jax.random.PRNGKey(1))
        it = jax.jit(lambda s: trainer.iteration(s)[1]["reward/total"])
        compile_s, it_s = timed(it, state)
        r = {"num_envs": n, "train_steps_per_s": steps / it_s, "rollout_steps_per_s": steps / roll_s,
             "train_over_rollout": roll_s / it_s, "compile_s": compile_s,
             "device": jax.devices()[0].device_kind, "impl": trainer.env_params.static.impl,
             "unroll_length": cfg.ppo.unroll_length}
        rows.append(r)
        print(f"{n:>6} {r['train_steps_per_s']:>14,.0f} {r['rollout_steps_per_s']:>16,.0f} "
              f"{r['train_over_rollout']:>13.2f} {compile_s:>9.1f}", flush=True)
        atomic_write_text(args.out, json.dumps(rows, indent=2))  # a killed call keeps the rows


if __name__ == "__main__":
    main()
