"""The `mjxrestore` command. Thin: parses arguments, loads configs, calls the library."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import pathlib
import signal
import sys
import textwrap

import numpy as np

from mjxrestore import __version__, outputs, stopping
from mjxrestore.compile_cache import ENV_VAR, enable_compilation_cache
from mjxrestore.motion.io import clip_summary, load_clip
from mjxrestore.outputs import (CLIP_KINDS, JSON_KINDS, PLOT_KINDS, POLICY_KINDS, VIDEO_KINDS,
                                OutputError, atomic_write_text, check_file, check_folder)
from mjxrestore.progress import quiet_xla, setup_logging
from mjxrestore.stopping import Stopped

# A command imports the modules it runs when it runs (`cmd_*`, the dispatch): what reads or
# writes motion beyond the clip file imports jaxlie and with it Flax (0.3 s), the config and
# what simulates or trains MJX and the in-betweener (5 s more), the plots matplotlib. The parser
# and the modules above cost no more than `import mjxrestore`, so `mjxrestore --help` stays
# fast, and each command pays for its own modules only (`info` not for MJX).

log = logging.getLogger(__name__)

EPILOG = r"""examples:
  mjxrestore info mjxrestore/data/motions/deepmimic/humanoid3d_walk.txt
  mjxrestore convert mjxrestore/data/motions/cmu/01_01.bvh walk.npz --fps 30
  mjxrestore convert walk.npz walk.bvh
  mjxrestore rig-map take.bvh > map.yaml
  mjxrestore config -c cpu humanoid.contact_mode=floor
  mjxrestore sweep humanoid.timestep=0.005,0.0083 humanoid.iterations=2,4
  mjxrestore restore-many mjxrestore/data/motions/deepmimic --out restored --slots 8
  mjxrestore benchmark --clips mjxrestore/data/motions/deepmimic/humanoid3d_walk.txt \
      --out bench --save-clips
  mjxrestore render bench/clips/humanoid3d_walk/clean.npz bench/clips/humanoid3d_walk/input.npz \
      --out walk.mp4
  mjxrestore plot feet bench/clips/humanoid3d_walk/{clean,input}.npz --out feet.png
  mjxrestore plot metrics bench/summary.json --out bars.png
