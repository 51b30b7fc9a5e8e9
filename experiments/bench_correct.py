"""Motion correction (MCM) benchmark: flawed-frame detection, correction quality against the slerp
baseline and under the condition ablation (masks, keypoints, neither), and DDIM step count against
time and quality.

Every clip is loaded at the in-betweener's fps (30) on the floor and degraded with a preset
(`mjxrestore.degrade`) under the key of the benchmark harness, fold_in(key(seed), crc32(name)), so a
clip and seed give the same degraded clip and video signals (masks, COCO-17 keypoints, camera) as
`mjxrestore benchmark`. The degradation's ground truth (the frames of flawed-frame bursts and their
kinds) is used only for scoring. Per clip and seed:

 1. Detection (`correction.detect`) from keypoints only (OKS), masks only, and both: frame precision
    and recall against the burst frames, of each signal's raw flags and of the final segments
    (dilated, merged); recall by burst kind and on the 2D-visible burst frames (a COCO-17
    keypoint moved, against the burst-free degraded clip, by more than --visible-frac of the
    person's image height: a root jump along the camera ray changes nothing in the image); bursts
    hit (half of their frames flagged), false segments (no burst frame in them) and the false
    alarm rate of the same signals on the burst-free degraded clip (jitter, drift, skating only).
 2. Correction, on two sets of segments: `detected` (both signals, what the `mcm` benchmark stage
    runs: `correct_with_report`) and `oracle` (the ground-truth bursts: the in-betweener alone).
    Rows: none (the degraded clip), interpolate (the slerp baseline, `method=interpolate`),
    interpolate_fit (the slerp fill fitted to the 2D keypoints: `correction.fit`),
    interpolate_fit_masks and interpolate_fit_both (fitted to the masks alone, and to masks and
    keypoints: what `correct` does after `method=interpolate` when both are given), diffusion
    (the in-betweener with every video signal it takes: masks and keypoints; the fit off),
    diffusion_fit (that output fitted to the keypoints), guarded and guarded_fit (each regenerated
    segment kept only where the video prefers it to the slerp fill, `correction.guard`), the
    condition ablation on the same segments, keyframes and noise — diffusion_masks (masks only),
    diffusion_keypoints (keypoints only), diffusion_nocond (neither: every frame gets the
    learned null features that training's inbetween.mask_dropout / kp_dropout teach; earlier
    runs called this row diffusion_nomask) — of which a model has the rows it can take, and
    burst_free (the degraded clip without its bursts: what a perfect repair of the bursts alone
    would score, jitter and drift left in). Scored on the frames of the segments against the clean
    clip: MPJPE (pelvis-aligned, mm), MPJPE_g (no alignment, mm; sees root jumps), OKS against the
    2D detections and MPS (share of body-surface points inside the mask), frame-weighted, by
    segment length (--length-edges), for segments touching a clip end, for all segments, and over
    the whole clip (blending may touch frames next to a segment).
 3. DDIM steps (--ddim-steps): the oracle segments regenerated one by one with each step count:
    seconds per segment (sampling, decoding and blending; median and mean), steady-state sampler
    seconds per window, jit compile seconds (reported apart, measured once per step count on one
    window before any timed call), and MPJPE.
 4. Training time from a `train-inbetween` log (--train-log: its stdout, or JSON lines with `step`
    and `seconds`).

JSON (bench_correct.json) and a Markdown summary (bench_correct.md) are rewritten after every clip,
so a run cut off by --minutes or a time limit keeps what it measured.

  # GPU (PYTHONPATH=repo): stops starting clips after 2.5 minutes
  python experiments/bench_correct.py --model runs/ib/model --seeds 0,1 --minutes 2.5 \\
      --train-log runs/ib/train.log
  # detection and the slerp baseline only (no model yet)
  python experiments/bench_correct.py --model none --seeds 0,1
  # overrides of the correct config, the sampler and the degradation
  python experiments/bench_correct.py --model runs/ib/model correct.oks_threshold=0.4 \\
      inbetween.guidance_scale=2.0 degrade.w_root_jump=0
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import math
import os
import pathlib
import re
import sys
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run from a checkout without installing the package
    sys.path.insert(0, str(REPO))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjxrestore.correction import (CorrectConfig, camera_from_clip,  # noqa: E402
                                   correct_with_report, crop_masks, detect,
                                   interpolate_segments, regenerate, segments_from_flags)
from mjxrestore.correction.fit import fit_to_video  # noqa: E402
from mjxrestore.correction.guard import choose_segments  # noqa: E402
from mjxrestore.correction.inbetween import (DEFAULT_MODEL_DIR, MODEL_CONFIG,  # noqa: E402
                                             InbetweenModel, border_frames, sample_windows)
from mjxrestore.correction.keypoints2d import FEATURE_DIM  # noqa: E402
from mjxrestore.correction.masks import view_directions  # noqa: E402
from mjxrestore.degrade import BURST_KINDS, degrade, preset  # noqa: E402
from mjxrestore.motion.clip_set import held_out_paths  # noqa: E402
from mjxrestore.bench.harness import degrade_key, json_ready  # noqa: E402
from mjxrestore.metrics import keypoints as KP  # noqa: E402
from mjxrestore.metrics.body import surface_points  # noqa: E402
from mjxrestore.metrics.pose import per_frame_error  # noqa: E402
from mjxrestore.motion.io import load_clip  # noqa: E402
from mjxrestore.motion.kinematics import forward_kinematics  # noqa: E402
from mjxrestore.outputs import atomic_write_text  # noqa: E402

DEFAULT_CLIPS = ("mjxrestore/data/motions/deepmimic/humanoid3d_*.txt",
                 "mjxrestore/data/motions/cmu/*.bvh")
SIGNALS = ("oks", "mask", "both")
SOURCES = ("detected", "oracle")
# diffusion: every video signal the model takes; then the condition ablation on the same segments,
# keyframes and noise: masks only, keypoints only, neither (rows a model cannot take are absent).
ABLATIONS = ("diffusion_masks", "diffusion_keypoints", "diffusion_nocond")
# *_fit: that row's output with its repaired frames fitted to the 2D keypoints (`correction.fit`).
# interpolate_fit_masks / _both: the slerp fill fitted to the masks alone / to masks and keypoints
# (the fit's silhouette term, `fit_mask_weight`): the video condition's ablation for the fit.
# guarded / guarded_fit: each of the in-betweener's segments kept only where the video prefers it
# to the slerp fill (`correction.guard`, what `correct` does with a model), and that fitted.
METHODS = (("none", "interpolate", "interpolate_fit", "interpolate_fit_masks",
            "interpolate_fit_both", "diffusion", "diffusion_fit", "guarded", "guarded_fit")
           + ABLATIONS + ("burst_free",))
# In-betweener fields that only change sampling, so they may be overridden on a trained model.
SAMPLING_FIELDS = ("sampler", "ddim_steps", "guidance_scale", "num_samples")
ALL, END, CLIP = "all", "clip_end", "whole_clip"
PAD = 64  # clips are padded to a multiple of this many frames for the metrics (shared compiles)


# --- inputs ---------------------------------------------------------------------------------------


def find_clips(patterns: str) -> list[str]:
    """Files matching comma-separated globs (relative to the working directory, else the repo)."""
    files = []
    for p in (s.strip() for s in patterns.split(",") if s.strip()):
        hits = sorted(glob.glob(p)) or sorted(glob.glob(str(REPO / p)))
        if not hits:
            raise FileNotFoundError(f"--clips: no file matches {p!r}")
        files.extend(h for h in hits if h not in files)
    return files


def load_model(arg: str | None, ccfg: CorrectConfig):
    """The in-betweener of `--model` (a model folder or a training run holding `model/`), of
    correct.model_path, or the shipped default; None for `--model none`."""
    if arg is not None and arg.lower() == "none":
        return None
    path = pathlib.Path(arg or ccfg.model_path or DEFAULT_MODEL_DIR)
    if (path / "model" / MODEL_CONFIG).is_file():
        path = path / "model"
    if not (path / MODEL_CONFIG).is_file():
        raise FileNotFoundError(
            f"bench_correct: no in-betweener model at {path} (expected {MODEL_CONFIG} and "
            "params/); train one with `python -m mjxrestore train-inbetween out_dir=runs/ib` and "
            "pass --model runs/ib/model, or --model none for detection and interpolation only")
    return InbetweenModel.load(path)


def check_held_out(net: InbetweenModel, paths) -> None:
    """Refuse a held-out evaluation of clips the model trained on: each clip's file stem must be
    in the model's `inbetween.holdout` (its saved config)."""
    stems = [pathlib.Path(p).stem for p in paths]
    trained_on = [s for s in stems if s not in net.config.holdout]
    if trained_on:
        raise ValueError(f"--held-out: the model trained on {trained_on} (its inbetween.holdout "
                         f"is {list(net.config.holdout)}); train one without them: "
                         f"train-inbetween \"inbetween.holdout={[str(s) for s in stems]}\"")


