"""How much does a trained in-betweener use its video condition?

Evaluates the training loss of a model on the same windows, noise levels and noise with every
condition signal given (masks and keypoints) and with each dropped, on the model's training clips
and on held-out clips. A model that reads the video has a lower loss with it; equal figures mean
the network predicts from the keyframes alone (seen on 2026-12-17: within ~2 % on training clips,
nothing on a held-out clip). Quality only; the figures do not depend on the card.

    CMU=mjxrestore/data/motions/cmu
    python experiments/probe_condition.py --model runs/ib_fk100/model \
        --train "mjxrestore/data/motions/deepmimic/humanoid3d_*.txt,$CMU/01_03.bvh" \
        --held-out $CMU/01_01.bvh --batches 8 --out runs/probe_fk100.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import jax
import numpy as np

from mjxrestore.correction.inbetween import DEFAULT_MODEL_DIR, InbetweenModel
from mjxrestore.correction.train import eval_loss, load_training_clips, make_train_data

# name -> (mask_dropout, kp_dropout) with cond_dropout 0: the mask and keypoint conditions each
# given to every sample (0) or dropped from every sample (1).
CONDITIONS = {"masks + keypoints": (0.0, 0.0), "masks only": (0.0, 1.0),
              "keypoints only": (1.0, 0.0), "none": (1.0, 1.0)}


def probe(model: InbetweenModel, clips, batches: int, batch_size: int, seed: int) -> dict:
    """Mean loss terms per condition over `batches` batches (the same batches for every row)."""
    base = dataclasses.replace(model.config, batch_size=batch_size, cond_dropout=0.0)
    data = make_train_data(clips, base.fps, base.window)
    rows = {}
    for name, (drop_mask, drop_kp) in CONDITIONS.items():
        if drop_mask == 0.0 and not base.use_masks or drop_kp == 0.0 and not base.use_keypoints:
            continue
        cfg = dataclasses.replace(base, mask_dropout=drop_mask, kp_dropout=drop_kp)
        sums: dict[str, float] = {}
        for b in range(batches):
            terms = eval_loss(cfg, model.params, data, model.mean, model.std,
                              jax.random.key(seed * 1000 + b))
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v) / batches
        rows[name] = sums
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(DEFAULT_MODEL_DIR))
    ap.add_argument("--train", required=True, help="comma-separated clip patterns (training set)")
    ap.add_argument("--held-out", default="", help="comma-separated clip patterns (held out)")
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="", help="JSON file for the table")
    args = ap.parse_args(argv)
    model = InbetweenModel.load(args.model)
    cfg = model.config
    sets = {"training clips": args.train, "held-out clips": args.held_out}
    result = {"model": args.model, "batches": args.batches, "batch_size": args.batch_size,
              "sets": {}}
    print("| clips | condition | total | fk | diffusion terms |\n|---|---|---|---|---|")
    for label, patterns in sets.items():
        if not patterns:
            continue
        clips = load_training_clips(patterns.split(","), cfg.fps, cfg.mirror, (1.0,))
        rows = probe(model, clips, args.batches, args.batch_size, args.seed)
        result["sets"][label] = rows
        for name, t in rows.items():
            rest = " ".join(f"{k}={v:.4g}" for k, v in t.items() if k not in ("total", "fk"))
            print(f"| {label} | {name} | {t['total']:.4f} | {t.get('fk', np.nan):.5f} | {rest} |",
                  flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
