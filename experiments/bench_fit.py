"""The video fit, clip by clip (`correct.fit_to_video`) against many clips in one batched
kernel (`correct.fit_to_video_many`), on the same degraded clips in the same run.

Each clip (shipped motions, cut to --frames) is degraded with the `default` preset (--copies
copies, each with its own key); its true burst segments are slerp-filled, then fitted to the
degraded video's signals (--signals: the 2D keypoints, the masks' silhouette, or both; for masks
at each --mask-samples count of sampled mask pixels per frame). For each setting and batch size B
the first B degraded clips are fitted one by one and then all at once, each after a compile pass;
reported: the warm seconds of both, their ratio, and the joint error of the fitted frames (both
ways, to show they fit the same). Speed is a GPU question (a single fit's 500 sequential Adam
steps are kernel-launch bound there); on a CPU the table shows only what the batch and the mask
samples cost next to each other in the same run.

    python experiments/bench_fit.py --batches 1,4,16 --out bench_fit.json
    python experiments/bench_fit.py --signals keypoints,masks,both --mask-samples 24,48,96 \\
        --batches 4
"""
from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import pathlib
import sys
import time
from typing import NamedTuple

REPO = pathlib.Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run from a checkout without installing the package
    sys.path.insert(0, str(REPO))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjxrestore.correction import (CorrectConfig, camera_from_clip, fit_to_video,  # noqa: E402
                                   fit_to_video_many, interpolate_segments, segments_from_flags)
from mjxrestore.degrade import degrade, preset  # noqa: E402
from mjxrestore.metrics.pose import mpjpe  # noqa: E402
from mjxrestore.motion.io import load_clip  # noqa: E402
from mjxrestore.motion.kinematics import forward_kinematics  # noqa: E402
from mjxrestore.outputs import atomic_write_text  # noqa: E402

DEFAULT_CLIPS = ("mjxrestore/data/motions/deepmimic/humanoid3d_*.txt,"
                 "mjxrestore/data/motions/cmu/*.bvh")


class Problem(NamedTuple):
    """One degraded clip with bursts: its true burst segments, the slerp fill over them, and the
    degraded video's signals."""

    name: str
    clean: object
    bad: object
    filled: object
    segments: list
    keypoints: np.ndarray
    masks: np.ndarray
    camera: object


def problems(patterns: str, frames: int, seed: int, copies: int) -> list[Problem]:
    """`copies` degraded copies of each clip (their own keys), those with at least one burst."""
    paths = sorted(p for pat in patterns.split(",") for p in glob.glob(str(REPO / pat)))
    out = []
    for i, path in enumerate(paths):
        clean = load_clip(path, fps=30.0, ground_align=True)
        clean = clean.slice(0, min(frames, clean.num_frames))
        for c in range(copies):
            key = jax.random.key(seed * 100000 + c * 1000 + i)
            bad, info = degrade(clean, preset("default"), key)
            segs = segments_from_flags(np.asarray(info["flawed"], bool))
            if segs:
                out.append(Problem(f"{pathlib.Path(path).stem}#{c}", clean, bad,
                                   interpolate_segments(bad, segs), segs,
                                   np.asarray(info["keypoints"]), np.asarray(info["masks"]),
                                   camera_from_clip(bad)))
    return out


def joint_error_mm(a, b, segs) -> float:
    """MPJPE (mm, pelvis-aligned: `metrics.pose.mpjpe`) of a against b on the segments' frames."""
    mask = np.zeros(a.num_frames, bool)
    for s, e in segs:
        mask[s:e] = True
    pa, _ = forward_kinematics(jnp.asarray(a.root_pos), jnp.asarray(a.local_rot))
    pb, _ = forward_kinematics(jnp.asarray(b.root_pos), jnp.asarray(b.local_rot))
    return float(mpjpe(pa, pb, mask))


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready([c.local_rot for c, _ in out])
    return out, time.perf_counter() - t0


def add_problem_args(ap: argparse.ArgumentParser) -> None:
    """The arguments of the degraded-clip set and the batch sizes (bench_fit, bench_regen)."""
    ap.add_argument("--clips", default=DEFAULT_CLIPS, help="comma-separated glob patterns")
    ap.add_argument("--frames", type=int, default=300, help="each clip cut to this many frames")
    ap.add_argument("--batches", default="1,4,16", help="comma-separated batch sizes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--copies", type=int, default=2, help="degraded copies of each clip")
    ap.add_argument("--out", default="", help="JSON file for the rows")