def parse_overrides(overrides):
    """(CorrectConfig, {sampling field: value}, {degrade field: value}) from `correct.*`,
    `inbetween.*` and `degrade.*` key=value items; the first two are validated by the config
    schema of train-inbetween (configs/inbetween.yaml), the last by `degrade_config`."""
    keys, config_items, degrade_items = [], [], {}
    for item in overrides:
        key, _, value = (p.strip() for p in item.partition("="))
        section, _, field = key.partition(".")
        if "=" not in item or section not in ("correct", "inbetween", "degrade") or not field:
            raise ValueError(f"override {item!r}: expected correct.<field>=value, "
                             "inbetween.<field>=value or degrade.<field>=value")
        if section == "inbetween" and field not in SAMPLING_FIELDS:
            raise ValueError(f"override {item!r}: a trained model's inbetween.{field} is fixed; "
                             f"only {', '.join(SAMPLING_FIELDS)} change sampling")
        if section == "degrade":
            degrade_items[field] = value
        else:
            keys.append((section, field))
            config_items.append(item)
    if not config_items:
        return CorrectConfig(), {}, degrade_items
    from mjxrestore.config import load_config
    from mjxrestore.correction.train import InbetweenRunConfig

    run = load_config("inbetween", overrides=config_items, schema=InbetweenRunConfig)
    sampling = {f: getattr(run.inbetween, f) for s, f in keys if s == "inbetween"}
    return run.correct, sampling, degrade_items


def degrade_config(name: str, changes: dict):
    """The degradation preset `name` with fields replaced by `changes` ({field: text})."""
    cfg = preset(name)
    typed = {}
    for field, text in changes.items():
        if not hasattr(cfg, field):
            names = ", ".join(f.name for f in dataclasses.fields(cfg))
            raise ValueError(f"override degrade.{field}: DegradeConfig has no field {field!r} "
                             f"(fields: {names})")
        kind = int if isinstance(getattr(cfg, field), int) else float
        try:
            typed[field] = kind(text)
        except ValueError:
            raise ValueError(f"override degrade.{field}={text}: expected {kind.__name__}") from None
    return cfg.replace(**typed)


