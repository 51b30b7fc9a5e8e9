"""MCM, the paper's motion correction module: find the frames of a clip that disagree with the
video (OKS of projected keypoints, share of body points inside the human mask) and repair them:
slerp across the gap by default, or the mask-conditioned diffusion in-betweener, whose segments
are kept only where they agree with the video better than slerp (`guard`); the repaired frames
are then fitted to the video (`fit.fit_to_video`: the pose takes the 2D keypoints' shape and
fills the masks).

  correct(clip, masks=None, keypoints=None, camera=None, model=None) -> Clip  (also
    `mjxrestore.correct`)
  correct_with_report(...) -> (Clip, Report)     the same, with the detection and what was done
  correct_many(clips, masks, keypoints, cameras, ...) -> [Clip]    many clips, fits batched
  detect(clip, masks, keypoints, camera, config) -> Detection
  fit_to_video(clip, frames, keypoints, masks, camera, config) -> (Clip, info)  (_many: batched)
  InbetweenModel.load(path), train.train_inbetween_main(overrides)
"""

from __future__ import annotations

import logging
import os
import warnings
from typing import NamedTuple

import numpy as np

from mjxrestore.correction.config import CorrectConfig, InbetweenConfig
from mjxrestore.correction.detect import Detection, detect, segments_from_flags
from mjxrestore.correction.fit import (fit_keypoints, fit_keypoints_many, fit_to_video,
                                   fit_to_video_many)
from mjxrestore.correction.guard import SegmentChoice, choose_segments
from mjxrestore.correction.inbetween import (DEFAULT_MODEL_DIR, InbetweenModel, border_frames,
                                             interpolate_segments, regenerate, regenerate_many)
from mjxrestore.correction.inputs import (Camera, camera_from_clip, load_camera, load_keypoints,
                                          load_masks)
from mjxrestore.correction.masks import crop_masks, view_directions

log = logging.getLogger(__name__)


class Report(NamedTuple):
    """What `correct` did: the detection, the method used, a reason when nothing changed, the
    keypoint fit's info (`fit_keypoints`; None when it did not run) and, with the in-betweener,
    the guard's choice for each segment (`guard.SegmentChoice`: the fill kept and why)."""

    detection: Detection | None
    method: str
    reason: str
    fit: dict | None = None
    segments: tuple = ()


def _resolve_model(model, cfg: CorrectConfig) -> InbetweenModel:
    if isinstance(model, InbetweenModel):
        return model
    path = model if model is not None else (cfg.model_path or DEFAULT_MODEL_DIR)
    if not os.path.isdir(path):
        raise FileNotFoundError(
            f"correct: no in-betweener model at {path}; train one with `mjxrestore "
            "train-inbetween` (mjxrestore.correction.train.train_inbetween_main) and pass "
            "model=<run>/model, or use "
            "config=CorrectConfig(method='interpolate') for the slerp baseline")
    return InbetweenModel.load(path)


class _Checked(NamedTuple):
    """One clip after detection: what `correct_many_with_report` repairs and fits."""

    clip: object
    report: Report
    masks: np.ndarray | None
    keypoints: np.ndarray | None
    camera: Camera | None


def _method(model, cfg: CorrectConfig) -> str:
    """The repair method: a model passed in, or a configured model path, selects the
    in-betweener; otherwise `cfg.method`."""
    return "diffusion" if model is not None or cfg.model_path else cfg.method


def _check(clip, masks, keypoints, camera, cfg: CorrectConfig, method: str) -> _Checked:
    """Load one clip's video signals and detect its flawed frames; Report.method is "none" (with
    the reason) when there is nothing to repair, else the method that will repair it."""
    if masks is None and keypoints is None:
        reason = "neither masks nor keypoints given: nothing to check the clip against"
        warnings.warn(f"correct({clip.name}): {reason}; clip returned unchanged", stacklevel=4)
        return _Checked(clip, Report(None, "none", reason), None, None, None)
    T = clip.num_frames
    cam = load_camera(camera, T) if camera is not None else camera_from_clip(clip)
    if cam is None:
        raise ValueError(f"{clip.name}: field 'camera': masks and keypoints need the video's "
                         "camera (pass camera=..., or a clip with cam_K/cam_R/cam_t extras)")
    size = (cam.height, cam.width) if cam.width and cam.height else None
    mask_arr = None if masks is None else load_masks(masks, T, size)
    kp_arr = None if keypoints is None else load_keypoints(keypoints, T)
    det = detect(clip, mask_arr, kp_arr, cam, cfg)
    if not det.segments:
        return _Checked(clip, Report(det, "none", "no frame flagged"), mask_arr, kp_arr, cam)
    if len(det.segments) == 1 and det.segments[0] == (0, T):
        reason = "every frame flagged: no clean context to regenerate from"
        warnings.warn(f"correct({clip.name}): {reason}; clip returned unchanged", stacklevel=4)
        return _Checked(clip, Report(det, "none", reason), mask_arr, kp_arr, cam)
    return _Checked(clip, Report(det, method, ""), mask_arr, kp_arr, cam)


