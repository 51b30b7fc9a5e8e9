"""Plot retargeted clips so that a person can look at them.

  python experiments/plot_clip.py mjxrestore/data/motions/deepmimic/humanoid3d_backflip.txt
  python experiments/plot_clip.py --all --out-dir outputs/plots   # every shipped clip
"""

from __future__ import annotations

import argparse
import glob
import os

from mjxrestore.motion.io import load_clip
from mjxrestore.viz.skeleton_plot import plot_clip

SHIPPED = os.path.join(os.path.dirname(__file__), "..", "mjxrestore", "data", "motions")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("clips", nargs="*")
    ap.add_argument("--all", action="store_true", help="plot every shipped clip")
    ap.add_argument("--out-dir", default="outputs/plots")
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    clips = list(args.clips)
    if args.all:
        clips += sorted(glob.glob(os.path.join(SHIPPED, "deepmimic", "*.txt")))
        clips += sorted(glob.glob(os.path.join(SHIPPED, "cmu", "*.bvh")))
    if not clips:
        ap.error("give clip files or --all")
    for path in clips:
        clip = load_clip(path, fps=args.fps, ground_align=True)
        out = os.path.join(args.out_dir, os.path.splitext(os.path.basename(path))[0] + ".png")
        print(plot_clip(clip, out))


if __name__ == "__main__":
    main()