def parse_train_log(path: str) -> dict:
    """Training time from a `train-inbetween` stdout log ("step N: k=v ... seconds=S" lines) or
    JSON lines with `step` and `seconds`. A resumed run restarts its clock: each restart begins a
    new part, and the wall time is the sum of the parts."""
    text = pathlib.Path(path).read_text()
    steps, info = [], {}
    for line in text.splitlines():
        line = line.strip()
        m = re.match(r"step (\d+): (.*)$", line)
        if m:
            terms = dict(kv.split("=", 1) for kv in m.group(2).split() if "=" in kv)
            try:
                steps.append((int(m.group(1)), {k: float(v) for k, v in terms.items()}))
            except ValueError:
                continue
        elif line.startswith("{"):
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and "step" in rec and "seconds" in rec:
                steps.append((int(rec["step"]), {k: float(v) for k, v in rec.items()
                                                 if isinstance(v, (int, float))}))
        m = re.match(r"train-inbetween: (\d+) clips, (\d+) frames .* (\d+) steps of (\d+) windows "
                     r"x (\d+) frames on (.+)$", line)
        if m:
            info.update(clips=int(m.group(1)), frames=int(m.group(2)),
                        planned_steps=int(m.group(3)), batch_size=int(m.group(4)),
                        window=int(m.group(5)), device=m.group(6))
    steps = [(s, t) for s, t in steps if "seconds" in t]
    if not steps:
        raise ValueError(f"{path}: field 'step': no training step lines with seconds= (expected "
                         "the stdout of `mjxrestore train-inbetween` or JSON lines with step and "
                         "seconds)")
    parts = [[steps[0]]]
    for rec in steps[1:]:
        if rec[1]["seconds"] < parts[-1][-1][1]["seconds"] or rec[0] <= parts[-1][-1][0]:
            parts.append([rec])
        else:
            parts[-1].append(rec)
    wall = sum(p[-1][1]["seconds"] for p in parts)
    # Steady rate: between the first and last logged step of each part (skips the compile).
    d_steps = sum(p[-1][0] - p[0][0] for p in parts)
    d_time = sum(p[-1][1]["seconds"] - p[0][1]["seconds"] for p in parts)
    out = dict(info, path=str(path), steps=steps[-1][0], parts=len(parts), wall_s=wall,
               first_step_s=parts[0][0][1]["seconds"],
               steps_per_s=d_steps / d_time if d_time > 0 else None,
               loss_first=steps[0][1].get("total"), loss_last=steps[-1][1].get("total"))
    if out["steps_per_s"] and "batch_size" in info:
        out["windows_per_s"] = out["steps_per_s"] * info["batch_size"]
    return out


# --- per-frame metrics ----------------------------------------------------------------------------


@jax.jit
def _frame_metrics(root, local, gt_root, gt_local, keypoints, masks, K, Rc, t):
    pp, pr = forward_kinematics(root, local)
    gp, _ = forward_kinematics(gt_root, gt_local)
    uv, _ = KP.project_coco(pp, pr, K, Rc, t)
    oks, has = KP.oks_per_frame(uv, keypoints)
    return dict(mpjpe=1000.0 * per_frame_error(pp, gp, 0),
                mpjpe_g=1000.0 * per_frame_error(pp, gp, None), oks=oks, has_kp=has,
                mps=KP.mask_share_per_frame(surface_points(pp, pr), masks, K, Rc, t), uv=uv)


def _pad(x, n):
    x = np.asarray(x)
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)], 0) if n > len(x) else x


