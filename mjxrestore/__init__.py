"""mjxrestore: physically plausible 3D human motion from video motion capture (JAX + MuJoCo MJX).

Public entry points (more arrive with their modules: pretrain, adapt, correct, restore):
  load_clip(path, **fmt) -> Clip     read any supported motion file as a SMPL-24 clip
  Clip                               the motion pytree; Clip.save(path)
"""

from mjxrestore.motion.clip import Clip, ClipError
from mjxrestore.motion.io import detect_format, load_clip

__all__ = ["Clip", "ClipError", "detect_format", "load_clip"]
__version__ = "0.1.0"
