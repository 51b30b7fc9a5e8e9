"""The in-betweener's regeneration, clip by clip (`correct.regenerate`) against many clips at once
(`correct.regenerate_many`: the k-th piece of every clip in one batched sampler call), on the same
degraded clips in the same run.

The clips are bench_fit's (shipped motions cut to --frames, degraded with the `default` preset,
--copies copies each); their true burst segments are regenerated from the degraded video's masks
and keypoints. For each batch size B the first B clips are regenerated one by one and then all
at once, each after a compile pass; reported: sampler calls, warm seconds of both, their ratio,
and the joint error of the regenerated frames (both ways: the batch gives each clip what it gets
alone). Speed is a GPU question (one window per sampler call leaves a GPU idle); on a CPU the
table shows what the batch costs.

    python experiments/bench_regen.py --batches 1,4,16 --out bench_regen.json
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "experiments"):  # run from a checkout without installing the package
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from bench_fit import add_problem_args, joint_error_mm, problems_of  # noqa: E402
from mjxrestore.correction import (CorrectConfig, InbetweenModel, crop_masks,  # noqa: E402
                                   regenerate, regenerate_many)
from mjxrestore.correction.inbetween import DEFAULT_MODEL_DIR, piece_length  # noqa: E402
from mjxrestore.correction.masks import view_directions  # noqa: E402
from mjxrestore.outputs import atomic_write_text  # noqa: E402


def conditions(probs, net: InbetweenModel):
    """(crops, has_mask, view, keypoints) lists, one entry per problem, as `regenerate` takes."""
    crops, has, views = [], [], []
    for p in probs:
        c, h = crop_masks(p.masks, net.config.mask_size, net.config.mask_margin)
        crops.append(c)
        has.append(h)
        views.append(np.asarray(view_directions(p.camera.R)))
    return crops, has, views, [p.keypoints for p in probs]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready([c.local_rot for c in out])
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(DEFAULT_MODEL_DIR), help="in-betweener model folder")
    add_problem_args(ap)
    args = ap.parse_args(argv)
    cfg = CorrectConfig()
    net = InbetweenModel.load(args.model)
    probs = problems_of(args, "bench_regen")
    device = jax.devices()[0].device_kind
    mc = net.config
    print(f"bench_regen: {len(probs)} degraded clips with bursts on {device}; model window "
          f"{mc.window}, DDIM {mc.ddim_steps} steps, {mc.num_samples} sample(s)", flush=True)
    rows = []
    print("| clips | segments | windows | sampler calls: one by one / batched | one by one s | "
          "batched s | ratio | compile s (batched) | error mm: one by one / batched |\n"
          "|---|---|---|---|---|---|---|---|---|")
    key = jax.random.key(args.seed)
    for B in (int(b) for b in args.batches.split(",")):
        if B > len(probs):
            print(f"bench_regen: batch {B} skipped: only {len(probs)} clips", flush=True)
            continue
        sel = probs[:B]
        bads, segs = [p.bad for p in sel], [p.segments for p in sel]
        crops, has, views, kps = conditions(sel, net)
        calls = {"seq": 0, "bat": 0}

        def one_by_one():
            return [regenerate(c, s, net, cr, h, v, cfg, key, k)
                    for c, s, cr, h, v, k in zip(bads, segs, crops, has, views, kps)]

        def batched():
            return regenerate_many(bads, segs, net, crops, has, views, cfg, key, kps)

        one_by_one()  # compiles (B = 1)
        seq, seq_s = timed(one_by_one)
        _, compile_s = timed(batched)
        bat, bat_s = timed(batched)
        pieces = [_pieces(c.num_frames, s, mc, cfg) for c, s in zip(bads, segs)]
        calls["seq"], calls["bat"] = sum(pieces), max(pieces)
        err = [float(np.mean([joint_error_mm(out[i], sel[i].clean, segs[i]) for i in range(B)]))
               for out in (seq, bat)]
        row = dict(clips=B, segments=sum(len(s) for s in segs), windows=calls["seq"],
                   calls_one_by_one=calls["seq"], calls_batched=calls["bat"], one_by_one_s=seq_s,
                   batched_s=bat_s, ratio=seq_s / bat_s, batched_compile_s=compile_s,
                   error_one_by_one_mm=err[0], error_batched_mm=err[1])
        rows.append(row)
        print(f"| {B} | {row['segments']} | {row['windows']} | {calls['seq']} / {calls['bat']} | "
              f"{seq_s:.2f} | {bat_s:.2f} | {seq_s / bat_s:.1f} | {compile_s:.1f} | "
              f"{err[0]:.1f} / {err[1]:.1f} |", flush=True)
    if args.out:
        atomic_write_text(args.out, json.dumps(dict(
            device=device, model=args.model, ddim_steps=mc.ddim_steps, frames=args.frames,
            rows=rows), indent=1))
    return 0


def _pieces(T: int, segments, mc, cfg: CorrectConfig) -> int:
    """How many windows `regenerate` samples for one clip (its sampler calls alone)."""
    piece = piece_length(mc, cfg)
    return sum(0 if (s == 0 or e == T) and cfg.end_mode == "hold" else -(-(e - s) // piece)
               for s, e in segments)


if __name__ == "__main__":
    sys.exit(main())