def frame_metrics(clip, clean, video) -> dict:
    """Per-frame arrays [T] of `clip` against the clean clip and the video signals: mpjpe (pelvis
    aligned, mm), mpjpe_g (mm), oks, has_kp (visible keypoints), mps; uv [T, 17, 2] projected
    COCO-17 keypoints."""
    T = clean.num_frames
    n = -(-T // PAD) * PAD
    out = _frame_metrics(_pad(clip.root_pos, n), _pad(clip.local_rot, n), _pad(clean.root_pos, n),
                         _pad(clean.local_rot, n), _pad(video["keypoints"], n),
                         _pad(video["masks"], n), video["cam_K"], _pad(video["cam_R"], n),
                         _pad(video["cam_t"], n))
    return {k: np.asarray(v)[:T] for k, v in jax.device_get(out).items()}


def visible_frames(uv_bad, uv_free, frac: float) -> np.ndarray:
    """[T] bool: some COCO-17 keypoint of the bursty projection [T, 17, 2] lies more than `frac`
    of the person's image height (burst-free keypoints) from its burst-free place."""
    shift = np.linalg.norm(uv_bad - uv_free, axis=-1).max(-1)
    height = uv_free[..., 1].max(-1) - uv_free[..., 1].min(-1)
    return shift > frac * np.maximum(height, 1.0)


# --- detection ------------------------------------------------------------------------------------


def detection_counts(det, flawed, kinds, visible) -> dict:
    """Counts (summable over clips) of one detection against the burst frames [T]."""
    f, r = det.flags, det.oks_flags | det.mask_flags
    bursts = segments_from_flags(flawed)
    out = dict(frames=int(len(f)), flawed=int(flawed.sum()), flagged=int(f.sum()),
               tp=int((f & flawed).sum()), raw_flagged=int(r.sum()),
               raw_tp=int((r & flawed).sum()), visible=int(visible.sum()),
               visible_tp=int((f & visible).sum()), bursts=len(bursts),
               bursts_hit=sum(int(f[s:e].mean() >= 0.5) for s, e in bursts),
               segments=len(det.segments),
               false_segments=sum(int(not flawed[s:e].any()) for s, e in det.segments))
    for k, name in enumerate(BURST_KINDS):
        sel = kinds == k
        out[f"kind_{name}"] = int(sel.sum())
        out[f"kind_{name}_tp"] = int((f & sel).sum())
    return out


def _ratio(a, b):
    return a / b if b else None


def detection_summary(c: dict) -> dict:
    out = dict(precision=_ratio(c["tp"], c["flagged"]), recall=_ratio(c["tp"], c["flawed"]),
               raw_precision=_ratio(c["raw_tp"], c["raw_flagged"]),
               raw_recall=_ratio(c["raw_tp"], c["flawed"]),
               visible_recall=_ratio(c["visible_tp"], c["visible"]),
               burst_recall=_ratio(c["bursts_hit"], c["bursts"]),
               false_segment_share=_ratio(c["false_segments"], c["segments"]),
               flawed_share=_ratio(c["flawed"], c["frames"]),
               flagged_share=_ratio(c["flagged"], c["frames"]),
               visible_share_of_flawed=_ratio(c["visible"], c["flawed"]),
               burst_free_false_alarm=_ratio(c["burst_free_flagged"], c["frames"]))
    p, r = out["precision"], out["recall"]
    out["f1"] = 2 * p * r / (p + r) if p and r else None
    out["recall_by_kind"] = {k: _ratio(c[f"kind_{k}_tp"], c[f"kind_{k}"]) for k in BURST_KINDS}
    out["seconds_per_frame"] = _ratio(c["seconds"], c["frames"]) if "seconds" in c else None
    return out


# --- correction scores ----------------------------------------------------------------------------


def length_buckets(edges) -> list[tuple[str, int, int]]:
    """[(label, lo, hi)] inclusive frame-length ranges split at `edges` (10 -> 1-10, 11+)."""
    out, lo = [], 1
    for e in edges:
        out.append((f"{lo}-{e}", lo, e))
        lo = e + 1
    out.append((f"{lo}+", lo, 1 << 30))
    return out


def _empty_score():
    return dict(segments=0, frames=0, mpjpe=0.0, mpjpe_g=0.0, mps=0.0, oks=0.0, oks_frames=0)


def _add(score, m, sel, segments):
    score["segments"] += segments
    score["frames"] += int(sel.sum())
    for k in ("mpjpe", "mpjpe_g", "mps"):
        score[k] += float(m[k][sel].sum())
    kp = sel & m["has_kp"]
    score["oks"] += float(m["oks"][kp].sum())
    score["oks_frames"] += int(kp.sum())


def segment_scores(m, segments, T, buckets) -> dict:
    """Summable scores of per-frame metrics `m` on the frames of `segments`, per bucket."""
    out = {}
    groups = {label: [] for label, _, _ in buckets}
    groups[ALL], groups[END] = list(segments), []
    for s, e in segments:
        for label, lo, hi in buckets:
            if lo <= e - s <= hi:
                groups[label].append((s, e))
        if s == 0 or e == T:
            groups[END].append((s, e))
    for label, segs in groups.items():
        sel = np.zeros(T, bool)
        for s, e in segs:
            sel[s:e] = True
        out[label] = _empty_score()
        _add(out[label], m, sel, len(segs))
    out[CLIP] = _empty_score()
    _add(out[CLIP], m, np.ones(T, bool), len(segments))
    return out


def score_summary(s: dict) -> dict:
    n = s["frames"]
    return dict(segments=s["segments"], frames=n, mpjpe=_ratio(s["mpjpe"], n),
                mpjpe_g=_ratio(s["mpjpe_g"], n), mps=_ratio(s["mps"], n),
                oks=_ratio(s["oks"], s["oks_frames"]))


def merge(acc: dict, new: dict):
    """Add the numbers of nested dict `new` into `acc` (same structure; missing keys created)."""
    for k, v in new.items():
        if isinstance(v, dict):
            merge(acc.setdefault(k, {}), v)
        else:
            acc[k] = acc.get(k, 0) + v


# --- the in-betweener -----------------------------------------------------------------------------


def warm_sampler(model: InbetweenModel, repeats: int = 3) -> dict:
    """Compile `sample_windows` for the model's config on one window of the shapes `regenerate`
    uses (batch 1), then time it: compile seconds (first call minus a steady call) and steady
    seconds per window (best of `repeats`)."""
    c = model.config
    W, S = c.window, c.mask_size
    known = np.zeros((1, W), bool)
    known[0, : W // 4] = known[0, -W // 4:] = True
    rot = np.zeros((1, W, 24, 4), np.float32)
    rot[..., 0] = 1.0
    args = (c, model.params, jnp.asarray(model.mean), jnp.asarray(model.std),
            jnp.asarray(np.zeros((1, W, 3), np.float32)), jnp.asarray(rot), jnp.asarray(known),
            jnp.asarray(np.zeros((1, W, S, S), np.float32)), jnp.asarray(np.ones((1, W), bool)),
            jnp.asarray(np.tile(np.float32([1, 0, 0]), (1, W, 1))),
            jnp.asarray(np.zeros((1, W, FEATURE_DIM), np.float32)),
            jnp.asarray(np.ones((1, W), bool)),
            jax.random.fold_in(jax.random.key(0), 0))
    t0 = time.perf_counter()
    jax.block_until_ready(sample_windows(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(sample_windows(*args))
        best = min(best, time.perf_counter() - t0)
    return dict(compile_s=max(first - best, 0.0), first_call_s=first, sampler_s_per_window=best)


def regenerate_each(clip, segments, model, crops, has, view, ccfg, rng, keypoints=None):
    """`regenerate` called once per segment (each seeing the segments before it already
    regenerated, as one call does), with key fold_in(rng, i): (clip, seconds per segment)."""
    seconds = []
    for i, seg in enumerate(segments):
        t0 = time.perf_counter()
        clip = regenerate(clip, [seg], model, crops, has, view, ccfg, jax.random.fold_in(rng, i),
                          keypoints=keypoints)
        jax.block_until_ready(clip.local_rot)
        seconds.append(time.perf_counter() - t0)
    return clip, seconds


def param_count(params) -> int:
    return int(sum(np.size(x) for x in jax.tree_util.tree_leaves(params)))


# --- one clip and seed ----------------------------------------------------------------------------


def run_unit(clean, name, seed, dcfg, ccfg, net, sweep, args, buckets) -> dict:
    """Every measurement of one clip and seed, as summable counts (see `summarise`)."""
    start = time.perf_counter()
    T = clean.num_frames
    fit_cfg, ccfg = ccfg, dataclasses.replace(ccfg, fit_keypoints=False,
                                              fit_mask_weight=0.0)  # fits: own rows
    key = degrade_key(seed, name)
    bad, info = degrade(clean, dcfg, key)
    free, _ = degrade(clean, dcfg.replace(burst_rate=0.0), key)  # same streams, no bursts
    info = jax.device_get(info)
    video = {k: np.asarray(info[k]) for k in ("masks", "keypoints", "cam_K", "cam_R", "cam_t")}
    flawed, kinds = np.asarray(info["flawed"], bool), np.asarray(info["burst_kind"])
    cam = camera_from_clip(bad)
    k_sample = jax.random.fold_in(key, 1)
    m_bad, m_free = frame_metrics(bad, clean, video), frame_metrics(free, clean, video)
    visible = visible_frames(m_bad["uv"], m_free["uv"], args.visible_frac)

    rec = dict(clip=name, seed=seed, frames=T, flawed_frames=int(flawed.sum()), detection={},
               correction={}, ddim={}, notes=[])
    signals = dict(oks=dict(keypoints=video["keypoints"]), mask=dict(masks=video["masks"]),
                   both=dict(masks=video["masks"], keypoints=video["keypoints"]))
    dets, seconds = {}, {}
    for sig in ("oks", "mask"):
        t0 = time.perf_counter()
        dets[sig] = detect(bad, camera=cam, config=ccfg, **signals[sig])
        seconds[sig] = time.perf_counter() - t0
    out_detected = None
    t0 = time.perf_counter()
    if net is not None:  # the full `correct` path: detection from both signals, then the model
        # (unguarded: the guarded rows are made from it below, with the same samples)
        out_detected, report = correct_with_report(bad, masks=video["masks"],
                                                   keypoints=video["keypoints"], model=net,
                                                   config=dataclasses.replace(ccfg, guard=False),
                                                   rng=k_sample)
        jax.block_until_ready(out_detected.local_rot)
        rec["correct_s"] = time.perf_counter() - t0
        dets["both"] = report.detection
        if report.method == "none":
            rec["notes"].append(f"correct: {report.reason}")
    else:
        dets["both"] = detect(bad, camera=cam, config=ccfg, **signals["both"])
    seconds["both"] = time.perf_counter() - t0
    for sig in SIGNALS:
        c = rec["detection"][sig] = detection_counts(dets[sig], flawed, kinds, visible)
        if sig != "both" or net is None:
            c["seconds"] = seconds[sig]
        # False alarms of the continuous flaws alone: the same signals on the burst-free clip.
        c["burst_free_flagged"] = int(detect(free, camera=cam, config=ccfg,
                                             **signals[sig]).flags.sum())

    detected = dets["both"].segments
    if detected == [(0, T)]:  # `correct` leaves such a clip unchanged: no clean context
        detected = []
    oracle = segments_from_flags(flawed)
    crops = has = kp = None
    if net is not None and net.config.use_masks:
        crops, has = crop_masks(video["masks"], net.config.mask_size, net.config.mask_margin)
    if net is not None and net.config.use_keypoints:
        kp = video["keypoints"]
    view = np.asarray(view_directions(cam.R))
    # The condition ablation: (crops, has, keypoints) of each row the model can take.
    ablations = {}
    if net is not None:
        if net.config.use_keypoints and net.config.use_masks:
            ablations["diffusion_masks"] = (crops, has, None)
        if net.config.use_keypoints:
            ablations["diffusion_keypoints"] = (None, None, kp)
        ablations["diffusion_nocond"] = (None, None, None)
    def fitted(out, segs, signals="keypoints"):
        if not (fit_cfg.fit_keypoints and fit_cfg.fit_steps > 0):
            return None
        if signals != "keypoints" and not fit_cfg.fit_mask_weight > 0:
            return None
        t0 = time.perf_counter()
        kp_in = video["keypoints"] if signals != "masks" else None
        masks_in = video["masks"] if signals != "keypoints" else None
        out, _ = fit_to_video(out, segs, kp_in, masks_in, cam, fit_cfg)
        rec.setdefault(f"fit_s_{signals}" if signals != "keypoints" else "fit_s",
                       []).append(time.perf_counter() - t0)
        return frame_metrics(out, clean, video)

    for source, segs in (("detected", detected), ("oracle", oracle)):
        interp = interpolate_segments(bad, segs)
        outputs = {"none": m_bad, "burst_free": m_free,
                   "interpolate": frame_metrics(interp, clean, video),
                   "interpolate_fit": fitted(interp, segs) if segs else m_bad,
                   "interpolate_fit_masks": fitted(interp, segs, "masks") if segs else m_bad,
                   "interpolate_fit_both": fitted(interp, segs, "both") if segs else m_bad}
        if net is not None and segs:
            if source == "detected":
                diff = out_detected
                for row, (c_a, h_a, k_a) in ablations.items():
                    outputs[row] = frame_metrics(regenerate(bad, segs, net, c_a, h_a, view, ccfg,
                                                            k_sample, keypoints=k_a), clean, video)
            else:
                # The ablation first: untimed, it also compiles the eager (un-jitted) blending ops
                # for these segment lengths, which would otherwise land in the first timed count.
                for row, (c_a, h_a, k_a) in ablations.items():
                    out_a, _ = regenerate_each(bad, segs, net, c_a, h_a, view, ccfg, k_sample,
                                               keypoints=k_a)
                    outputs[row] = frame_metrics(out_a, clean, video)
                sel = flawed  # the oracle segments are the burst frames
                for n, model_n in sweep.items():
                    out_n, secs = regenerate_each(bad, segs, model_n, crops, has, view, ccfg,
                                                  k_sample, keypoints=kp)
                    m_n = frame_metrics(out_n, clean, video)
                    rec["ddim"][str(n)] = dict(segments=len(segs), frames=int(sel.sum()),
                                               seconds=float(sum(secs)), segment_seconds=secs,
                                               mpjpe=float(m_n["mpjpe"][sel].sum()),
                                               mpjpe_g=float(m_n["mpjpe_g"][sel].sum()))
                    if n == net.config.ddim_steps:
                        diff, m_diff = out_n, m_n
            outputs["diffusion"] = (frame_metrics(diff, clean, video) if source == "detected"
                                    else m_diff)
            outputs["diffusion_fit"] = fitted(diff, segs)
            guarded, picked = choose_segments(interp, diff, segs, border_frames(net.config, ccfg),
                                              video["masks"], video["keypoints"], cam, ccfg)
            outputs["guarded"] = frame_metrics(guarded, clean, video)
            outputs["guarded_fit"] = fitted(guarded, segs)
            rec.setdefault("guard", {})[source] = {
                "segments": len(picked), "kept": sum(p.method == "diffusion" for p in picked),
                "kept_frames": int(sum(p.end - p.start for p in picked
                                       if p.method == "diffusion"))}
        elif net is not None:  # nothing to correct: every row is the degraded clip
            for row in ("diffusion", "diffusion_fit", "guarded", "guarded_fit") + tuple(ablations):
                outputs[row] = m_bad
        outputs = {k: v for k, v in outputs.items() if v is not None}  # fit off: no fit rows
        rec["correction"][source] = {meth: segment_scores(m, segs, T, buckets)
                                     for meth, m in outputs.items()}
    rec["seconds"] = time.perf_counter() - start
    return rec


# --- summary and report ---------------------------------------------------------------------------


def summarise(units, warm, net) -> dict:
    acc: dict = {}
    for u in units:
        merge(acc, {"detection": u["detection"], "correction": u["correction"]})
    out = dict(units=len(units), frames=sum(u["frames"] for u in units),
               flawed_frames=sum(u["flawed_frames"] for u in units))
    out["detection"] = {s: detection_summary(c) for s, c in acc.get("detection", {}).items()}
    out["correction"] = {src: {meth: {b: score_summary(s) for b, s in buckets.items()}
                               for meth, buckets in methods.items()}
                         for src, methods in acc.get("correction", {}).items()}
    if net is not None:
        ddim = {}
        for n, w in warm.items():
            recs = [u["ddim"][str(n)] for u in units if str(n) in u["ddim"]]
            secs = [s for r in recs for s in r["segment_seconds"]]
            frames = sum(r["frames"] for r in recs)
            ddim[str(n)] = dict(w, segments=len(secs), frames=frames,
                                s_per_segment_median=float(np.median(secs)) if secs else None,
                                s_per_segment_mean=float(np.mean(secs)) if secs else None,
                                s_per_frame=_ratio(sum(secs), frames),
                                mpjpe=_ratio(sum(r["mpjpe"] for r in recs), frames),
                                mpjpe_g=_ratio(sum(r["mpjpe_g"] for r in recs), frames))
        out["ddim"] = ddim
        cs = [u["correct_s"] for u in units if "correct_s" in u]
        out["correct_s_per_clip_mean"] = float(np.mean(cs)) if cs else None
    fs = [s for u in units for s in u.get("fit_s", [])]
    out["fit_s_median"] = float(np.median(fs)) if fs else None
    return out


def _f(v, fmt="{:.1f}"):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def to_markdown(result: dict) -> str:
    s, cfg = result["summary"], result["config"]
    lines = [f"# MCM benchmark ({cfg['device']})", "",
             f"{s['units']} clip-seed run(s), {s['frames']} frames, "
             f"{s['flawed_frames']} in bursts; degrade preset `{cfg['degrade']}`, seeds "
             f"{cfg['seeds']}; model `{cfg['model'] or 'none'}`.", "",
             "## Detection of burst frames", "",
             "| signal | precision | recall | F1 | raw precision | raw recall | 2D-visible recall "
             "| bursts hit | false segments | false alarms burst-free | "
             + " | ".join(f"recall {k}" for k in BURST_KINDS) + " |",
             "|---" * (10 + len(BURST_KINDS)) + "|"]
    pct = "{:.0%}"
    for sig, d in s["detection"].items():
        lines.append(f"| {sig} | {_f(d['precision'], pct)} | {_f(d['recall'], pct)} | "
                     f"{_f(d['f1'], '{:.2f}')} | {_f(d['raw_precision'], pct)} | "
                     f"{_f(d['raw_recall'], pct)} | {_f(d['visible_recall'], pct)} | "
                     f"{_f(d['burst_recall'], pct)} | {_f(d['false_segment_share'], pct)} | "
                     f"{_f(d['burst_free_false_alarm'], pct)} | "
                     + " | ".join(_f(d["recall_by_kind"][k], pct) for k in BURST_KINDS) + " |")
    for src, methods in s["correction"].items():
        lines += ["", f"## Correction on {src} segments (frames of the segments; whole clip last)",
                  "", "| method | bucket | segments | frames | MPJPE mm | MPJPE_g mm | OKS | MPS |",
                  "|---|---|---|---|---|---|---|---|"]
        for meth in METHODS:
            for b, v in methods.get(meth, {}).items():
                if v["frames"] or b == ALL:
                    lines.append(f"| {meth} | {b} | {v['segments']} | {v['frames']} | "
                                 f"{_f(v['mpjpe'])} | {_f(v['mpjpe_g'])} | "
                                 f"{_f(v['oks'], '{:.3f}')} | {_f(v['mps'], '{:.3f}')} |")
    if s.get("ddim"):
        lines += ["", "## DDIM steps (oracle segments, one `regenerate` call per segment)", "",
                  "| steps | compile s | sampler s/window | s/segment median | s/segment mean | "
                  "segments | MPJPE mm | MPJPE_g mm |", "|---|---|---|---|---|---|---|---|"]
        for n, d in s["ddim"].items():
            lines.append(f"| {n} | {_f(d['compile_s'])} | {_f(d['sampler_s_per_window'], '{:.4f}')}"
                         f" | {_f(d['s_per_segment_median'], '{:.4f}')} | "
                         f"{_f(d['s_per_segment_mean'], '{:.4f}')} | {d['segments']} | "
                         f"{_f(d['mpjpe'])} | {_f(d['mpjpe_g'])} |")
    if s.get("correct_s_per_clip_mean") is not None:
        lines += ["", f"`correct()` (detection + regeneration) per clip: "
                      f"{s['correct_s_per_clip_mean']:.2f} s on average."]
    if s.get("fit_s_median") is not None:
        lines += ["", f"Keypoint fit (`correction.fit`, the *_fit rows) per clip: "
                      f"{s['fit_s_median']:.2f} s median (first calls include its compile)."]
    if result.get("training"):
        t = result["training"]
        lines += ["", "## Training", "", f"{t['steps']} steps in {_f(t['wall_s'])} s "
                  f"({t['parts']} part(s)); steady {_f(t['steps_per_s'], '{:.2f}')} steps/s"
                  + (f", {t['windows_per_s']:.0f} windows/s" if t.get("windows_per_s") else "")
                  + f"; first step after {_f(t['first_step_s'])} s; loss "
                  f"{_f(t['loss_first'], '{:.4g}')} -> {_f(t['loss_last'], '{:.4g}')}"
                  + (f" on {t['device']}" if t.get("device") else "") + "."]
    return "\n".join(lines) + "\n"


def write(out_dir: pathlib.Path, result: dict):
    atomic_write_text(str(out_dir / "bench_correct.json"),
                      json.dumps(json_ready(result), indent=1, allow_nan=False) + "\n")
    atomic_write_text(str(out_dir / "bench_correct.md"), to_markdown(result))


# --- main -----------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", default=None, help="in-betweener model folder (or a training run "
                    "holding model/); default: correct.model_path or the shipped model; 'none': "
                    "detection and interpolation only")
    ap.add_argument("--clips", default=",".join(DEFAULT_CLIPS), help="comma-separated globs")
    ap.add_argument("--held-out", action="store_true",
                    help="evaluate on the shipped held-out split (motion.clip_set.HELD_OUT_SPLIT) instead "
                    "of --clips; a model must have been trained without them "
                    "(train-inbetween inbetween.holdout=[...] lists them in its config)")
    ap.add_argument("--degrade", default="default", help="degradation preset: mild, default, hard")
    ap.add_argument("--seeds", default="0", help="comma-separated degradation seeds")
    ap.add_argument("--max-clips", type=int, default=None)
    ap.add_argument("--max-frames", type=int, default=None, help="keep the first frames of a clip")
    ap.add_argument("--ddim-steps", default="5,10,20,50",
                    help="DDIM step counts of the speed/quality sweep (the model's own count is "
                    "always added: the diffusion rows use it)")
    ap.add_argument("--length-edges", default="10", help="segment-length bucket edges (frames)")
    ap.add_argument("--visible-frac", type=float, default=0.1,
                    help="2D-visible burst frame: a keypoint moved by more than this share of "
                    "the person's image height")
    ap.add_argument("--minutes", type=float, default=0.0,
                    help="stop starting new clips after this many minutes (0: no limit)")
    ap.add_argument("--train-log", default=None, help="train-inbetween stdout log (or JSON lines "
                    "with step and seconds) to report training time from")
    ap.add_argument("--out", default=os.environ.get("OUT", "."),
                    help="folder for bench_correct.json and bench_correct.md")
    ap.add_argument("overrides", nargs="*", help="correct.<field>=value, inbetween.{sampler,"
                    "ddim_steps,guidance_scale}=value, degrade.<field>=value (DegradeConfig)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    try:
        ccfg, sampling, degrade_changes = parse_overrides(args.overrides)
        net = load_model(args.model, ccfg)
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        edges = sorted(int(e) for e in args.length_edges.split(",") if e.strip())
        steps = sorted({int(n) for n in args.ddim_steps.split(",") if n.strip()})
        dcfg = degrade_config(args.degrade, degrade_changes)
        paths = (held_out_paths() if args.held_out else find_clips(args.clips))[: args.max_clips]
        if args.held_out and net is not None:
            check_held_out(net, paths)
        training = parse_train_log(args.train_log) if args.train_log else None
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    if not seeds or any(e < 1 for e in edges) or any(n < 1 for n in steps):
        ap.error("--seeds must name a seed; --length-edges and --ddim-steps must be >= 1")
    if args.max_frames is not None and args.max_frames < 3:
        ap.error(f"--max-frames must be >= 3, got {args.max_frames}")
    sweep, warm = {}, {}
    if net is not None:
        try:
            mc = net.config.replace(**sampling)
        except ValueError as e:
            ap.error(str(e))
        net = dataclasses.replace(net, config=mc)
        if mc.sampler != "ddim":  # DDPM runs every timestep: no step counts to sweep
            steps = []
        for n in sorted(set(steps) | {mc.ddim_steps}):
            if n > mc.num_timesteps:
                ap.error(f"--ddim-steps: {n} is more than the model's {mc.num_timesteps} "
                         "diffusion timesteps")
            sweep[n] = net if n == mc.ddim_steps else dataclasses.replace(
                net, config=mc.replace(ddim_steps=n))
    fps = net.config.fps if net is not None else 30.0
    out_dir = pathlib.Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}"
    result = dict(config=dict(device=device, jax=jax.__version__, model=None, clips=paths,
                              held_out=args.held_out,
                              degrade=args.degrade, seeds=seeds, max_frames=args.max_frames,
                              fps=fps, length_edges=edges, visible_frac=args.visible_frac,
                              ddim_steps=sorted(sweep), minutes=args.minutes,
                              overrides=list(args.overrides),
                              compilation_cache=os.environ.get("JAX_COMPILATION_CACHE_DIR"),
                              correct=dataclasses.asdict(ccfg),
                              degrade_config=dataclasses.asdict(dcfg)),
                  training=training, units=[], summary={})
    if net is not None:
        result["config"]["model"] = str(args.model or ccfg.model_path or DEFAULT_MODEL_DIR)
        result["model"] = dict(config=net.config.to_dict(), parameters=param_count(net.params))
        takes = [n for n, on in (("masks", net.config.use_masks),
                                 ("keypoints", net.config.use_keypoints)) if on]
        result["notes"] = [f"the model takes {' and '.join(takes) or 'no video signal'}: the "
                           "diffusion rows use " + (" and ".join(takes) or "none") + "; the "
                           "ablation rows it cannot take are absent"]
        print(f"model: {param_count(net.params):,} parameters, window {net.config.window}, "
              f"{net.config.sampler} {net.config.ddim_steps} steps", flush=True)
        for n, model_n in sweep.items():
            warm[n] = warm_sampler(model_n)
            print(f"ddim {n:>3}: compile {warm[n]['compile_s']:.1f} s, "
                  f"{warm[n]['sampler_s_per_window'] * 1e3:.1f} ms/window", flush=True)
    clips, names = [], set()
    for p in paths:
        c = load_clip(p, fps=fps, ground_align=True)
        if args.max_frames is not None and c.num_frames > args.max_frames:
            c = c.slice(0, args.max_frames)
        name, k = c.name, 2
        while name in names:
            name, k = f"{c.name}-{k}", k + 1
        names.add(name)
        clips.append((name, c))
    buckets = length_buckets(edges)
    print(f"{device}, jax {jax.__version__}: {len(clips)} clip(s) x {len(seeds)} seed(s), "
          f"preset {args.degrade}", flush=True)
    print(f"{'clip':28} {'seed':>4} {'T':>5} {'flawed':>6} {'P':>5} {'R':>5} "
          f"{'none':>7} {'interp':>7} {'diff':>7} {'nocond':>7} {'s':>6}   (MPJPE mm, detected)",
          flush=True)
    budget = args.minutes * 60.0 if args.minutes > 0 else float("inf")
    stopped = None
    for seed in seeds:
        for name, clean in clips:
            if time.perf_counter() - t_start > budget:
                stopped = f"--minutes {args.minutes:g} reached before {name} seed {seed}"
                break
            rec = run_unit(clean, name, seed, dcfg, ccfg, net, sweep, args, buckets)
            result["units"].append(rec)
            result["summary"] = summarise(result["units"], warm, net)
            result["stopped"] = stopped
            result["wall_s"] = time.perf_counter() - t_start
            write(out_dir, result)
            d = detection_summary(rec["detection"]["both"])
            row = {m: score_summary(v[ALL])["mpjpe"]
                   for m, v in rec["correction"]["detected"].items()}
            print(f"{name[:28]:28} {seed:>4} {rec['frames']:>5} {rec['flawed_frames']:>6} "
                  f"{_f(d['precision'], '{:.2f}'):>5} {_f(d['recall'], '{:.2f}'):>5} "
                  + " ".join(f"{_f(row.get(m)):>7}" for m in
                             ("none", "interpolate", "diffusion", "diffusion_nocond"))
                  + f" {rec['seconds']:>6.1f}", flush=True)
        if stopped:
            break
    result["stopped"] = stopped
    result["wall_s"] = time.perf_counter() - t_start
    result["summary"] = summarise(result["units"], warm, net)
    write(out_dir, result)
    print(to_markdown(result), flush=True)
    if stopped:
        print(f"stopped: {stopped}", flush=True)
    print(f"wrote {out_dir / 'bench_correct.json'} and {out_dir / 'bench_correct.md'} "
          f"({result['wall_s']:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
