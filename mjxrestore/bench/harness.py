"""The benchmark: clean clips -> video-capture degradation -> restoration stages -> paper table.

For every clip: load it (`motion.io.load_clip` at `fps`, on the floor), degrade it with a preset
(`mjxrestore.degrade`), run each requested stage on the degraded clip with the video signals only
(masks, keypoints, camera: never the flawed-frame flags), and score every row against the clean
clip with `mjxrestore.metrics`. Rows: "clean" (the clean clip scored against itself: the sanity
row, ~0 errors, its own physical metrics), "input" (stage "none", the degraded clip), then one per
further stage. Writes table.md, table.csv, summary.json and clips/<name>.json under `out`.
Physical metrics measure the capsule body proxy, or the SMPL mesh when a SMPL model file is given
(`smpl_model`); the surface is named in every clip record, in summary.json and in the caption.

Every metric is computed by one jitted function on clips padded to a multiple of `bucket` frames
with a validity mask, so clips of different lengths share compiled programs; the padding does not
change any value (every metric takes the mask).
"""

from __future__ import annotations

import json
import logging
import math
import os
import pathlib
import time
import zlib
from collections.abc import Callable, Sequence

import jax
import numpy as np

from mjxrestore import metrics as M
from mjxrestore import stopping
from mjxrestore.bench.stages import resolve_stage
from mjxrestore.bench.table import aggregate, to_csv, to_markdown
from mjxrestore.degrade import degrade as degrade_clip
from mjxrestore.degrade import preset
from mjxrestore.metrics.camera import world_to_camera
from mjxrestore.metrics.physical import SURFACE_CAPSULES, SURFACE_MESH, as_smpl_model, smpl_surface
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.io import detect_format, load_clip
from mjxrestore.motion.kinematics import forward_kinematics
from mjxrestore.outputs import atomic_savez, atomic_write_text

log = logging.getLogger(__name__)

MOTIONS_DIR = pathlib.Path(__file__).resolve().parents[1] / "data" / "motions"
VIDEO_KEYS = ("masks", "keypoints", "cam_K", "cam_R", "cam_t")  # what a stage may see
CLEAN_ROW, INPUT_ROW = "clean", "input"


def degrade_key(seed: int, name: str):
    """The degradation key of a clip: fold_in(key(seed), crc32(name)), so a clip's noise does not
    depend on which other clips run, and every benchmark degrades a clip alike."""
    return jax.random.fold_in(jax.random.key(seed), zlib.crc32(name.encode()) & 0x7FFFFFFF)


def shipped_clips() -> list[str]:
    """Paths of every motion file shipped in mjxrestore/data/motions (DeepMimic and CMU)."""
    out = []
    for p in sorted(MOTIONS_DIR.rglob("*")):
        if p.is_file() and p.suffix.lower() in (".bvh", ".txt", ".json", ".npz"):
            try:
                detect_format(p)
            except ClipError:  # licence and readme files
                continue
            out.append(str(p))
    return out


def row_name(stage: str) -> str:
    return INPUT_ROW if stage == "none" else stage


# --- metrics --------------------------------------------------------------------------------------


def _clip_metrics(pred_root, pred_local, gt_root, gt_local, mask, keypoints, masks, K, Rc, t,
                  vertices=None, surface=None):
    pp, pr = forward_kinematics(pred_root, pred_local)
    gp, gr = forward_kinematics(gt_root, gt_local)
    out = dict(M.world_metrics(pp, gp, mask))
    # PVE on the body-surface points (the capsule proxy's, the same points for both clips: SMPL
    # mesh vertices would need the model for the clean clip too), pelvis-aligned like MPJPE.
    surf_p, surf_g = M.surface_points(pp, pr), M.surface_points(gp, gr)
    out.update(M.camera_metrics(world_to_camera(pp, Rc, t), world_to_camera(gp, Rc, t), mask,
                                world_to_camera(surf_p, Rc, t), world_to_camera(surf_g, Rc, t)))
    uv, _ = M.project_coco(pp, pr, K, Rc, t)
    out["oks"] = M.oks(uv, keypoints, mask)
    out["mps"] = M.mask_pose_similarity(surf_p, masks, K, Rc, t, mask)
    out.update(M.physical_metrics(pp, pr, mask, vertices=vertices, surface=surface))
    imitation = M.imitation_metrics(pp, gp, mask)
    out.update(success=imitation["success"], mpjpe_g=imitation["mpjpe_g"],
               fail_frame=imitation["fail_frame"])
    return out


_clip_metrics_jit = jax.jit(_clip_metrics)


def _pad(x, n: int):
    x = np.asarray(x)
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)], 0) if n > len(x) else x


