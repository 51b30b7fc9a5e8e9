"""`restore`: the main job. Load any supported input, correct flawed frames when video signals
are given (MCM, with the config's `correct` section), adapt the controller to the clip (PTM), write
the restored motion and a metrics summary (physical metrics of the input, of the corrected motion
and of the restored one; what the correction did). `correct_only`: the correction alone (no
controller, seconds instead of minutes), written the same way.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib

import numpy as np

from mjxrestore.motion.clip import Clip, atomic_write_text


@dataclasses.dataclass
class Restored:
    """What `restore` returns: the restored clip, the adaptation result, what was written, and
    the physical metrics of the input and of the restored motion."""

    clip: Clip
    adapt: object
    corrected: bool
    files: dict
    summary: dict


def physical_summary(clip: Clip, smpl_model=None) -> dict:
    """Ground penetration, floating, foot skate (mm) and self-penetration of a clip, with
    `surface`: "capsules" (the body proxy, default) or "smpl_mesh" (the clip's skinned mesh when
    `smpl_model`, an SMPLModel or model file path, is given); see mjxrestore.metrics.physical."""
    from mjxrestore.metrics.physical import clip_physical_metrics

    return clip_physical_metrics(clip, smpl_model)


def restore(clip_or_path, masks=None, keypoints=None, camera=None, policy=None, config=None,
            out_dir: str | os.PathLike | None = None, progress: bool = True,
            smpl_model=None) -> Restored:
    """MCM (when masks or keypoints are given) then PTM on one clip.

    Args:
      clip_or_path: a Clip or any supported motion file.
      masks, keypoints, camera: the video's human masks, COCO-17 keypoints and camera (files or
        arrays, see mjxrestore.correct); correction is skipped, with a notice, without them.
      policy: controller to start from (None: the shipped default).
      config: root config (`adapt` section for the budget); None = defaults.
      out_dir: where to write restored.npz, restored.bvh, summary.json (None: nothing written).
      smpl_model: optional SMPL / SMPL-H model file (or SMPLModel): the summary's physical metrics
        then measure the skinned mesh instead of the capsule proxy (read before any work).
    """
    from mjxrestore.adapt import adapt
    from mjxrestore.metrics.physical import as_smpl_model
    from mjxrestore.motion.io import load_clip

    model = None if smpl_model is None else as_smpl_model(smpl_model)

    clip = clip_or_path if isinstance(clip_or_path, Clip) else load_clip(clip_or_path)
    source = clip
    corrected, correction = False, None
    if masks is not None or keypoints is not None:
        clip, correction = _correct(clip, masks, keypoints, camera, None, config, progress,
                                    "restore")
        corrected = True
    elif progress:
        print("restore: no masks or keypoints given: motion correction (MCM) skipped", flush=True)
    res = adapt(clip, policy=policy, config=config, progress=progress)
    summary = {
        "input": source.name, "frames": clip.num_frames, "fps": clip.fps,
        "corrected": corrected, "correction": correction, "success": res.success,
        "iterations": res.iterations, "best_iteration": res.best_iteration,
        "tracked_fraction": res.tracked_fraction, "adapt_wall_time_s": res.wall_time_s,
        "compile_time_s": res.compile_time_s,
        "physical_before": physical_summary(source, model),
        "physical_after": physical_summary(res.clip, model),
    }
    if corrected:  # the motion adaptation started from
        summary["physical_corrected"] = physical_summary(clip, model)
    files = {}
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files["npz"] = res.clip.save(out / "restored.npz")
        files["bvh"] = res.clip.save(out / "restored.bvh")
        files["summary"] = str(out / "summary.json")
        atomic_write_text(files["summary"], json.dumps(summary, indent=2, default=_plain))
    return Restored(clip=res.clip, adapt=res, corrected=corrected, files=files, summary=summary)


def _correct(clip, masks, keypoints, camera, model, config, progress: bool, who: str):
    """MCM on one clip with the config's `correct` section: (clip, summary of what it did)."""
    from mjxrestore.correct import correct_with_report

    clip, report = correct_with_report(clip, masks=masks, keypoints=keypoints, camera=camera,
                                       model=model,
                                       config=None if config is None else config.correct)
    det = report.detection
    correction = {"method": report.method, "reason": report.reason,
                  "flagged_frames": 0 if det is None else int(det.flags.sum()),
                  "segments": [] if det is None else [list(sg) for sg in det.segments],
                  "video_fit": report.fit}
    if progress:
        print(f"{who}: motion correction: {correction['flagged_frames']} frame(s) in "
              f"{len(correction['segments'])} segment(s) repaired ({report.method}"
              + (f", {report.fit['frames']} fitted to the "
                 f"{report.fit['signals'].replace('+', ' and ')}" if report.fit else "")
              + ")" + (f"; {report.reason}" if report.reason else ""), flush=True)
    return clip, correction


def correct_only(clip_or_path, masks=None, keypoints=None, camera=None, model=None, config=None,
                 out_dir: str | os.PathLike | None = None, progress: bool = True,
                 smpl_model=None) -> tuple[Clip, dict, dict]:
    """MCM alone on one clip: the flagged frames regenerated (and fitted to the keypoints), no
    controller. Writes corrected.npz, corrected.bvh and correction.json (what was flagged and
    repaired, physical metrics before and after) to `out_dir` when given. Returns (clip,
    summary, files). Needs masks or keypoints (a ValueError names what is missing)."""
    from mjxrestore.metrics.physical import as_smpl_model
    from mjxrestore.motion.io import load_clip

    if masks is None and keypoints is None:
        raise ValueError("correct: neither masks nor keypoints given: nothing to check the clip "
                         "against (pass --masks and/or --keypoints)")
    mesh = None if smpl_model is None else as_smpl_model(smpl_model)
    source = clip_or_path if isinstance(clip_or_path, Clip) else load_clip(clip_or_path)
    clip, correction = _correct(source, masks, keypoints, camera, model, config, progress,
                                "correct")
    summary = {"input": source.name, "frames": clip.num_frames, "fps": clip.fps,
               "correction": correction, "physical_before": physical_summary(source, mesh),
               "physical_after": physical_summary(clip, mesh)}
    files = {}
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files["npz"] = clip.save(out / "corrected.npz")
        files["bvh"] = clip.save(out / "corrected.bvh")
        files["summary"] = str(out / "correction.json")
        atomic_write_text(files["summary"], json.dumps(summary, indent=2, default=_plain))
    return clip, summary, files


def _plain(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x).__name__)