def _regenerate_all(checked: list[_Checked], model, cfg: CorrectConfig, rng, method: str):
    """The repaired clip of every checked clip (unchanged where nothing is repaired) and, with
    the in-betweener, each clip's per-segment choices: slerp, or the in-betweener over all clips
    in batched sampler calls (`regenerate_many`), each of its segments kept only where the
    video prefers it to the slerp fill (`guard.choose_segments`, unless `cfg.guard` is off)."""
    out = [c.clip for c in checked]
    choices: list[tuple] = [()] * len(checked)
    todo = [i for i, c in enumerate(checked) if c.report.method != "none"]
    slerp = {i: interpolate_segments(checked[i].clip, checked[i].report.detection.segments)
             for i in todo if method == "interpolate" or cfg.guard}
    if method == "interpolate" or not todo:
        for i in todo:
            out[i] = slerp[i]
        return out, choices
    net = _resolve_model(model, cfg)
    crops, has, views = [], [], []
    for i in todo:
        c = checked[i]
        crop = hm = None
        if c.masks is not None and net.config.use_masks:
            crop, hm = crop_masks(c.masks, net.config.mask_size, net.config.mask_margin)
        crops.append(crop)
        has.append(hm)
        views.append(np.asarray(view_directions(c.camera.R)))
    regenerated = regenerate_many([checked[i].clip for i in todo],
                                  [checked[i].report.detection.segments for i in todo], net,
                                  crops, has, views, cfg, rng,
                                  keypoints=[checked[i].keypoints for i in todo])
    border = border_frames(net.config, cfg)
    for i, clip in zip(todo, regenerated):
        c = checked[i]
        if cfg.guard:
            out[i], picked = choose_segments(slerp[i], clip, c.report.detection.segments, border,
                                             c.masks, c.keypoints, c.camera, cfg)
            choices[i] = tuple(picked)
        else:
            out[i] = clip
    return out, choices


def correct_many_with_report(clips, masks=None, keypoints=None, cameras=None, model=None,
                             config: CorrectConfig | None = None, rng=None,
                             progress: bool = False):
    """`correct_with_report` for many clips: masks, keypoints and cameras are lists with one entry
    (or None) per clip, or None for none. Detection runs clip by clip; the in-betweener samples
    the k-th piece of every clip in one batched call (`regenerate_many`) and the keypoint fits
    of all clips run as one batched kernel (`fit.fit_keypoints_many`): the way to use a GPU for
    a dataset. Every clip gets the same sampler key, so a clip's result does not depend on the
    batch it is corrected in. Returns [(Clip, Report)] in input order."""
    cfg = config or CorrectConfig()
    n = len(clips)
    lists = {"masks": masks, "keypoints": keypoints, "cameras": cameras}
    for name, v in lists.items():
        if v is not None and len(v) != n:
            raise ValueError(f"correct_many: field '{name}': expected one entry per clip ({n}), "
                             f"got {len(v)}")
    masks, keypoints, cameras = ([None] * n if v is None else list(v) for v in lists.values())

    method = _method(model, cfg)
    checked = []
    for i, clip in enumerate(clips):
        checked.append(_check(clip, masks[i], keypoints[i], cameras[i], cfg, method))
        if progress:
            rep = checked[-1].report
            what = (f"{len(rep.detection.segments)} segment(s) to repair ({rep.method})"
                    if rep.method != "none" else rep.reason)
            log.info(f"correct: {i + 1}/{n} {clip.name}: {what}")
    repaired, choices = _regenerate_all(checked, model, cfg, rng, method)
    if progress and any(choices):
        for i, picked in enumerate(choices):
            if picked:
                kept = sum(p.method == "diffusion" for p in picked)
                log.info(f"correct: {clips[i].name}: in-betweener kept on {kept} of {len(picked)} "
                         "segment(s), slerp on the rest (the video preferred it)")
    kp_of = [c.keypoints if cfg.fit_keypoints else None for c in checked]
    masks_of = [c.masks if cfg.fit_mask_weight > 0 else None for c in checked]
    fit_now = [i for i, c in enumerate(checked) if c.report.method != "none"
               and (kp_of[i] is not None or masks_of[i] is not None) and cfg.fit_steps > 0]
    fitted = dict(zip(fit_now, fit_to_video_many(
        [repaired[i] for i in fit_now], [checked[i].report.detection.segments for i in fit_now],
        [kp_of[i] for i in fit_now], [masks_of[i] for i in fit_now],
        [checked[i].camera for i in fit_now], cfg)))
    if progress and fit_now:
        log.info(f"correct: {len(fit_now)} clip(s) fitted to the video")
    results = []
    for i, c in enumerate(checked):
        rep = c.report
        if rep.method == "none":
            results.append((clips[i], rep))
            continue
        out, fit = fitted.get(i, (repaired[i], None))
        det = rep.detection
        segs = ",".join(f"{s}-{e}" for s, e in det.segments)
        meta = {"corrected_frames": int(det.flags.sum()), "corrected_segments": segs,
                "correct_method": rep.method, "video_fit_frames": fit["frames"] if fit else 0}
        if choices[i]:
            meta["segment_methods"] = ",".join(p.method for p in choices[i])
        out = out.replace(meta=meta, source=f"correct({clips[i].name})")
        results.append((out, rep._replace(fit=fit, segments=choices[i])))
    return results