"""


def _add_format_args(p):
    p.add_argument("--format", default=None,
                   help="input format (clip, amass, gvhmr, tram, bvh, deepmimic); detected if omitted")
    p.add_argument("--rig-map", default=None,
                   help="BVH: YAML file mapping SMPL joint names to the rig's joint names")
    p.add_argument("--first-frame", default=None, choices=["auto", "keep", "drop"],
                   help="BVH: frame 0 as a calibration T-pose: 'auto' (default) drops it when "
                   "the motion jumps away from it, 'keep' or 'drop' force it")
    p.add_argument("--which", default=None, choices=["global", "incam"],
                   help="GVHMR: which parameter set to read (default global)")
    p.add_argument("--up-axis", default=None,
                   help="BVH: the file's up axis (y, z, --up-axis=-y, ...); detected if omitted")
    p.add_argument("--units", default=None, choices=["auto", "m", "cm", "mm", "inch"],
                   help="BVH: the file's length unit; detected from the legs' length if omitted")
    p.add_argument("--no-check", action="store_true",
                   help="skip the check that the imported motion looks like a human body "
                   "(upright, feet lowest, human heights): for a file you know is right")


def _load_options(args) -> dict:
    """`load_clip` keyword arguments of the import options (`_add_format_args`) that were given."""
    given = {"format": "format", "rig_map": "rig_map", "first_frame": "first_frame",
             "which": "which", "up_axis": "up", "units": "units"}
    kw = {key: getattr(args, name) for name, key in given.items() if getattr(args, name, None)}
    if getattr(args, "no_check", False):
        kw["check"] = False
    return kw


def cmd_info(args) -> int:
    from mjxrestore.motion.support import describe

    clip = load_clip(args.clip, **_load_options(args))
    s = clip_summary(clip)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    rows = [
        ("file", args.clip), ("format", s["source_format"]), ("fps", f"{s['fps']:g}"),
        ("length", f"{s['frames']} frames, {s['duration_s']:.2f} s"),
        ("joints", f"{s['joints']} (SMPL-24)"),
        *_rig_rows(clip.meta),
        ("root path length", f"{s['root_path_length_m']:.3f} m (horizontal)"),
        ("root height", f"{s['root_height_range_m'][0]:.3f} .. {s['root_height_range_m'][1]:.3f} m"),
        ("min foot height", f"{s['min_foot_height_m'] * 100:.1f} cm (sole)"),
        ("bone length spread", f"{s['bone_length_spread_m'] * 1000:.3f} mm"),
        ("NaN/inf", "none" if s["finite"] else "FOUND"),
        ("off the floor", describe(s["elevated_spans_s"])
         + " (longer than a jump: needs support the simulation lacks)"
         if s["elevated_spans_s"] else "never longer than a jump"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0 if s["finite"] else 1


def _rig_rows(meta) -> list[tuple[str, str]]:
    """`info` rows for a retargeted rig (BVH): the map used, the unit and size read."""
    if "joint_map" not in meta:
        return []
    rows = [("rig", f"map '{meta['rig']}', units {meta.get('units', '?')}, "
                    f"{meta.get('height_m', float('nan')):.2f} m pelvis -> head plus legs")]
    pairs = list(meta["joint_map"])
    for k in range(0, len(pairs), 4):
        rows.append(("joint map" if k == 0 else "", ", ".join(pairs[k:k + 4])))
    return rows


def cmd_rig_map(args) -> int:
    from mjxrestore.motion import rig as RIG
    from mjxrestore.motion.formats.bvh import parse_bvh

    bvh = parse_bvh(args.bvh)
    name, joint_map = RIG.get_map(bvh.rig, args.rig_map)
    title = "\n".join([f"Joint map of {args.bvh} (map: {name}); edit it and pass it back with "
                       f"--rig-map.", "The rig's joints:"]
                      + textwrap.wrap(", ".join(bvh.rig.names), 96))
    sys.stdout.write(RIG.format_rig_map(joint_map, title))
    return 0


def cmd_convert(args) -> int:
    from mjxrestore.motion.processing import mirror

    check_file(args.output, [args.input], args.force, CLIP_KINDS, "motion file")
    clip = load_clip(args.input, fps=args.fps or None, ground_align=not args.no_ground_align,
                     **_load_options(args))
    if args.mirror:
        clip = mirror(clip)
    out = clip.save(args.output)
    print(f"wrote {out}: {clip.num_frames} frames at {clip.fps:g} fps ({clip.duration:.2f} s)")
    return 0


def cmd_config(args) -> int:
    from mjxrestore.config import load_config, to_yaml

    cfg = load_config(*args.config, overrides=args.overrides)
    print(to_yaml(cfg), end="")
    return 0


def cmd_sweep(args) -> int:
    from mjxrestore.config import expand_grid, load_config, load_sweep_file

    grid = load_sweep_file(args.file) if args.file else [[]]
    points = [g + o for g in grid for o in expand_grid(args.overrides)]
    for i, point in enumerate(points):
        load_config(*args.config, overrides=point)  # validates every point before anything runs
        print(f"[{i}] {' '.join(point)}")
    print(f"{len(points)} run(s)")
    return 0


def _labels(args, paths) -> list[str]:
    """--labels a,b or the file names without extension (numbered where they repeat)."""
    if args.labels:
        labels = [x.strip() for x in args.labels.split(",")]
        if len(labels) != len(paths):
            raise ValueError(f"--labels: got {len(labels)} labels for {len(paths)} clips")
        return labels
    stems = [os.path.basename(p).split(".")[0] for p in paths]
    return [s if stems.count(s) == 1 else f"{s}#{i + 1}" for i, s in enumerate(stems)]


def cmd_render(args) -> int:
    from mjxrestore.viz.render import RenderError, render_video, video_kind

    try:
        video_kind(args.out)
        check_file(args.out, args.clips, args.force, VIDEO_KINDS, "video")
        clips = [load_clip(p, fps=args.fps or None, **_load_options(args)) for p in args.clips]
        labels = _labels(args, args.clips) if len(clips) > 1 or args.labels else None
        path = render_video(clips, args.out, width=args.width, height=args.height,
                            fps=args.fps or None, labels=labels, follow=args.follow,
                            distance=args.distance, elevation=args.elevation,
                            azimuth=args.azimuth, backend=args.gl)
    except (ValueError, RenderError) as e:
        print(f"mjxrestore render: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}: {max(c.num_frames for c in clips)} frames of {len(clips)} panel(s)")
    return 0


def cmd_plot(args) -> int:
    from mjxrestore.viz import plots

    try:
        sources = [args.table] if args.kind == "metrics" else list(args.clips)
        check_file(args.out, sources + [getattr(args, "signals", None)], args.force, PLOT_KINDS,
                   "plot")
        if args.kind == "metrics":
            with open(args.table) as f:
                data = json.load(f)
            if not isinstance(data, dict) or not isinstance(data.get("rows"), dict):
                raise ValueError(f"{args.table}: expected a benchmark summary.json or clip JSON "
                                 f"with a 'rows' object")
            rows = {r: {k: (float("nan") if v is None else v) for k, v in m.items()}
                    for r, m in data["rows"].items()}
            from mjxrestore.bench.table import COLUMNS

            metrics = [m.strip() for m in args.metrics.split(",")] if args.metrics else None
            labels = {c[0]: f"{c[1]} ({c[3]})" if c[3] else c[1] for c in COLUMNS}
            path = plots.plot_metric_bars(rows, args.out, metrics=metrics, labels=labels,
                                          title=args.title or args.table)
        else:
            clips = [load_clip(p, **_load_options(args)) for p in args.clips]
            if args.kind == "clip":
                from mjxrestore.viz.skeleton_plot import plot_clip

                if len(clips) != 1:
                    raise ValueError("plot clip: takes one clip")
                path = plot_clip(clips[0], args.out, title=args.title)
            else:
                named = dict(zip(_labels(args, args.clips), clips))
                if args.kind == "feet":
                    path = plots.plot_feet(named, args.out, threshold=args.threshold,
                                           title=args.title)
                elif args.kind == "root":
                    path = plots.plot_root_height(named, args.out, title=args.title)
                else:  # scores

                    with np.load(args.signals) as z:
                        need = ("keypoints", "masks", "cam_K", "cam_R", "cam_t")
                        missing = [k for k in need if k not in z.files]
                        if missing:
                            raise ValueError(f"{args.signals}: missing arrays {missing} (a "
                                             f"benchmark --save-clips signals.npz has them)")
                        sig = {k: z[k] for k in z.files}
                    T = sig["keypoints"].shape[0]
                    for p, c in zip(args.clips, clips):
                        if c.num_frames != T:
                            raise ValueError(f"{p}: {c.num_frames} frames, signals {T}")
                    scores = {k: plots.frame_scores(c, sig["keypoints"], sig["masks"],
                                                    sig["cam_K"], sig["cam_R"], sig["cam_t"])
                              for k, c in named.items()}
                    path = plots.plot_scores(scores, clips[0].fps, args.out,
                                             flawed=sig.get("flawed"), title=args.title)
    except ValueError as e:
        print(f"mjxrestore plot: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def cmd_benchmark(args) -> int:
    from mjxrestore.bench import run_benchmark

    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    if args.clips:  # `--clips a b key=value`: nargs="+" takes the overrides too; give them back

        moved = [c for c in args.clips if "=" in c and not os.path.exists(c)]
        args.clips = [c for c in args.clips if c not in moved]
        args.overrides = list(args.overrides) + moved
    try:
        check_folder(args.out, args.clips or (), args.force)
        run_benchmark(args.clips or None, degrade=args.degrade, stages=stages, out=args.out,
                      seed=args.seed, fps=args.fps, max_frames=args.max_frames or None,
                      save_clips=args.save_clips, smpl_model=args.smpl_model,
                      config=_load_cfg(args) if args.config or args.overrides else None)
    except ValueError as e:
        print(f"mjxrestore benchmark: error: {e}", file=sys.stderr)
        return 2
    with open(f"{args.out}/table.md") as f:
        print(f.read(), end="")
    print(f"wrote {args.out}/table.md, table.csv, summary.json, clips/*.json")
    return 0


def _split_overrides(words: list[str]) -> tuple[list[str], list[str]]:
    """(paths, overrides) of a list of words that takes both: a `key=value` word that is not an
    existing file is an override."""
    given = [x for x in words if "=" in x and not os.path.exists(x)]
    return [x for x in words if x not in given], given


def _load_cfg(args):
    from mjxrestore.config import load_config

    return load_config(*args.config, overrides=args.overrides)


def cmd_pretrain(args) -> int:
    from mjxrestore.rl.run import pretrain_grid

    # One run per grid point (each in run_dir/runNNN), or one vmapped program over the points with
    # train.vmap_sweep=true; prints "[sweep i/n] ..." and "policy: ..." itself.
    pretrain_grid(args.config, args.overrides, force=args.force, sweep_file=args.file)
    return 0


def cmd_eval_policy(args) -> int:
    from mjxrestore.rl.evaluate import evaluate_export

    # Overrides written after --clips land in it (both take any number of words): move them back.
    args.clips, moved = _split_overrides(args.clips)
    args.overrides = list(args.overrides) + moved
    if args.json:
        check_file(args.json, [args.policy, *args.clips], args.force, JSON_KINDS, "results file")
    given = [o for o in args.overrides if o.split("=", 1)[0].startswith("humanoid.")]
    if given and not args.config_humanoid:
        print(f"mjxrestore eval-policy: error: {' '.join(given)}: the policy is evaluated on the "
              "humanoid it was trained on (its header's humanoid section); add "
              "--config-humanoid to evaluate it on the config's humanoid", file=sys.stderr)
        return 2
    cfg = _load_cfg(args)
    if args.held_out:
        from mjxrestore.motion.clip_set import held_out_paths

        args.clips = list(args.clips) + held_out_paths()
    res = evaluate_export(args.policy, args.clips or None, cfg,
                          humanoid_from_policy=not args.config_humanoid)
    which = "of the config" if args.config_humanoid else "the policy was trained on"
    print(f"eval-policy: humanoid {which} (contact_mode {res['contact_mode']})")
    names = res["names"]
    width = max(len(n) for n in names)
    print(f"{'clip':<{width}}  success  MPJPE_g  MPJPE  PA-MPJPE  (mm)")
    for i, n in enumerate(names):
        print(f"{n:<{width}}  {int(res['success'][i]):>7}  {res['mpjpe_g'][i]:7.1f}  "
              f"{res['mpjpe'][i]:5.1f}  {res['pa_mpjpe'][i]:8.1f}")
    print(f"{'all':<{width}}  {res['success_rate'] * 100:6.1f}%  {res['mean_mpjpe_g']:7.1f}  "
          f"{res['mean_mpjpe']:5.1f}  {res['mean_pa_mpjpe']:8.1f}")
    if args.json:
        atomic_write_text(args.json, json.dumps({k: v for k, v in res.items() if k != "rollout"},
                                                indent=2))
    return 0


def cmd_adapt(args) -> int:
    from mjxrestore.adaptation import adapt

    inputs = [args.clip, args.policy]
    check_file(args.out, inputs, args.force, CLIP_KINDS, "motion file")
    if args.save_policy:
        sp = check_file(args.save_policy, inputs + [args.out], args.force, POLICY_KINDS,
                        "policy")
        earlier = sorted(sp.parent.glob(f"{sp.stem}.window*{sp.suffix}"))  # adapt.window_s
        if earlier and not args.force:
            raise OutputError(f"{earlier[0]}: exists (a window's policy of an earlier run); "
                              f"pass --force to replace it")
    cfg = _load_cfg(args)
    try:
        res = adapt(load_clip(args.clip, **_load_options(args)), policy=args.policy or None,
                    config=cfg)
    except Stopped as e:
        raise Stopped(e.signum, f"{e}: nothing written (the clip was not finished); run the "
                      f"same command again (the compilation cache keeps its programs)") from None
    path = res.clip.save(args.out)
    if args.save_policy and res.windows:  # one controller per window (adapt.window_s)
        p = pathlib.Path(args.save_policy)
        for k, w in enumerate(res.windows):
            w.save_policy(p.with_name(f"{p.stem}.window{k}{p.suffix}"))
        print(f"saved the {len(res.windows)} windows' policies as {p.stem}.window<k>{p.suffix}")
    elif args.save_policy:
        res.save_policy(args.save_policy)
    print(f"wrote {path}: success={res.success}, {res.iterations} iterations, "
          f"{res.wall_time_s:.1f} s (+{res.compile_time_s:.1f} s compile), tracked "
          f"{res.tracked_fraction * 100:.0f}% of the clip")
    return 0 if res.success else 3


def cmd_train_inbetween(args) -> int:
    from mjxrestore.correction.train import train_inbetween_main

    return train_inbetween_main(args.overrides, config_files=tuple(args.config) or ("inbetween",),
                                force=args.force)


def restore_hint(summary: dict, max_iters: int) -> str | None:
    """What to try when a restored clip was not tracked to its end (None when it was)."""
    if summary["success"]:
        return None
    hint = (f"  not tracked to the end: the frames after the failure are the input's; try more "
            f"iterations (adapt.max_iters, now {max_iters})")
    if summary.get("windows", 1) == 1 and summary["frames"] / summary["fps"] > 10.0:
        hint += ("; or, for a capture this long, adapt.window_s=5: overlapping 5-s windows, so "
                 "a failure costs only its window")
    spans = summary.get("elevated_spans_s") or []
    if spans:
        from mjxrestore.motion.support import describe

        hint += (f". The input is off the floor for longer than a jump at {describe(spans)} "
                 "(it rests on something the simulation lacks, or floats): no setting makes the "
                 "simulated body follow it up there")
    return hint


RESTORE_FILES = ("restored.npz", "restored.bvh", "summary.json", "config.yaml")


def _video_inputs(args) -> list:
    """The files restore and correct read (config files too: `-c out/config.yaml` with
    `--out out --force` must not write over the config it reads)."""
    return [args.input, args.masks, args.keypoints, args.camera, getattr(args, "policy", None),
            args.smpl_model, *args.config]


def cmd_restore(args) -> int:
    from mjxrestore.pipeline import restore

    check_folder(args.out, _video_inputs(args), args.force, writes=RESTORE_FILES)
    cfg = _load_cfg(args)
    try:
        r = restore(args.input, masks=args.masks, keypoints=args.keypoints, camera=args.camera,
                    policy=args.policy or None, config=cfg, out_dir=args.out,
                    smpl_model=args.smpl_model, load_options=_load_options(args))
    except Stopped as e:
        raise Stopped(e.signum, f"{e}: nothing written to {args.out} (the clip was not "
                      f"finished); run the same command again (the compilation cache keeps "
                      f"its programs)") from None
    before, after = r.summary["physical_before"], r.summary["physical_after"]
    print(f"restored {args.input} -> {', '.join(r.files.values())}")
    print(f"  success {r.summary['success']}, {r.summary['iterations']} iterations, tracked "
          f"{r.summary['tracked_fraction'] * 100:.0f}% of the clip")
    hint = restore_hint(r.summary, cfg.adapt.max_iters)
    if hint:
        print(hint)
    force = r.summary.get("residual_force_n")
    if force is not None:
        print(f"  residual root force used: mean {force['mean']:.0f} N, max {force['max']:.0f} N")
    sim = r.summary.get("physical_simulated") or {}
    partial = sim and sim["frames"] < r.summary["frames"]
    units = {"gp": "mm", "gp_all": "mm", "float": "mm", "fs": "mm/frame", "sp": "mm"}
    print(f"  {'metric':<14} {'input':>9}    {'restored':>9}" + (
        f"  {'simulated ' + str(sim['frames']) + ' frames':>22}" if partial else ""))
    for k in sorted(before):
        if isinstance(before[k], float):
            line = f"  {k:<14} {before[k]:9.2f} -> {after[k]:9.2f}"
            if partial:
                line += f"  {sim[k]:22.2f}"
            print(line + (f"  {units[k]}" if k in units else ""))
    return 0


def cmd_restore_many(args) -> int:
    from mjxrestore.pipeline import restore_many

    # Overrides (key=value) may follow the inputs directly: both are positional (those after an
    # option are already in args.overrides, see `main`).
    inputs, given = _split_overrides(args.inputs)
    args.overrides = given + list(args.overrides)
    if not inputs:
        print("mjxrestore restore-many: error: no input files or folders given", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out).resolve()
    for folder in (pathlib.Path(i) for i in inputs):
        if folder.is_dir() and folder.resolve() in out.parents:
            print(f"mjxrestore restore-many: error: {args.out}: inside the input folder {folder}, "
                  f"whose scan (recursive) would take the restored clips for inputs; choose an "
                  f"--out outside it", file=sys.stderr)
            return 2
    check_folder(args.out, inputs + [args.policy, args.smpl_model], args.force,
                 skip_existing=args.skip_existing)
    cfg = _load_cfg(args)
    failed: list[dict] = []
    results = restore_many(inputs, policy=args.policy or None, config=cfg, out_dir=args.out,
                           slots=args.slots or None, smpl_model=args.smpl_model,
                           skip_existing=args.skip_existing,
                           group_lengths=not args.one_program, keep_going=args.keep_going,
                           failed=failed, load_options=_load_options(args))
    for f in failed:
        print(f"failed (left out, --keep-going): {f['error']}")
    if not results:
        print(f"restore-many: every clip was restored before in {args.out}: nothing to do")
        return 0
    width = max(len(r.summary["input"]) for r in results)
    print(f"{'input':<{width}}  success  iters  tracked  adapt s  GP mm  FS mm/frame "
          f"(before -> after)")
    for r in results:
        s, b, a = r.summary, r.summary["physical_before"], r.summary["physical_after"]
        print(f"{s['input']:<{width}}  {int(s['success']):>7}  {s['iterations']:>5}  "
              f"{s['tracked_fraction'] * 100:6.0f}%  {s['adapt_wall_time_s']:7.1f}  "
              f"{b['gp']:.1f} -> {a['gp']:.1f}  {b['fs']:.1f} -> {a['fs']:.1f}")
    ok = sum(int(r.summary["success"]) for r in results)
    res = results[0].adapt
    print(f"restored {len(results)} clips ({ok} tracked to the end) in "
          f"{res.batch_wall_time_s:.1f} s (+{res.compile_time_s:.1f} s compile) -> {args.out}")
    return 0


def cmd_correct(args) -> int:
    from mjxrestore.pipeline import correct_only

    if args.masks is None and args.keypoints is None:
        print("mjxrestore correct: error: neither --masks nor --keypoints given: nothing to check "
              f"{args.input} against", file=sys.stderr)
        return 2
    check_folder(args.out, _video_inputs(args) + [args.model], args.force,
                 writes=("corrected.npz", "corrected.bvh", "correction.json"))
    cfg = _load_cfg(args)
    _, summary, files = correct_only(args.input, masks=args.masks, keypoints=args.keypoints,
                                     camera=args.camera, model=args.model, config=cfg,
                                     out_dir=args.out, smpl_model=args.smpl_model,
                                     load_options=_load_options(args))
    before, after = summary["physical_before"], summary["physical_after"]
    print(f"corrected {args.input} -> {', '.join(files.values())}")
    for k in sorted(before):
        if isinstance(before[k], float):
            print(f"  {k:<14} {before[k]:9.2f} -> {after[k]:9.2f}")
    return 0


def _add_force_arg(p, what: str = "an existing output"):
    p.add_argument("--force", action="store_true", help=f"write over {what} (an input is "
                   "never written over)")


def _add_video_args(p):
    """INPUT, --out and the video's signals (restore and correct)."""
    p.add_argument("input")
    p.add_argument("--out", required=True, help="output folder (new or empty; see --force)")
    _add_force_arg(p, "the files of an earlier run in a folder that is not empty")
    p.add_argument("--masks", default=None, help="folder of per-frame PNGs or an npz [T,H,W]")
    p.add_argument("--keypoints", default=None, help="COCO-17 keypoints (npz or JSON)")
    p.add_argument("--camera", default=None,
                   help="camera intrinsics/extrinsics (npz or JSON; default: the clip's)")


