"""Writing clips to other tools' formats: AMASS-style SMPL npz, BVH, and the project's own npz.

`save_amass` is the inverse of `formats.smpl.load_amass`: reading its file back gives the same
motion. All writes are atomic (a failure leaves no partial file). Importing this module (the motion
package does) registers the BVH and AMASS writers with `Clip.save`.
"""

from __future__ import annotations

import os

import numpy as np

from mjxrestore.motion.clip import Clip, register_writer
from mjxrestore.outputs import CLIP_KINDS, atomic_savez, kind_of


def save_amass(clip: Clip, path, model=None, gender=None) -> str:
    """AMASS-style npz: `poses` [T, 72] SMPL axis-angle in AMASS's z-up world, `trans` [T, 3],
    `betas` (the clip's, else 10 zeros), `mocap_framerate`, `gender` (argument, else
    meta["gender"], else "neutral").

    The SMPL pelvis J0 (trans = pelvis - J0) comes from `model` at the clip's betas when given,
    else the mean-shape value, exactly as `load_amass` assumes when reading.
    """
    # local (as in `_save_bvh`): `import mjxrestore` imports this module (motion/__init__), and
    # the formats import jaxlie and with it Flax (0.3 s, +15 % on its import time)
    from mjxrestore.motion.formats.smpl import clip_to_smpl

    path = os.fspath(path)
    if not path.endswith(".npz"):
        raise ValueError(f"{path}: an AMASS file must end with .npz (e.g. walk.amass.npz)")
    root, body, trans = clip_to_smpl(clip, world="z", model=model)
    betas = np.zeros(10) if clip.betas is None else np.asarray(clip.betas, np.float64)
    gender = gender or str(clip.meta.get("gender", "neutral"))
    arrays = {
        "poses": np.concatenate([root, body], axis=1).astype(np.float64),
        "trans": trans.astype(np.float64),
        "betas": betas,
        "mocap_framerate": np.array(float(clip.fps)),
        "gender": np.array(gender),
        "surface_model_type": np.array("smpl"),
    }
    atomic_savez(path, arrays)
    return path


def save_any(clip: Clip, path, **kw) -> str:
    """Save by extension: `.amass.npz` -> `save_amass`, `.bvh` -> `formats.bvh.save_bvh`,
    other `.npz` -> `Clip.save` (the project's clip file)."""
    path = os.fspath(path)
    kind = kind_of(path, CLIP_KINDS, "motion file")  # an unknown extension is an error
    if kind == "amass":
        return save_amass(clip, path, **kw)
    if kind == "bvh":
        return _save_bvh(clip, path, **kw)
    if kw:
        raise ValueError(f"{path}: options {sorted(kw)} do not apply to mjxrestore clip files")
    return clip.save(path)


def _save_bvh(clip: Clip, path, **kw) -> str:
    from mjxrestore.motion.formats.bvh import save_bvh  # local: import time, see save_amass

    save_bvh(clip, path, **kw)
    return path


register_writer("amass", save_amass)
register_writer("bvh", _save_bvh)
