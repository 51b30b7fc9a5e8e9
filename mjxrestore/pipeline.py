"""`restore`: the main job. Load any supported input, correct flawed frames when video signals
are given (MCM, with the config's `correct` section), adapt the controller to the clip (PTM), write
the restored motion and a metrics summary (physical metrics of the input, of the corrected motion
and of the restored one; what the correction did). `restore_many`: adaptation of many clips or
folders at once (one program, a dataset on one GPU). `correct_only`: the correction alone (no
controller, seconds instead of minutes), written the same way.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import re

import numpy as np

from mjxrestore import __version__, adaptation, stopping
from mjxrestore.adaptation.plan import plan_batches
from mjxrestore.adaptation.settings import (DEFAULT_POLICY, adaptation_settings, resolve_policy,
                                            validate_clip)
from mjxrestore.adaptation.windows import window_frames
from mjxrestore.config import load_config, save_config
from mjxrestore.correction import correct_with_report
from mjxrestore.metrics.physical import as_smpl_model, clip_physical_metrics
from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.support import elevated_notice, elevated_spans, in_seconds
from mjxrestore.outputs import atomic_write_text

log = logging.getLogger(__name__)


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
    return clip_physical_metrics(clip, smpl_model)


def restore(clip_or_path, masks=None, keypoints=None, camera=None, policy=None, config=None,
            out_dir: str | os.PathLike | None = None, progress: bool = True,
            smpl_model=None, load_options: dict | None = None) -> Restored:
    """MCM (when masks or keypoints are given) then PTM on one clip.

    Args:
      clip_or_path: a Clip or any supported motion file.
      load_options: keyword arguments of `load_clip` for a file (format, up, units, rig_map,
        first_frame, which: what `mjxrestore info` takes as options).
      masks, keypoints, camera: the video's human masks, COCO-17 keypoints and camera (files or
        arrays, see mjxrestore.correction.inputs); correction is skipped, with a notice, without
        them.
      policy: controller to start from (None: the shipped default).
      config: root config (`adapt` section for the budget); None = defaults.
      out_dir: where to write restored.npz, restored.bvh, summary.json (None: nothing written).
      smpl_model: optional SMPL / SMPL-H model file (or SMPLModel): the summary's physical metrics
        then measure the skinned mesh instead of the capsule proxy (read before any work).
    """
    model = None if smpl_model is None else as_smpl_model(smpl_model)

    clip = (clip_or_path if isinstance(clip_or_path, Clip)
            else load_clip(clip_or_path, **(load_options or {})))
    source = clip
    corrected, correction = False, None
    if masks is not None or keypoints is not None:
        clip, correction = _correct(clip, masks, keypoints, camera, None, config, progress,
                                    "restore")
        corrected = True
    elif progress:
        log.info("restore: no masks or keypoints given: motion correction (MCM) skipped")
    elevated = _elevated(source, "restore", progress)
    res = adaptation.adapt(clip, policy=policy, config=config, progress=progress)
    summary = _adapt_summary(source.name, source, clip, res, model, elevated, correction)
    if corrected:  # the motion adaptation started from
        summary["physical_corrected"] = physical_summary(clip, model)
    summary.update(run_record(policy, config))
    files = {} if out_dir is None else _write_restored(out_dir, res.clip, summary, config)
    return Restored(clip=res.clip, adapt=res, corrected=corrected, files=files, summary=summary)


def _elevated(clip: Clip, who: str, progress: bool) -> list[list[float]]:
    """The input's spans the floor cannot carry (`motion.support`), in seconds for the summary;
    the user is told of them when there are any."""
    spans = elevated_spans(clip)
    if spans and progress:
        log.warning(elevated_notice(clip, spans, who))
    return in_seconds(spans, clip.fps)


def _adapt_summary(name: str, source: Clip, clip: Clip, res, model, elevated, correction=None
                   ) -> dict:
    """summary.json of a restored clip: what adaptation did (`res`, an AdaptResult, from `clip`,
    which is `source` or its correction), the physical metrics of the input and the result
    (`restore` adds the corrected motion's) and the input's `elevated` spans (`_elevated`)."""
    after = physical_summary(res.clip, model)
    return {
        "input": name, "frames": clip.num_frames, "fps": clip.fps,
        "corrected": correction is not None, "correction": correction, "success": res.success,
        "iterations": res.iterations, "best_iteration": res.best_iteration,
        "tracked_fraction": res.tracked_fraction, "windows": len(res.windows or []) or 1,
        "adapt_wall_time_s": res.wall_time_s,
        "compile_time_s": res.compile_time_s,
        "physical_before": physical_summary(source, model),
        "physical_after": after,
        "physical_simulated": _simulated_physics(res, model, after),
        "residual_force_n": None if res.residual_force_n is None else
        {"mean": res.residual_force_n[0], "max": res.residual_force_n[1]},
        "elevated_spans_s": elevated,
    }


def _simulated_physics(res, model, after: dict) -> dict | None:
    """The physical metrics of the restored motion's simulated frames alone: after a tracking
    failure the output's frames are the input's (cross-faded), which must not pass as physical
    motion. `after`: those of the whole output, which they are when every frame was simulated.
    None when fewer than two frames were simulated; `frames` says how many were."""
    frames = int(res.clip.meta.get("tracked_frames", res.clip.num_frames))
    if frames < 2:
        return None
    out = dict(after) if frames >= res.clip.num_frames else \
        physical_summary(res.clip.slice(0, frames), model)
    out["frames"] = frames
    return out


# The unit of every figure in a restore summary.json (its "units" key): a reader should not have
# to look up whether "gp" is metres or millimetres.
SUMMARY_UNITS = {
    "frames": "frames", "fps": "frames/s", "iterations": "PPO iterations",
    "best_iteration": "PPO iteration", "tracked_fraction": "share of the clip's frames (0-1)",
    "windows": "count", "adapt_wall_time_s": "s", "compile_time_s": "s",
    "elevated_spans_s": "s (start, end)", "residual_force_n": "N (norm of the root force)",
    "physical_simulated.frames": "frames (the simulated ones, from frame 0)",
    "physical.gp": "mm", "physical.gp_all": "mm",
    "physical.gp_rate": "share of frames (0-1)", "physical.float": "mm",
    "physical.float_rate": "share of frames (0-1)", "physical.fs": "mm/frame",
    "physical.fs_contact": "share of sole samples (0-1)", "physical.sp": "mm",
    "physical.sp_rate": "share of frames (0-1)", "physical.sp_share": "share (0-1)",
}


def run_record(policy, config) -> dict:
    """What a restore summary records of its run: the package version, the policy it started
    from (a path, or the shipped default's), the config file written beside it and the units."""
    if config is not None and not policy:
        policy = config.adapt.policy or None
    if not isinstance(policy, (str, os.PathLike, type(None))):
        policy = f"<{type(policy).__name__}>"  # an AdaptResult or PolicyExport given in Python
    return {"version": __version__,
            "policy": os.fspath(policy) if policy else f"{DEFAULT_POLICY} (shipped default)",
            "config": "config.yaml", "units": SUMMARY_UNITS}


def _write_restored(out_dir, clip: Clip, summary: dict, config=None) -> dict:
    """restored.npz, restored.bvh, config.yaml (the resolved config, when given) and
    summary.json (written last: it marks the clip done) in `out_dir`; returns their paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"npz": clip.save(out / "restored.npz"), "bvh": clip.save(out / "restored.bvh"),
             "config": str(save_config(config or load_config(), out)),
             "summary": str(out / "summary.json")}
    atomic_write_text(files["summary"], json.dumps(summary, indent=2, default=_plain))
    return files


MOTION_SUFFIXES = (".bvh", ".txt", ".json", ".npz", ".pt", ".npy", ".pkl", ".pickle")


def motion_files(inputs, who: str = "restore-many") -> list[pathlib.Path]:
    """Motion files from files and folders (a folder's files of the supported suffixes, sorted,
    recursively). Only files that do not claim to be motion are left out, with a notice: those
    of other suffixes, and a .txt that is prose, not JSON (a licence, a readme). A file that
    claims to be motion and fails to load is an error of the run (`restore_many`), not left
    out. A missing path or an empty folder is an error naming it."""
    found = []
    for item in inputs:
        path = pathlib.Path(item)
        if path.is_dir():
            here, skipped = [], []
            for f in sorted(p for p in path.rglob("*") if p.is_file()):
                if f.suffix.lower() in MOTION_SUFFIXES and not _prose(f):
                    here.append(f)
                elif not f.name.startswith("."):
                    skipped.append(f.name)
            if skipped:
                shown = ", ".join(skipped[:8]) + (f" and {len(skipped) - 8} more"
                                                   if len(skipped) > 8 else "")
                log.info(f"{who}: {path}: not motion files, left out: {shown}")
            if not here:
                raise ClipError(f"{path}: no motion files (expected {', '.join(MOTION_SUFFIXES)})")
            found += here
        elif path.exists():
            found.append(path)
        else:
            raise ClipError(f"{path}: no such file or folder")
    return found


def _prose(path: pathlib.Path) -> bool:
    """A .txt that is not JSON (its first non-blank character is not '{' or '['): a licence or
    a readme beside DeepMimic clips. An empty one is not prose: a motion file cut short."""
    if path.suffix.lower() != ".txt":
        return False
    try:
        with open(path, "rb") as f:
            head = f.read(256).lstrip()
    except OSError:
        return False
    return bool(head) and head[:1] not in (b"{", b"[")


def restore_many(inputs, policy=None, config=None, out_dir: str | os.PathLike | None = None,
                 slots: int | None = 8, progress: bool = True, smpl_model=None,
                 skip_existing: bool = False, group_lengths: bool = True,
                 keep_going: bool = False, failed: list | None = None,
                 load_options: dict | None = None) -> list[Restored]:
    """PTM on many clips (`adapt_many`, `slots` clips at a time, the others waiting for a slot):
    a dataset restored on one GPU, one program per length class (`length_groups`: a clip is
    padded to less than twice its length, not to the longest clip's). Every input is loaded and
    checked before anything compiles. No motion correction: it needs each clip's own video
    signals (`restore` per clip does it).

    Args:
      inputs: Clips, motion files, or folders of motion files (see `motion_files`).
      out_dir: where to write <name>/restored.npz, restored.bvh, summary.json per clip (names
        from the file stems, or a Clip's name; made unique), each as soon as its clip is done,
        and summary.json over all clips at the end; None: nothing written.
      slots: clips adapted at once (None: all; each takes adapt.num_envs envs, so a dataset
        of hundreds at once would not fit a GPU); see `adapt_many`.
      skip_existing: leave out clips whose <name>/summary.json is in out_dir already (an
        interrupted run goes on where it stopped); their rows in summary.json are read back.
      group_lengths: False: every clip in one program, padded to the longest clip's bucket
        (one compilation; the better choice for a few clips of similar lengths).
      load_options: keyword arguments of `load_clip` for every file (format, up, units,
        rig_map, first_frame, which).
      keep_going: a motion file that fails to load is left out, listed in summary.json's
        `failed` (and appended to `failed`, a list, as {"input", "error"}), instead of being
        the run's error (the default: raised before anything compiles).
    Stopped by Ctrl-C / SIGTERM under the command line (`stopping.Stopped`), the clips finished
    so far are on disk (each with its summary.json), and `skip_existing` goes on from there.
    Returns:
      one Restored per clip adapted in this call (skipped clips have none).
    """
    cfg = config or load_config()
    model = None if smpl_model is None else as_smpl_model(smpl_model)
    clips, files, bad = [], [], []
    for x in inputs:
        if isinstance(x, Clip):
            clips.append(x)
            files.append(None)
            continue
        for f in motion_files([x]):
            try:
                clips.append(load_clip(f, **(load_options or {})))
            except (ClipError, OSError) as e:  # the error names the file and the reason
                if not keep_going:
                    raise ClipError(f"{e} (restore-many: --keep-going leaves such files out)"
                                    ) from None
                bad.append({"input": str(f), "error": str(e)})
                continue
            files.append(str(f))
    if bad:
        if progress:
            log.warning(f"restore-many: {len(bad)} file(s) failed to load, left out "
                        "(--keep-going): " + "; ".join(b["error"] for b in bad))
        if failed is not None:
            failed.extend(bad)
    if not clips:
        raise ValueError("restore-many: no inputs given" if not bad else
                         "restore-many: no input loaded")
    names = _unique([c.name if f is None else pathlib.Path(f).stem for c, f in zip(clips, files)])
    out = None if out_dir is None else pathlib.Path(out_dir)
    if skip_existing and out is None:
        raise ValueError("restore-many: skip_existing needs out_dir (where earlier results are)")
    done_before = {n for n in names if skip_existing and (out / n / "summary.json").is_file()}
    todo = [i for i, n in enumerate(names) if n not in done_before]
    if progress:
        log.info(f"restore-many: {len(clips)} clips"
                 + (f", {len(done_before)} restored before (skipped)" if done_before else "")
                 + "; no masks or keypoints: motion correction (MCM) skipped")
    elevated = {i: _elevated(clips[i], "restore-many", progress) for i in todo}
    rows: dict[str, dict] = {n: {"name": n, **_read_summary(out / n / "summary.json")}
                             for n in done_before}
    restored: dict[int, Restored] = {}

    def keep(i: int, res) -> None:
        """Clip i is done: its summary, and its files written at once."""
        clip, name = clips[i], names[i]
        summary = _adapt_summary(files[i] or clip.name, clip, clip, res, model, elevated[i])
        summary.update(run_record(policy, cfg))
        written = {} if out is None else _write_restored(out / name, res.clip, summary, cfg)
        restored[i] = Restored(clip=res.clip, adapt=res, corrected=False, files=written,
                               summary=summary)
        rows[name] = {"name": name, **summary}

    # Every clip at the control rate, checked (named errors) before the first group compiles.
    # The plan (`plan_batches`: groups, their padded lengths and slot counts) is that of all the
    # clips, the ones restored before included: a run that goes on after a stop (skip_existing)
    # then compiles the programs the stopped run compiled, which JAX's persistent cache serves,
    # instead of new ones for the clips left (idle slots stand for the clips done; with windows
    # the slots hold windows and `adapt_many` leaves min_slots out).
    start = resolve_policy(policy or cfg.adapt.policy or None)
    hz = adaptation_settings(cfg, cfg.adapt, start.header if start else None)[0].control_hz
    lengths = [validate_clip(c, hz, "restore-many").num_frames for c in clips]
    if cfg.adapt.window_s > 0:  # long clips go in as windows of this length
        window = window_frames(cfg.adapt.window_s, cfg.adapt.window_overlap_s, hz)[0]
        lengths = [min(n, window) for n in lengths]
    left = set(todo)
    plan = [(b, [i for i in b.indices if i in left])
            for b in plan_batches(lengths, cfg.adapt.bucket, slots, group_lengths, "restore-many")]
    plan = [(b, g) for b, g in plan if g]  # each program with the clips it has left to adapt
    if progress and len(plan) > 1:
        log.info(f"restore-many: {len(todo)} clips in {len(plan)} length groups (padded to "
                 f"{', '.join(str(b.padded_to) for b, _ in plan)} frames), one program each")
    results: dict[int, object] = {}
    calls = []
    try:
        for b, g in plan:
            got = adaptation.adapt_many([clips[i] for i in g], policy=start, config=cfg,
                             progress=progress, slots=slots, where="restore-many",
                             on_result=lambda j, res, g=g: keep(g[j], res),
                             pad_to=b.padded_to, min_slots=b.slots)
            results.update(zip(g, got))
            calls.append({"clips": [names[i] for i in g], "padded_to": b.padded_to,
                          "slots": b.slots, "adapt_wall_time_s": got[0].batch_wall_time_s,
                          "compile_time_s": got[0].compile_time_s})
    except stopping.Stopped as e:  # the clips done so far are written; say what is kept
        where = f" in {out} (each with its summary.json)" if out is not None else ""
        go_on = "; go on with the same command and --skip-existing" if out is not None else ""
        raise stopping.Stopped(e.signum, f"{e}: kept {len(restored) + len(done_before)} of "
                               f"{len(clips)} clips{where}{go_on}") from None
    if out is not None:
        table = [rows[n] for n in names]
        total = {"clips": table, "failed": bad,
                 "success_rate": float(np.mean([r["success"] for r in table])),
                 "slots": min(slots or len(todo), len(todo)), "adapted_now": len(todo),
                 "adapt_wall_time_s": sum(c["adapt_wall_time_s"] for c in calls),
                 "compile_time_s": sum(c["compile_time_s"] for c in calls), "groups": calls}
        atomic_write_text(str(out / "summary.json"), json.dumps(total, indent=2, default=_plain))
    # The returned results carry the calls' final times (the ones passed as clips finished had
    # the times so far).
    return [dataclasses.replace(restored[i], adapt=results[i]) for i in todo]


def _read_summary(path: pathlib.Path) -> dict:
    """An earlier run's per-clip summary.json (skip_existing), or an error naming the file."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"restore-many: {path}: cannot read an earlier clip's summary ({e}); "
                         f"delete that clip's folder to restore it again") from None
    if not isinstance(summary, dict) or "success" not in summary:
        raise ValueError(f"restore-many: {path}: not a restore summary (no 'success' key); "
                         f"delete that clip's folder to restore it again")
    return summary


def _unique(names: list[str]) -> list[str]:
    """Folder names from clip names (characters other than letters, digits, '.', '-', '_'
    replaced): a repeated name gets _2, _3, ..."""
    seen: dict[str, int] = {}
    out = []
    for n in names:
        n = re.sub(r"[^\w.-]+", "_", n).strip("._") or "clip"
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}_{seen[n]}")
    return out


def _correct(clip, masks, keypoints, camera, model, config, progress: bool, who: str):
    """MCM on one clip with the config's `correct` section: (clip, summary of what it did)."""
    clip, report = correct_with_report(clip, masks=masks, keypoints=keypoints, camera=camera,
                                       model=model,
                                       config=None if config is None else config.correct)
    det = report.detection
    correction = {"method": report.method, "reason": report.reason,
                  "flagged_frames": 0 if det is None else int(det.flags.sum()),
                  "segments": [] if det is None else [list(sg) for sg in det.segments],
                  "video_fit": report.fit,
                  "segment_methods": [{"segment": [c.start, c.end], "method": c.method,
                                       "reason": c.reason} for c in report.segments]}
    if progress:
        log.info(f"{who}: motion correction: {correction['flagged_frames']} frame(s) in "
                 f"{len(correction['segments'])} segment(s) repaired ({report.method}"
                 + (f", {report.fit['frames']} fitted to the "
                    f"{report.fit['signals'].replace('+', ' and ')}" if report.fit else "")
                 + ")" + (f"; {report.reason}" if report.reason else ""))
    return clip, correction


def correct_only(clip_or_path, masks=None, keypoints=None, camera=None, model=None, config=None,
                 out_dir: str | os.PathLike | None = None, progress: bool = True,
                 smpl_model=None, load_options: dict | None = None) -> tuple[Clip, dict, dict]:
    """MCM alone on one clip: the flagged frames regenerated (and fitted to the keypoints), no
    controller. Writes corrected.npz, corrected.bvh and correction.json (what was flagged and
    repaired, physical metrics before and after) to `out_dir` when given. Returns (clip,
    summary, files). Needs masks or keypoints (a ValueError names what is missing).
    `load_options`: keyword arguments of `load_clip` for a file, as for `restore`."""
    if masks is None and keypoints is None:
        raise ValueError("correct: neither masks nor keypoints given: nothing to check the clip "
                         "against (pass --masks and/or --keypoints)")
    mesh = None if smpl_model is None else as_smpl_model(smpl_model)
    source = (clip_or_path if isinstance(clip_or_path, Clip)
              else load_clip(clip_or_path, **(load_options or {})))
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
