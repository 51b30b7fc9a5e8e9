"""Write the shipped degraded example: a clip as a monocular video-capture tool would give it, with
the video signals `mjxrestore restore` takes (human masks, COCO-17 keypoints; the camera rides in
the clip's extras), so that the README's main job shows a restoration rather than a clean clip
simulated.

The degradation is `mjxrestore benchmark`'s for the clip and seed (`mjxrestore.degrade`, preset
`default`, key fold_in(key(seed), crc32(name))), so the example is one row of the benchmark
(`mjxrestore benchmark --seed 3`) and its truth is the shipped clean clip. The masks are stored at the degradation's image size,
compressed.

  python experiments/make_degraded_example.py            # rewrite mjxrestore/data/examples/walk_degraded
  python experiments/make_degraded_example.py --out /tmp/ex --clip .../humanoid3d_run.txt
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjxrestore.bench.harness import degrade_key  # noqa: E402
from mjxrestore.degrade import degrade, preset  # noqa: E402
from mjxrestore.motion.io import load_clip  # noqa: E402
from mjxrestore.outputs import atomic_savez, atomic_write_text  # noqa: E402

DEFAULT_CLIP = REPO / "mjxrestore/data/motions/deepmimic/humanoid3d_walk.txt"
DEFAULT_OUT = REPO / "mjxrestore/data/examples/walk_degraded"


def make_example(clip_path, out, preset_name: str = "default", seed: int = 3,
                 fps: float = 30.0) -> dict:
    """Degrade the clip and write motion.npz, masks.npz, keypoints.npz and example.json to `out`;
    returns example.json's content (what was done, the flawed frames)."""
    clean = load_clip(clip_path, fps=fps, ground_align=True)
    key = degrade_key(seed, clean.name)
    bad, info = degrade(clean, preset(preset_name), key)
    info = jax.device_get(info)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bad = bad.replace(meta={**dict(bad.meta), "name": f"{clean.name}_degraded"})
    bad.save(str(out / "motion.npz"))
    atomic_savez(str(out / "masks.npz"), {"masks": np.asarray(info["masks"], bool)},
                 compressed=True)
    atomic_savez(str(out / "keypoints.npz"),
                 {"keypoints": np.asarray(info["keypoints"], np.float32)})
    flawed = np.flatnonzero(np.asarray(info["flawed"])).tolist()
    record = {"source": str(pathlib.Path(clip_path).resolve().relative_to(REPO))
              if pathlib.Path(clip_path).resolve().is_relative_to(REPO) else str(clip_path),
              "degrade_preset": preset_name, "seed": seed, "fps": fps,
              "frames": bad.num_frames, "flawed_frames": flawed,
              "image_size": list(np.asarray(info["masks"]).shape[1:][::-1])}
    atomic_write_text(str(out / "example.json"), json.dumps(record, indent=1) + "\n")
    return record


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--clip", default=str(DEFAULT_CLIP), help="clean motion file")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="example folder")
    ap.add_argument("--preset", default="default", help="degradation preset: mild, default, hard")
    ap.add_argument("--seed", type=int, default=3,
                    help="degradation seed (3: the 1.3-s walk gets an 8-frame collapse burst "
                    "mid-clip; seeds 0 and 1 give it no burst at all)")
    args = ap.parse_args(argv)
    rec = make_example(args.clip, args.out, args.preset, args.seed)
    print(f"wrote {args.out}: {rec['frames']} frames, {len(rec['flawed_frames'])} flawed "
          f"({args.preset}, seed {args.seed})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
