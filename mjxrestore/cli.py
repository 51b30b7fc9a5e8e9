"""The `mjxrestore` command. Thin: parses arguments, loads configs, calls the library."""

from __future__ import annotations

import argparse
import json
import sys

EPILOG = """examples:
  mjxrestore info mjxrestore/data/motions/deepmimic/humanoid3d_walk.txt
  mjxrestore convert mjxrestore/data/motions/cmu/01_01.bvh walk.npz --fps 30
  mjxrestore convert walk.npz walk.bvh
  mjxrestore config -c cpu humanoid.contact_mode=floor
  mjxrestore sweep humanoid.timestep=0.005,0.0083 humanoid.iterations=2,4
"""


def _add_format_args(p):
    p.add_argument("--format", default=None,
                   help="input format (clip, amass, gvhmr, tram, bvh, deepmimic); detected if omitted")
    p.add_argument("--rig-map", default=None,
                   help="BVH: YAML file mapping SMPL joint names to the rig's joint names")
    p.add_argument("--which", default=None, choices=["global", "incam"],
                   help="GVHMR: which parameter set to read (default global)")


def _format_kwargs(args) -> dict:
    kw = {}
    if args.rig_map:
        kw["rig_map"] = args.rig_map
    if args.which:
        kw["which"] = args.which
    return kw


def cmd_info(args) -> int:
    from mjxrestore.motion.io import clip_summary, load_clip

    clip = load_clip(args.clip, format=args.format, **_format_kwargs(args))
    s = clip_summary(clip)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    rows = [
        ("file", args.clip), ("format", s["source_format"]), ("fps", f"{s['fps']:g}"),
        ("length", f"{s['frames']} frames, {s['duration_s']:.2f} s"),
        ("joints", f"{s['joints']} (SMPL-24)"),
        ("root path length", f"{s['root_path_length_m']:.3f} m (horizontal)"),
        ("root height", f"{s['root_height_range_m'][0]:.3f} .. {s['root_height_range_m'][1]:.3f} m"),
        ("min foot height", f"{s['min_foot_height_m'] * 100:.1f} cm (sole)"),
        ("bone length spread", f"{s['bone_length_spread_m'] * 1000:.3f} mm"),
        ("NaN/inf", "none" if s["finite"] else "FOUND"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0 if s["finite"] else 1


def cmd_convert(args) -> int:
    from mjxrestore.motion.io import load_clip
    from mjxrestore.motion.processing import mirror

    clip = load_clip(args.input, format=args.format, fps=args.fps or None,
                     ground_align=not args.no_ground_align, **_format_kwargs(args))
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mjxrestore", description="Physically plausible human motion from video capture.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="summarise a motion file (fps, length, root path, feet, NaN)")
    p.add_argument("clip")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    _add_format_args(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert any supported motion file to a clip file "
                       "(.npz), AMASS-style npz (.amass.npz) or SMPL-24 BVH (.bvh)")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--fps", type=float, default=30.0, help="target fps (0 keeps the source rate)")
    p.add_argument("--no-ground-align", action="store_true",
                   help="keep the source's vertical placement")
    p.add_argument("--mirror", action="store_true", help="swap left and right")
    _add_format_args(p)
    p.set_defaults(func=cmd_convert)

    for name, func, text in (("config", cmd_config, "print the resolved config"),
                             ("sweep", cmd_sweep, "list (and validate) the runs of a sweep grid")):
        p = sub.add_parser(name, help=text)
        p.add_argument("-c", "--config", action="append", default=[],
                       help="YAML config file or name under configs/ (repeatable)")
        if name == "sweep":
            p.add_argument("--file", default=None, help="sweep file (YAML with grid: {key: [..]})")
        p.add_argument("overrides", nargs="*", help="dotted overrides key=value "
                       "(sweep: key=v1,v2 for a grid axis)")
        p.set_defaults(func=func)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from mjxrestore.config import ConfigError
    from mjxrestore.motion.clip import ClipError

    try:
        return args.func(args)
    except (ClipError, ConfigError, FileNotFoundError) as e:
        print(f"mjxrestore {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