def correct_with_report(clip, masks=None, keypoints=None, camera=None, model=None,
                        config: CorrectConfig | None = None, rng=None):
    """`correct`, also returning a `Report` (detection, method, reason)."""
    return correct_many_with_report([clip], [masks], [keypoints], [camera], model, config,
                                    rng)[0]


def correct_many(clips, masks=None, keypoints=None, cameras=None, model=None,
                 config: CorrectConfig | None = None, rng=None, progress: bool = True):
    """`correct` for many clips, the keypoint fits batched (`correct_many_with_report`).

    Example:
      fixed = correct_many(clips, keypoints=[f"video{i}/kp.json" for i in range(len(clips))],
                           cameras=[f"video{i}/camera.npz" for i in range(len(clips))])
    """
    return [c for c, _ in correct_many_with_report(clips, masks, keypoints, cameras, model,
                                                   config, rng, progress)]


def correct(clip, masks=None, keypoints=None, camera=None, model=None,
            config: CorrectConfig | None = None, rng=None):
    """Detect the frames of `clip` that disagree with the video and regenerate them.

    Args:
      clip: the video-capture motion (world frame, the model's fps, 30 by default).
      masks: human masks: folder of PNGs, .npz or array [T, H, W] (`inputs.load_masks`).
      keypoints: COCO-17 [T, 17, 3]: .npz, COCO-style JSON or array (`inputs.load_keypoints`).
      camera: `inputs.Camera`, a camera file / mapping (`inputs.load_camera`), or None to use the
        clip's cam_K/cam_R/cam_t extras.
      model: `InbetweenModel` or a model folder: repair with this in-betweener (guarded per
        segment, `CorrectConfig.guard`); None: `config.method` (slerp by default; 'diffusion'
        uses `config.model_path` or the shipped model).
      config: `CorrectConfig` (thresholds, blending, method, guard).
      rng: jax key for the sampler (default key 0).
    Returns:
      The corrected clip (same length; meta corrected_frames, corrected_segments, correct_method
      and, with the in-betweener, segment_methods: the fill each segment kept). With neither
      masks nor keypoints the clip is returned unchanged with a warning saying why.
    Example:
      fixed = correct(clip, masks="video/masks/", keypoints="video/kp.json", model="runs/ib/model")
    """
    return correct_with_report(clip, masks, keypoints, camera, model, config, rng)[0]


__all__ = ["Camera", "CorrectConfig", "Detection", "InbetweenConfig", "InbetweenModel", "Report",
           "SegmentChoice", "choose_segments",
           "camera_from_clip", "correct", "correct_many", "correct_many_with_report",
           "correct_with_report", "crop_masks", "detect", "fit_keypoints", "fit_keypoints_many",
           "fit_to_video", "fit_to_video_many",
           "interpolate_segments", "load_camera", "load_keypoints", "load_masks", "regenerate",
           "regenerate_many",
           "segments_from_flags", "benchmark_stage"]


def benchmark_stage(clip, info, signals: str = "masks+keypoints"):
    """The `mcm` stage of `mjxrestore benchmark`: correction from the benchmark's video signals
    (settings and model from info["config"].correct when the benchmark has a config).
    `signals` names the ones it sees: the `mcm_masks` and `mcm_keypoints` stages are the
    paper's Table 5 rows of mask-based and keypoint-based detection (each detects and fits
    with that signal alone)."""
    cfg = info.get("config")
    use = set(signals.split("+"))
    return correct(clip, masks=info["masks"] if "masks" in use else None,
                   keypoints=info["keypoints"] if "keypoints" in use else None,
                   config=cfg.correct if cfg is not None else None)


def benchmark_stage_masks(clip, info):
    """The `mcm_masks` stage: correction that sees the masks alone."""
    return benchmark_stage(clip, info, "masks")


def benchmark_stage_keypoints(clip, info):
    """The `mcm_keypoints` stage: correction that sees the 2D keypoints alone."""
    return benchmark_stage(clip, info, "keypoints")
