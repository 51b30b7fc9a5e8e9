"""`DegradeConfig`: the strength of every video-capture flaw, plain Python scalars (OmegaConf).

Amplitudes are multiplied by `strength` (0 gives the clean clip back, including clean keypoints);
time scales are in frames (jitter) or seconds (slow drifts). Presets: clean, mild, default, hard.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class DegradeConfig:
    strength: float = 1.0  # multiplies every amplitude and the burst rate; 0 = identity

    # High-frequency jitter, temporally correlated over `jitter_frames` (Gaussian kernel sigma).
    rot_jitter_deg: float = 2.0  # std per axis-angle component of every joint's local rotation
    root_jitter_m: float = 0.01  # std per axis of the root position
    jitter_frames: float = 1.5

    # Slow errors (Gaussian kernel sigma `drift_seconds`).
    depth_drift_m: float = 0.10  # std of the root offset along the camera ray (depth ambiguity)
    vertical_offset_m: float = 0.04  # std of the vertical offset (floating / ground penetration)
    drift_seconds: float = 1.0

    # Foot skating: while a foot is planted (clean clip), the root slides with a slowly varying
    # horizontal velocity of this std (m/s); the slide made so far decays (in contact) with time
    # constant `skate_leak_seconds`, so it stays bounded on long clips (0: no decay, a random walk).
    skate_speed: float = 0.15
    skate_leak_seconds: float = 3.0
    contact_height_m: float = 0.03  # sole point below this height = planted

    # Flawed-frame bursts: starts per second, lengths uniform in [min, max] frames, kind weights.
    burst_rate: float = 0.5
    burst_min_frames: int = 2
    burst_max_frames: int = 15
    w_swap: float = 1.0  # left/right legs or arms swapped
    w_flip_knee: float = 1.0  # a knee bent the wrong way
    w_flip_elbow: float = 1.0  # an elbow bent the wrong way
    w_collapse: float = 1.0  # the pose crumples toward a folded pose
    w_root_jump: float = 1.0  # the root jumps away
    flip_deg: float = 50.0  # hyper-extension beyond straight of a flipped knee/elbow
    collapse_fraction: float = 0.8  # slerp fraction toward the folded pose
    root_jump_m: float = 0.35

    # Video signals made from the clean clip.
    image_width: int = 192
    image_height: int = 144
    fov_deg: float = 55.0
    camera_distance_m: float = 3.0
    camera_height_m: float = 1.3
    camera_orbit_deg: float = 40.0  # azimuth swept around the subject over the clip
    camera_follow_seconds: float = 1.0  # smoothing of the subject position the camera looks at
    kp_noise_px: float = 1.5  # std of the 2D detection noise per coordinate
    kp_dropout: float = 0.05  # probability that a keypoint is missed (confidence 0)
    kp_side_swap: float = 0.0  # probability that a frame's detections swap left and right

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise ValueError(f"DegradeConfig: field '{f.name}' must be a non-negative number, "
                                 f"got {v!r}")
        if self.burst_min_frames < 1 or self.burst_max_frames < self.burst_min_frames:
            raise ValueError("DegradeConfig: fields 'burst_min_frames'/'burst_max_frames' must "
                             f"satisfy 1 <= min <= max, got {self.burst_min_frames}, "
                             f"{self.burst_max_frames}")
        if self.image_width < 2 or self.image_height < 2 or not 0 < self.fov_deg < 180:
            raise ValueError("DegradeConfig: fields 'image_width', 'image_height' must be >= 2 and "
                             f"'fov_deg' in (0, 180), got {self.image_width}, {self.image_height}, "
                             f"{self.fov_deg}")
        if self.kp_dropout > 1 or self.collapse_fraction > 1 or self.kp_side_swap > 1:
            raise ValueError("DegradeConfig: fields 'kp_dropout', 'kp_side_swap' and "
                             "'collapse_fraction' must be in [0, 1], got "
                             f"{self.kp_dropout}, {self.kp_side_swap}, {self.collapse_fraction}")

    def replace(self, **changes) -> "DegradeConfig":
        return dataclasses.replace(self, **changes)

    def split(self) -> tuple[tuple[tuple[str, float], ...], dict[str, float]]:
        """(static, params): the fields that fix array shapes (kernel lengths, image size) as a
        hashable tuple of pairs, and every other field as a dict of floats to be traced, so that a
        sweep over amplitudes reuses one compiled program."""
        static = tuple((n, getattr(self, n)) for n in STATIC_FIELDS)
        params = {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)
                  if f.name not in STATIC_FIELDS}
        return static, params


# Fields that determine shapes; all others are traced amplitudes, rates and camera settings.
STATIC_FIELDS = ("jitter_frames", "drift_seconds", "camera_follow_seconds", "image_width",
                 "image_height")


_PRESET_SCALE = {"clean": 0.0, "mild": 0.4, "default": 1.0, "hard": 2.0}
PRESETS = tuple(_PRESET_SCALE)


def preset(name: str) -> DegradeConfig:
    """The named preset `mild`, `default` or `hard`: default amplitudes scaled by 0.4, 1, 2;
    `clean` (0) gives the clip back unchanged with clean video signals, so that the benchmark
    measures what the simulation itself does to clean mocap."""
    if name not in _PRESET_SCALE:
        raise ValueError(f"degrade preset: expected one of {sorted(_PRESET_SCALE)}, got {name!r}")
    return DegradeConfig(strength=_PRESET_SCALE[name])