def _add_smpl_and_config_args(p):
    p.add_argument("--smpl-model", default=None,
                   help="SMPL/SMPL-H model file (npz/pkl): physical metrics on its mesh instead "
                   "of the humanoid's capsules")
    _add_config_args(p)


def _add_config_args(p):
    p.add_argument("-c", "--config", action="append", default=[],
                   help="YAML config file or name under configs/ (repeatable)")
    p.add_argument("overrides", nargs="*", help="dotted overrides key=value")


def _add_output_args(p, top: bool = False):
    """-q / -v, the log level (`progress.setup_logging`): on the parser (`mjxrestore -q
    restore ...`) and on every command (`mjxrestore restore ... -q`); a command's own flag
    leaves the one given before it alone unless given itself."""
    default = 0 if top else argparse.SUPPRESS
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", dest="verbosity", action="store_const", const=-1,
                   default=default, help="only warnings, errors and the command's results: no "
                   "progress lines or bars")
    g.add_argument("-v", "--verbose", dest="verbosity", action="store_const", const=1,
                   default=default, help="debug lines too, and XLA's own log (its slow-compile "
                   "alarms), which is quiet otherwise")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mjxrestore", description="Physically plausible human motion from video capture.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)

    parser.add_argument("--version", action="version", version=f"mjxrestore {__version__}")
    _add_output_args(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="summarise a motion file (fps, length, root path, feet, NaN)")
    p.add_argument("clip")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    _add_format_args(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("rig-map", help="print the joint map a BVH file imports with (the "
                       "built-in or automatic one), as YAML to edit and pass back with --rig-map")
    p.add_argument("bvh")
    p.add_argument("--rig-map", default=None,
                   help="start from this map (YAML file or built-in name) instead")
    p.set_defaults(func=cmd_rig_map)

    p = sub.add_parser("convert", help="convert any supported motion file to a clip file "
                       "(.npz), AMASS-style npz (.amass.npz) or SMPL-24 BVH (.bvh)")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--fps", type=float, default=30.0, help="target fps (0 keeps the source rate)")
    p.add_argument("--no-ground-align", action="store_true",
                   help="keep the source's vertical placement")
    p.add_argument("--mirror", action="store_true", help="swap left and right")
    _add_force_arg(p)
    _add_format_args(p)
    p.set_defaults(func=cmd_convert)

    for name, func, text in (("config", cmd_config, "print the resolved config"),
                             ("sweep", cmd_sweep, "list (and validate) the runs of a sweep grid")):
        p = sub.add_parser(name, help=text)
        p.add_argument("-c", "--config", action="append", default=[],
                       help="YAML config file or name under configs/ (repeatable)")
        if name == "sweep":
            p.add_argument("--file", default=None, help="sweep file (YAML: grid: {key: [..]}, "
                           "points: [[k=v, ..], ..], overrides: [k=v, ..])")
        p.add_argument("overrides", nargs="*", help="dotted overrides key=value "
                       "(sweep: key=v1,v2 for a grid axis)")
        p.set_defaults(func=func)

    p = sub.add_parser("render", help="render one clip, or two side by side, to .mp4 or .gif "
                       "(headless OpenGL: EGL, else OSMesa)")
    p.add_argument("clips", nargs="+", metavar="CLIP", help="one or two (or more) motion files")
    p.add_argument("--out", required=True, help="output video (.mp4 or .gif)")
    p.add_argument("--fps", type=float, default=0.0, help="resample to this rate (0: the clip's)")
    p.add_argument("--width", type=int, default=480, help="pixels per panel")
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--labels", default=None, help="comma-separated panel labels")
    p.add_argument("--follow", choices=["first", "each"], default="first",
                   help="camera: follow the first clip's pelvis in every panel, or each its own")
    p.add_argument("--distance", type=float, default=4.0, help="camera distance (m)")
    p.add_argument("--elevation", type=float, default=-15.0, help="camera elevation (degrees)")
    p.add_argument("--azimuth", type=float, default=None,
                   help="camera azimuth (degrees; default: the first clip's side)")
    p.add_argument("--gl", choices=["egl", "osmesa"], default=None,
                   help="OpenGL backend (default: MUJOCO_GL, else EGL, then OSMesa, the first "
                   "that works)")
    _add_force_arg(p)
    _add_format_args(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("plot", help="diagnostic plots: feet, root, scores (OKS/MPS), metrics, clip")
    kinds = p.add_subparsers(dest="kind", required=True)
    for kind, text in (("feet", "sole heights and contacts per clip"),
                       ("root", "pelvis and lowest-point height, clips overlaid"),
                       ("scores", "per-frame OKS and mask share against video signals"),
                       ("clip", "skeleton snapshots, path and heights of one clip")):
        k = kinds.add_parser(kind, help=text)
        k.add_argument("clips", nargs="+", metavar="CLIP")
        k.add_argument("--out", required=True, help="output .png")
        _add_force_arg(k)
        k.add_argument("--labels", default=None,
                       help="comma-separated labels (default: file names)")
        k.add_argument("--title", default=None)
        if kind == "feet":
            k.add_argument("--threshold", type=float, default=0.03, help="contact height (m)")
        if kind == "scores":
            k.add_argument("--signals", required=True, help="npz with keypoints, masks, cam_K, "
                           "cam_R, cam_t (optional flawed): benchmark --save-clips' signals.npz")
        _add_format_args(k)
        k.set_defaults(func=cmd_plot)
    k = kinds.add_parser("metrics", help="bars of a benchmark table, one row per bar")
    k.add_argument("table", help="benchmark summary.json (or a clip's clips/<name>.json)")
    k.add_argument("--out", required=True, help="output .png")
    _add_force_arg(k)
    k.add_argument("--metrics", default=None, help="comma-separated metric keys")
    k.add_argument("--title", default=None)
    k.set_defaults(func=cmd_plot)

    p = sub.add_parser("benchmark", help="degrade clips, run restoration stages, write the table "
                       "(table.md, table.csv, summary.json, clips/<name>.json)")
    p.add_argument("--clips", nargs="+", default=None,
                   help="motion files (default: every clip shipped in mjxrestore/data/motions)")
    p.add_argument("--degrade", default="default", choices=["clean", "mild", "default", "hard"],
                   help="degradation preset (clean: the clips as they are, to see what the "
                   "simulation does to clean mocap)")
    p.add_argument("--stages", default="none",
                   help="comma-separated stages; 'none' is the degraded input, 'a+b' chains "
                   "(e.g. none,ptm,mcm+ptm)")
    p.add_argument("--out", required=True, help="output folder (new or empty; see --force)")
    _add_force_arg(p, "the files of an earlier run in a folder that is not empty")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--max-frames", type=int, default=0, help="keep the first N frames (0: all)")
    p.add_argument("--save-clips", action="store_true",
                   help="also write clips/<name>/{clean,input,<stage>}.npz and signals.npz")
    p.add_argument("--smpl-model", default=None,
                   help="SMPL/SMPL-H model file (npz/pkl): physical metrics on its mesh instead "
                   "of the humanoid's capsules")
    _add_config_args(p)  # the stages' settings: adapt.* (ptm), correct.* (mcm)
    p.set_defaults(func=cmd_benchmark)
    p = sub.add_parser("pretrain", help="pre-train the imitation controller (PPO+AMP); "
                       "key=v1,v2 overrides run a sweep, one run each")
    _add_force_arg(p, "a run_dir that holds a run (train.resume=true goes on with it instead)")
    p.add_argument("--file", default=None, help="sweep file (YAML: grid, points, overrides; "
                   "the command line's overrides apply to every run)")
    _add_config_args(p)
    p.set_defaults(func=cmd_pretrain)

    p = sub.add_parser("eval-policy", help="deterministic rollouts of a policy from frame 0 of "
                       "each clip: success rate, MPJPE_g, MPJPE, PA-MPJPE")
    p.add_argument("policy", help="policy export (policy.msgpack)")
    p.add_argument("--clips", nargs="*", default=[], help="motion files (default: shipped)")
    p.add_argument("--held-out", action="store_true",
                   help="evaluate on the shipped held-out split (motion.clip_set.HELD_OUT_SPLIT: CMU "
                   "01_01, run, dance_b, spinkick, face-up get-up), what a controller trained "
                   "with train.holdout on it has not seen")
    p.add_argument("--json", default=None, help="also write the results here (.json)")
    _add_force_arg(p)
    p.add_argument("--config-humanoid", action="store_true",
                   help="simulate the humanoid of the config (-c, humanoid.* overrides) instead "
                   "of the one the policy was trained on")
    _add_config_args(p)
    p.set_defaults(func=cmd_eval_policy)

    p = sub.add_parser("adapt", help="test-time adaptation of the controller to one clip")
    p.add_argument("clip")
    p.add_argument("--out", required=True, help="restored clip (.npz, .bvh, .amass.npz)")
    p.add_argument("--policy", default=None, help="policy export to start from (default: the "
                   "shipped controller)")
    p.add_argument("--save-policy", default=None, help="write the adapted policy here "
                   "(.msgpack)")
    _add_force_arg(p)
    _add_format_args(p)
    _add_config_args(p)
    p.set_defaults(func=cmd_adapt)

    p = sub.add_parser("train-inbetween", help="train the mask-conditioned diffusion "
                       "in-betweener of motion correction (orbax checkpoints in out_dir)")
    _add_force_arg(p, "an out_dir that holds a run (resume=true goes on with it instead)")
    _add_config_args(p)
    p.set_defaults(func=cmd_train_inbetween)

    p = sub.add_parser("restore", help="the main job: correct (with masks/keypoints), adapt, "
                       "write the restored clip (npz + BVH) and a metrics summary")
    _add_video_args(p)
    p.add_argument("--policy", default=None,
                   help="policy export (default: the shipped default controller)")
    _add_format_args(p)
    _add_smpl_and_config_args(p)
    p.set_defaults(func=cmd_restore)

    p = sub.add_parser("restore-many", help="adapt many clips at once (one program per length "
                       "class; no motion correction): <out>/<clip>/restored.npz, .bvh, "
                       "summary.json and <out>/summary.json")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="motion files and/or folders of them; config overrides key=value may "
                   "follow")
    p.add_argument("--out", required=True, help="output folder (new or empty; see --force and "
                   "--skip-existing)")
    _add_force_arg(p, "the clips of an earlier run in a folder that is not empty")
    p.add_argument("--keep-going", action="store_true",
                   help="a motion file that fails to load is left out (listed as failed in "
                   "summary.json) instead of stopping the run before it starts")
    p.add_argument("--slots", type=int, default=8,
                   help="clips adapted at once (each with adapt.num_envs envs), the others "
                   "waiting for a slot that a finished clip leaves (default 8; 0: all at once)")
    p.add_argument("--skip-existing", action="store_true",
                   help="leave out clips already restored in --out (their summary.json is "
                   "there): an interrupted run goes on where it stopped")
    p.add_argument("--one-program", action="store_true",
                   help="adapt every clip in one program, padded to the longest clip (default: "
                   "one program per length class, each clip padded to less than twice its "
                   "length; one compilation instead of several)")
    p.add_argument("--policy", default=None,
                   help="policy export (default: the shipped default controller)")
    p.add_argument("--smpl-model", default=None,
                   help="SMPL/SMPL-H model file: physical metrics on its mesh")
    _add_format_args(p)
    p.add_argument("-c", "--config", action="append", default=[],
                   help="YAML config file or name under configs/ (repeatable)")
    p.set_defaults(func=cmd_restore_many, overrides=[])

    p = sub.add_parser("correct", help="motion correction alone (no controller): flagged frames "
                       "regenerated and fitted to the keypoints; writes corrected.npz/.bvh and "
                       "correction.json")
    _add_video_args(p)
    p.add_argument("--model", default=None, help="in-betweener model folder: repair with it "
                   "(guarded per segment) instead of slerp")
    _add_format_args(p)
    _add_smpl_and_config_args(p)
    p.set_defaults(func=cmd_correct)
    for p in [*sub.choices.values(), *kinds.choices.values()]:
        _add_output_args(p)
    return parser


# Commands that compile MJX or network programs: they run with JAX's persistent compilation
# cache on (mjxrestore.compile_cache), so a second run of the same settings skips most compiling.
COMPILING_COMMANDS = ("benchmark", "pretrain", "eval-policy", "adapt", "train-inbetween",
                      "restore", "restore-many", "correct")


def _compile_cache() -> None:
    try:
        enable_compilation_cache()
    except OSError as e:  # an unwritable cache directory costs speed, not the run
        log.warning(f"compilation cache off ({e}; set {ENV_VAR} to a writable directory, or to "
                    f"'' to silence this)")


# Commands that stop cleanly on Ctrl-C / SIGTERM (`stopping.StopOnSignal`): where they stop,
# or with a message when they stop at once. The trainers (pretrain, train-inbetween) hold their
# own `GracefulStop` and report an early stop through `stopping.note_early_stop`.
STOPPABLE = {
    "restore": ("the next adaptation iteration", ""),
    "restore-many": ("the next adaptation iteration", ""),
    "adapt": ("the next adaptation iteration", ""),
    "benchmark": ("the next adaptation iteration or clip", ""),
    "correct": ("", "nothing written (the correction was not finished); run the same "
                "command again"),
}


def os_error_line(e: OSError) -> str:
    """One line for an OSError: the path(s) and the reason, without Python's error class."""
    paths = " -> ".join(str(p) for p in (e.filename, e.filename2) if p is not None)
    reason = e.strerror or str(e)
    return f"{paths}: {reason}" if paths else reason


def main(argv=None) -> int:
    parser = build_parser()
    # Overrides may come after options (`restore clip --out o adapt.num_envs=8`); argparse leaves
    # such trailing positionals unparsed, so they are added to the command's overrides here.
    args, extra = parser.parse_known_args(argv)
    if extra:
        if hasattr(args, "overrides") and all("=" in e and not e.startswith("-") for e in extra):
            args.overrides = list(args.overrides) + extra
        else:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    restore_logging = setup_logging(args.verbosity)
    try:
        return _run(args)
    finally:
        restore_logging()


def _run(args) -> int:
    """The command of `args`, under the exit-code contract of `main`."""
    quiet_xla(show=args.verbosity > 0)
    if args.command in COMPILING_COMMANDS:
        _compile_cache()
    who = f"mjxrestore {args.command}"
    outputs.forget_created()
    stopping.take_early_stop()
    boundary, at_once = STOPPABLE.get(args.command, (None, ""))
    guard = (stopping.StopOnSignal(args.command, boundary, at_once) if boundary is not None
             else contextlib.nullcontext())
    # Everything a user did (a bad input, a bad output, a stop) ends in one line and an exit code
    # a script can rely on: 2 for an error, 128 + the signal for a stop (130 Ctrl-C, 143 SIGTERM).
    try:
        with guard:
            code = args.func(args)
            signum = stopping.requested()
        if signum is not None:  # a stop that came after the last boundary: the work is done
            print(f"{who}: {signal.Signals(signum).name} came after the last clip: everything "
                  f"was finished and written", file=sys.stderr)
            return 128 + signum
        early = stopping.take_early_stop()
        if early is not None:
            print(f"{who}: stopped by {signal.Signals(early[0]).name} before the end: {early[1]}",
                  file=sys.stderr)
            return 128 + early[0]
        return code
    except stopping.Stopped as e:
        outputs.remove_created()
        print(f"{who}: stopped by {signal.Signals(e.signum).name}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        outputs.remove_created()
        print(f"{who}: interrupted (Ctrl-C): files written before are kept whole (every write "
              f"is a temporary file renamed when complete)", file=sys.stderr)
        return 130
    # Bad input (ClipError, ConfigError and OutputError are ValueErrors; `correct` raises
    # ValueError naming the clip and field, e.g. a camera missing): the message, not a traceback.
    except ValueError as e:
        outputs.remove_created()
        print(f"{who}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a path that cannot be read or written: the path and the reason
        outputs.remove_created()
        print(f"{who}: error: {os_error_line(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