def problems_of(args, who: str) -> list[Problem]:
    probs = problems(args.clips, args.frames, args.seed, args.copies)
    if not probs:
        raise SystemExit(f"{who}: no clip of {args.clips} got a burst")
    return probs


def settings(signals: str, mask_samples: str) -> list[tuple[str, int]]:
    """(signals, mask samples) pairs to run: keypoints once, masks and both at each sample count."""
    out = []
    for sig in signals.split(","):
        if sig not in ("keypoints", "masks", "both"):
            raise SystemExit(f"bench_fit: --signals: expected keypoints, masks or both, "
                             f"got {sig!r}")
        counts = [0] if sig == "keypoints" else [int(n) for n in mask_samples.split(",")]
        out += [(sig, n) for n in counts]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_problem_args(ap)
    ap.add_argument("--signals", default="keypoints",
                    help="comma-separated: keypoints, masks, both")
    ap.add_argument("--mask-samples", default=str(CorrectConfig().fit_mask_samples),
                    help="comma-separated mask pixel sample counts (rows with masks)")
    args = ap.parse_args(argv)
    base = CorrectConfig()
    runs = settings(args.signals, args.mask_samples)
    probs = problems_of(args, "bench_fit")
    device = jax.devices()[0].device_kind
    print(f"bench_fit: {len(probs)} degraded clips with bursts on {device}, {base.fit_steps} Adam "
          "steps", flush=True)
    rows = []
    print("| signals | mask samples | clips | fitted frames | one by one s | batched s | ratio | "
          "compile s (batched) | error mm: filled / one by one / batched |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for sig, n_samples in runs:
        # The signals left out are passed as None; the config only sets the sample count.
        cfg = dataclasses.replace(base, fit_mask_samples=n_samples or base.fit_mask_samples)
        for B in (int(b) for b in args.batches.split(",")):
            if B > len(probs):
                print(f"bench_fit: batch {B} skipped: only {len(probs)} clips", flush=True)
                continue
            sel = probs[:B]
            fills, segs = [p.filled for p in sel], [p.segments for p in sel]
            kps = [p.keypoints if sig != "masks" else None for p in sel]
            masks = [p.masks if sig != "keypoints" else None for p in sel]
            cams = [p.camera for p in sel]

            def one_by_one():
                return [fit_to_video(c, s, k, m, cam, cfg)
                        for c, s, k, m, cam in zip(fills, segs, kps, masks, cams)]

            def batched():
                return fit_to_video_many(fills, segs, kps, masks, cams, cfg)

            one_by_one()  # compiles (one per bucketed length)
            seq, seq_s = timed(one_by_one)
            _, compile_s = timed(batched)
            bat, bat_s = timed(batched)
            err = [float(np.mean([joint_error_mm(out[i][0] if out else fills[i], sel[i].clean,
                                                 segs[i]) for i in range(B)]))
                   for out in (None, seq, bat)]
            row = dict(signals=sig, mask_samples=n_samples, clips=B,
                       fitted_frames=int(sum(e - s for sg in segs for s, e in sg)),
                       one_by_one_s=seq_s, batched_s=bat_s, ratio=seq_s / bat_s,
                       batched_compile_s=compile_s, error_filled_mm=err[0],
                       error_one_by_one_mm=err[1], error_batched_mm=err[2])
            rows.append(row)
            print(f"| {sig} | {n_samples or '-'} | {B} | {row['fitted_frames']} | {seq_s:.2f} | "
                  f"{bat_s:.2f} | {seq_s / bat_s:.1f} | {compile_s:.1f} | "
                  f"{err[0]:.1f} / {err[1]:.1f} / {err[2]:.1f} |", flush=True)
            if args.out:
                atomic_write_text(args.out, json.dumps(dict(
                    device=device, fit_steps=base.fit_steps, frames=args.frames, rows=rows),
                    indent=1))  # a killed call keeps the rows done
    return 0


if __name__ == "__main__":
    sys.exit(main())