def evaluate(pred: Clip, clean: Clip, video: dict, bucket: int = 64, smpl_model=None) -> dict:
    """Every metric of `pred` against the clean clip and the video signals, as Python floats.

    Args:
      pred, clean: clips of the same length T.
      video: masks [T, H, W], keypoints [T, 17, 3], cam_K [3, 3], cam_R [T, 3, 3], cam_t [T, 3].
      bucket: pad to a multiple of this many frames (shared compiled programs; no effect on values).
      smpl_model: None (physical metrics on the capsule proxy) or an `SMPLModel` / model file path:
        physical metrics on `pred`'s skinned mesh at its betas (the clean clip's when it has none;
        mean shape when neither has), plus sp_share (`metrics.physical.mesh_physical_metrics`).
    Returns:
      dict: wa_mpjpe, w_mpjpe (mm), rte (%, NaN if the clean root does not move); mpjpe, pa_mpjpe,
      pve (on the body-surface points, pelvis-aligned), accel (camera frame, mm); oks, mps; gp,
      gp_all, gp_rate, float, float_rate, fs, fs_contact, sp, sp_rate; success (1.0: within 0.5 m of the clean clip at every frame, and the stage did
      not report a failure in meta['success']), mpjpe_g, fail_frame.
    """
    T = clean.num_frames
    if pred.num_frames != T:
        raise ValueError(f"evaluate: {pred.name} has {pred.num_frames} frames, the clean clip "
                         f"{clean.name} {T}")
    if bucket < 1:
        raise ValueError(f"evaluate: bucket must be >= 1, got {bucket}")
    n = -(-T // bucket) * bucket
    mask = np.arange(n) < T
    arrays = [_pad(pred.root_pos, n), _pad(pred.local_rot, n), _pad(clean.root_pos, n),
              _pad(clean.local_rot, n), mask, _pad(video["keypoints"], n),
              _pad(video["masks"], n), np.asarray(video["cam_K"]), _pad(video["cam_R"], n),
              _pad(video["cam_t"], n)]
    if smpl_model is not None:
        model = as_smpl_model(smpl_model)
        betas = pred.betas if pred.betas is not None else clean.betas
        betas = None if betas is None else np.asarray(betas)
        arrays += [model.vertices(arrays[1], arrays[0], betas), smpl_surface(model, betas)]
    out = {k: float(v) for k, v in jax.device_get(_clip_metrics_jit(*arrays)).items()}
    out["fail_frame"] = float(min(out["fail_frame"], T))
    if "success" in pred.meta and not float(pred.meta["success"]):
        out["success"] = 0.0
    return out


# --- the run -------------------------------------------------------------------------------------


def json_ready(x):
    """`x` as strict JSON values: string keys, lists for tuples, Python numbers for numpy scalars,
    None for NaN/inf (so that `json.dumps(..., allow_nan=False)` never fails half-way)."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_json(path, obj):
    atomic_write_text(str(path), json.dumps(json_ready(obj), indent=2, allow_nan=False) + "\n")


def log_progress(i: int, n: int, record: dict) -> None:
    """Default progress: one line per clip with its size, time and the input row's key errors."""
    r = record["rows"].get(INPUT_ROW, {})
    extra = (f"; input WA-MPJPE {r['wa_mpjpe']:.1f} mm, OKS {r['oks']:.3f}, FS {r['fs']:.2f} mm/f"
             if r else "")
    log.info(f"[{i}/{n}] {record['clip']}: {record['frames']} frames, "
             f"{record['flawed_share'] * 100:.0f}% flawed{extra} ({record['seconds']:.1f} s)")


def run_benchmark(clips: Sequence[str] | None = None, degrade: str = "default",
                  stages: Sequence[str] = ("none",), out: str = "bench", seed: int = 0,
                  fps: float = 30.0, max_frames: int | None = None, bucket: int = 64,
                  save_clips: bool = False,
                  progress: Callable[[int, int, dict], None] | None = log_progress,
                  smpl_model=None, config=None) -> dict:
    """Run the benchmark and write its files; returns the summary (also in summary.json).

    Args:
      clips: motion files (default: `shipped_clips()`).
      degrade: degradation preset name (clean, mild, default, hard).
      stages: stage names (`bench.stages.STAGES`, "a+b" chains); "none" is the input row.
      out: output folder: table.md, table.csv, summary.json, clips/<name>.json
        (and with `save_clips` clips/<name>/{clean,input,<stage>}.npz + signals.npz).
      seed: each clip's degradation key is fold_in(key(seed), crc32(name)), so a clip's noise does
        not depend on which other clips run.
      fps: clips are resampled to this rate; max_frames: keep only the first frames of each.
      bucket: metric padding (see `evaluate`).
      progress: called as progress(i, n, clip_record) after each clip (None: silent).
      smpl_model: a SMPL / SMPL-H model file path (or `SMPLModel`): physical metrics on each clip's
        skinned mesh instead of the capsule proxy (see `evaluate`); read before any work.
      config: a root `mjxrestore.config.Config` handed to the stages (as info["config"]: the
        adapt settings and policy of `ptm`, the correction settings and model of `mcm`); None =
        each stage's defaults.
    """
    cfg = preset(degrade)
    stages = list(stages)
    if not stages:
        raise ValueError("benchmark: stages must name at least one stage (e.g. none)")
    if len(set(stages)) != len(stages):
        raise ValueError(f"benchmark: stages repeat a name: {stages}")
    fns = {s: resolve_stage(s) for s in stages}  # fail on a bad stage before any work
    paths = list(clips) if clips else shipped_clips()
    if not paths:
        raise ValueError("benchmark: no clips given and none shipped")
    for p in paths:
        if not os.path.exists(p):
            raise FileNotFoundError(f"benchmark: clip {p}: no such file")
    if max_frames is not None and max_frames < 3:
        raise ValueError(f"benchmark: max_frames must be >= 3, got {max_frames}")
    model = None if smpl_model is None else as_smpl_model(smpl_model)
    surface = SURFACE_CAPSULES if model is None else SURFACE_MESH
    out = pathlib.Path(out)
    rows = [CLEAN_ROW] + [row_name(s) for s in stages]
    per_row = {r: [] for r in rows}
    names, records = set(), []
    try:
        for i, path in enumerate(paths, 1):
            start = time.perf_counter()
            clean = load_clip(path, fps=fps, ground_align=True)
            if max_frames is not None and clean.num_frames > max_frames:
                clean = clean.slice(0, max_frames)
            if clean.num_frames < 3:
                raise ClipError(f"{path}: benchmark needs >= 3 frames at {fps:g} fps, got "
                                f"{clean.num_frames}")
            name, k = clean.name, 2
            while name in names:
                name, k = f"{clean.name}-{k}", k + 1
            names.add(name)
            rng = degrade_key(seed, name)
            bad, info = degrade_clip(clean, cfg, rng)
            video = {k: np.asarray(v)
                     for k, v in jax.device_get({k: info[k] for k in VIDEO_KEYS}).items()}
            outputs = {CLEAN_ROW: clean}
            for s in stages:
                stopping.check(f"benchmark: stopped before stage {s} of clip {name}")
                outputs[row_name(s)] = fns[s](bad, dict(video, config=config))
            record = dict(clip=name, source=path, frames=clean.num_frames, fps=clean.fps,
                          degrade=degrade, seed=seed, surface=surface,
                          flawed_share=float(np.mean(np.asarray(info["flawed"]))),
                          rows={r: evaluate(c, clean, video, bucket, model)
                                for r, c in outputs.items()})
            for r in rows:
                per_row[r].append(record["rows"][r])
            if save_clips:
                folder = out / "clips" / name
                for r, c in outputs.items():
                    c.save(str(folder / f"{r}.npz"))
                atomic_savez(str(folder / "signals.npz"),
                             dict(video, flawed=np.asarray(info["flawed"]),
                                  contact=np.asarray(info["contact"]), fps=np.float64(clean.fps)))
            record["seconds"] = time.perf_counter() - start
            _write_json(out / "clips" / f"{name}.json", record)
            records.append(record)
            if progress is not None:
                progress(i, len(paths), record)
    except stopping.Stopped as e:  # Ctrl-C / SIGTERM: the clips done are in clips/<name>.json
        raise stopping.Stopped(e.signum, f"{e}: kept clips/<name>.json of the {len(records)} "
                               f"clip(s) done in {out}; the table (table.md, table.csv, "
                               f"summary.json) needs a whole run: run the same command with "
                               f"--force") from None
    table = {r: aggregate(per_row[r]) for r in rows}
    caption = (f"mjxrestore benchmark: {len(records)} clip(s) at {fps:g} fps, degrade preset "
               f"'{degrade}', seed {seed}. Errors against the clean clips; 'clean' is the "
               f"clean clip against itself. Physical metrics on the "
               + ("capsule body proxy." if model is None else
                  f"SMPL mesh of {os.path.basename(model.source)}."))
    summary = dict(config=dict(clips=paths, degrade=degrade, stages=stages, seed=seed, fps=fps,
                               max_frames=max_frames, bucket=bucket, surface=surface,
                               smpl_model=None if model is None else model.source),
                   clips=[r["clip"] for r in records], rows=table)
    atomic_write_text(str(out / "table.md"), to_markdown(table, caption))
    atomic_write_text(str(out / "table.csv"), to_csv(table))
    _write_json(out / "summary.json", summary)
    return summary
