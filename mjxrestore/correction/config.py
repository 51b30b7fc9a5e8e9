"""Plain configs of the motion correction module (MCM): detection, in-betweener model, training.

`CorrectConfig` sets the mismatch detection and how flagged segments are repaired; `InbetweenConfig`
the diffusion in-betweener (features, UNet, ViT mask encoder, schedule, sampler) and its training.
Both are frozen (hashable: static jit arguments) plain dataclasses validated in `__post_init__`, so
that an OmegaConf root schema can hold them (`correct:` and `inbetween:` sections,
configs/inbetween.yaml) and jitted code never sees OmegaConf.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Tuple

PREDICTIONS = ("x0", "eps")
SAMPLERS = ("ddim", "ddpm")
SCHEDULES = ("cosine", "linear")
END_MODES = ("generate", "hold")
METHODS = ("interpolate", "diffusion")


def _check(name: str, ok: bool, field: str, msg: str):
    if not ok:
        raise ValueError(f"{name}: field '{field}': {msg}")


@dataclasses.dataclass(frozen=True)
class CorrectConfig:
    """Mismatch detection thresholds and segment handling (frames at the clip's fps)."""

    # Defaults tuned on the benchmark's degradation (experiments/bench_correct.py, preset default,
    # seeds 0 and 1; seed 2 held out): ~1% of burst-free frames flagged. Distances are metres at
    # the person's depth (pixels / (f / pelvis depth)), after the slow drift is aligned away. The
    # mask tolerance is conservative, so that masks add few false alarms to keypoints; 0.1 suits
    # masks alone (mask-only recall ~0.5 instead of 0.35 there, at 93% instead of 99% precision).
    keypoint_tolerance: float = 0.2  # flawed: a keypoint farther than this (m) from its detection
    oks_threshold: float = 0.5  # ... or a whole-body OKS below this (after drift alignment)
    mask_tolerance: float = 0.15  # ... or a body part on average this far (m) outside the mask
    mask_threshold: float = 0.0  # ... or a share of body-surface points inside below this (0 = off:
    #   the paper's criterion; on the 17 shipped clips 0.6 flags only bursts the OKS signal
    #   finds, false segments 8 -> 10 %, and 0.75 drops precision to 63 %; mask_tolerance is
    #   the mask criterion)
    vis_threshold: float = 0.3  # keypoint confidence above which a keypoint counts as visible
    side_invariant: bool = True  # detections with left and right exchanged (a 2D detector's
    #                              confusion) are no mismatch, in detection and in the fit
    surface_n_along: int = 3  # body-surface sampling (metrics.body.surface_points)
    surface_n_around: int = 6
    align_window: int = 31  # running-median window (frames) of the 2D drift removed; 0 = off
    vote_frames: int = 3  # flagged: most of this many frames around it fail a test (odd)
    dilate: int = 0  # flags grown by this many frames on each side
    merge_gap: int = 2  # segments separated by at most this many clean frames are merged
    min_segment: int = 1  # shorter flagged runs (after dilation) are ignored
    blend_frames: int = 3  # regenerated border frames cross-faded (slerp) into the original
    context_frames: int = 16  # known frames wanted on each side of a segment in the window
    end_mode: str = "generate"  # segment touching a clip end: generate (extrapolate) or hold
    # Repair of the flagged segments: slerp across the gap (the default: held out and on unseen
    # takes it plus the fit beat the shipped in-betweener plus the fit, BENCHMARKS.md) or the
    # diffusion in-betweener, each of whose segments is kept only where it agrees with the video
    # better than the slerp fill (`guard`, mjxrestore.correction.guard). Passing a model to
    # `correct`, or a `model_path`, selects the in-betweener.
    method: str = "interpolate"
    model_path: str = ""  # in-betweener checkpoint; "" = the shipped default model
    guard: bool = True  # per segment, keep the regenerated frames only where the video prefers them
    guard_margin: float = 0.0  # ... by more than this (mean of OKS and mask share, in [0, 1])
    guard_max_root_speed: float = 10.0  # refuse a regenerated segment whose root is faster (m/s)
    guard_max_offset: float = 0.5  # ... or whose joints are on average this far (m) from slerp
    # Keypoint fit of the repaired frames (correction.fit; used when 2D keypoints are given).
    fit_keypoints: bool = True
    fit_steps: int = 500  # Adam steps (0 = off)
    fit_lr: float = 0.02  # Adam step size (radians, metres)
    fit_prior: float = 1e-3  # weight of the squared offsets from the repaired motion (rad^2, m^2)
    fit_smooth: float = 1e-5  # weight of the squared joint accelerations ((m/s^2)^2)
    # Silhouette term of the same fit (used when masks are given, with or without keypoints):
    # weight of the mask chamfer (0 = masks not fitted), mask pixels sampled per frame (spread
    # over the silhouette, `fit.spread_samples`; held out, 48 fit as well as 96 and cost half).
    fit_mask_weight: float = 1.0
    fit_mask_samples: int = 48

    def __post_init__(self):
        n = "CorrectConfig"
        for f in ("oks_threshold", "mask_threshold", "vis_threshold"):
            v = getattr(self, f)
            _check(n, isinstance(v, (int, float)) and 0.0 <= v <= 1.0, f,
                   f"must be in [0, 1], got {v!r}")
        for f in ("keypoint_tolerance", "mask_tolerance"):
            v = getattr(self, f)
            _check(n, isinstance(v, (int, float)) and v > 0, f, f"must be > 0 (metres), got {v!r}")
        _check(n, isinstance(self.vote_frames, int) and self.vote_frames >= 1
               and self.vote_frames % 2 == 1, "vote_frames",
               f"must be an odd integer >= 1, got {self.vote_frames!r}")
        _check(n, isinstance(self.fit_mask_samples, int) and self.fit_mask_samples >= 8,
               "fit_mask_samples", f"must be an integer >= 8, got {self.fit_mask_samples!r}")
        for f in ("guard_max_root_speed", "guard_max_offset"):
            v = getattr(self, f)
            _check(n, isinstance(v, (int, float)) and v > 0, f, f"must be > 0, got {v!r}")
        for f in ("fit_lr", "fit_prior", "fit_smooth", "fit_mask_weight", "guard_margin"):
            v = getattr(self, f)
            _check(n, isinstance(v, (int, float)) and v >= 0, f, f"must be >= 0, got {v!r}")
        _check(n, isinstance(self.fit_steps, int) and self.fit_steps >= 0, "fit_steps",
               f"must be an integer >= 0, got {self.fit_steps!r}")
        for f in ("surface_n_along", "surface_n_around", "min_segment"):
            v = getattr(self, f)
            _check(n, isinstance(v, int) and v >= 1, f, f"must be an integer >= 1, got {v!r}")
        for f in ("align_window", "dilate", "merge_gap", "blend_frames", "context_frames"):
            v = getattr(self, f)
            _check(n, isinstance(v, int) and v >= 0, f, f"must be an integer >= 0, got {v!r}")
        _check(n, self.end_mode in END_MODES, "end_mode",
               f"expected one of {END_MODES}, got {self.end_mode!r}")
        _check(n, self.method in METHODS, "method",
               f"expected one of {METHODS}, got {self.method!r}")


@dataclasses.dataclass(frozen=True)
class InbetweenConfig:
    """The mask-conditioned diffusion in-betweener and its training (30 fps windows)."""

    # Features and windows.
    fps: float = 30.0
    window: int = 96  # frames per window, a multiple of 2 ** (len(channel_mults) - 1)
    use_joint_pos: bool = False  # add canonical joint positions (24 x 3) to the features
    residual: bool = True  # generate the difference to the slerp fill of the known frames (zero
    #                        where known), not the motion itself: an untrained net gives slerp
    # UNet over time.
    base_channels: int = 128
    channel_mults: Tuple[int, ...] = (1, 2, 2)  # per resolution; the window halves between them
    res_blocks: int = 2  # residual blocks per resolution
    groups: int = 8  # GroupNorm groups (divides every channel count)
    time_dim: int = 128  # timestep embedding width
    # ViT mask encoder.
    use_masks: bool = True
    mask_size: int = 64  # cropped, resized mask side (pixels)
    mask_margin: float = 0.15  # crop margin around the mask's bounding box (fraction of its side)
    patch: int = 8
    vit_dim: int = 64
    vit_depth: int = 2
    vit_heads: int = 4
    mask_dim: int = 64  # per-frame mask feature width entering the UNet
    mask_encoder_weights: str = ""  # optional pretrained encoder params (flax msgpack file)
    # Keypoint condition: COCO-17 detections normalised to the person's box (`keypoints2d`), an
    # MLP per frame. Training projects the window's joints through its random camera, with noise.
    use_keypoints: bool = True
    kp_hidden: int = 128  # MLP width
    kp_dim: int = 64  # per-frame keypoint feature width entering the UNet
    kp_vis_threshold: float = 0.3  # a detection counts as visible above this confidence
    kp_noise_px: float = 3.0  # training: per-window noise std drawn from [0, this] (256 px image)
    kp_miss: float = 0.05  # training: probability that a keypoint is missed
    kp_fill: bool = False  # also give the keypoint encoder the 2D pose of the keyframes' slerp
    #                        fill at each frame (`keypoints2d.pose_seen_along`), so that it
    #                        reads where the detections disagree with the fill
    video_channels: bool = False  # also give the UNet the per-frame mask and keypoint features
    #                               as input channels beside x_t (not only as FiLM): the first
    #                               convolution sees them directly, as it sees the keyframes
    # Diffusion.
    num_timesteps: int = 1000
    schedule: str = "cosine"
    prediction: str = "x0"  # the network predicts the clean sample x0 (or the noise eps)
    cond_dropout: float = 0.1  # share of samples trained with c and video conditions dropped (CFG;
    #                            with `residual` only the video: the target needs the keyframes)
    mask_dropout: float = 0.25  # further share trained with the mask condition dropped alone
    kp_dropout: float = 0.25  # and with the keypoint condition dropped alone (independently), so
    #                          that masks only, keypoints only and neither are inputs it has seen
    sampler: str = "ddim"
    ddim_steps: int = 20
    num_samples: int = 1  # samples drawn per window and averaged (the posterior mean: a lower
    #                       joint error than one sample, at num_samples x the sampling cost)
    guidance_scale: float = 1.0  # 1 = conditional only; > 1 extrapolates away from unconditional
    # Loss weights (per term; terms are averaged over valid frames and feature channels).
    w_root: float = 1.0
    w_rot: float = 1.0
    w_pos: float = 1.0
    w_target: float = 1.0  # extra weight on the frames to generate
    w_fk: float = 100.0  # joint-position loss: squared error (m^2) of the predicted x0's
    #                      forward kinematics (`diffusion.joint_position_mse`); 0 = off. Held
    #                      out on CMU 01_01 (BENCHMARKS.md), oracle segments: 0 -> 54.3 mm,
    #                      10 -> 45.5, 30 -> 41.5, 100 -> 40.0, 300 -> 39.8 (slerp 39.1)
    # Training.
    batch_size: int = 32
    steps: int = 20000
    max_minutes: float = 0.0  # wall-clock budget: stop (checkpoint + model) after this; 0 = none
    learning_rate: float = 2e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    segment_min: int = 2  # frames of the random generation target
    segment_max: int = 30
    end_segment_prob: float = 0.15  # share of targets that touch a window end (no context there)
    mirror: bool = True  # add mirrored clips to the training set
    speeds: Tuple[float, ...] = (0.8, 1.0, 1.25)  # playback speeds of training clips (time warp)
    camera_distance: Tuple[float, float] = (2.5, 5.0)  # random training cameras (m), uniform ranges
    camera_height: Tuple[float, float] = (0.6, 2.0)
    camera_fov_deg: Tuple[float, float] = (40.0, 70.0)
    clips: Tuple[str, ...] = ("mjxrestore/data/motions/deepmimic/humanoid3d_*.txt",
                              "mjxrestore/data/motions/cmu/*.bvh")
    # File stems of `clips` left out of training (with their mirrors and speeds), to evaluate on
    # as held out (`experiments/bench_correct.py --held-out` checks the model's list).
    holdout: Tuple[str, ...] = ()
    log_every: int = 100
    checkpoint_every: int = 2000
    keep_checkpoints: int = 3

    def __post_init__(self):
        n = "InbetweenConfig"
        # Hashable (the config is a static jit argument): sequences become tuples.
        for f, kind in (("channel_mults", int), ("speeds", float), ("camera_distance", float),
                        ("camera_height", float), ("camera_fov_deg", float), ("clips", str),
                        ("holdout", str)):
            object.__setattr__(self, f, tuple(kind(v) for v in getattr(self, f)))
        _check(n, self.fps > 0, "fps", f"must be > 0, got {self.fps}")
        _check(n, len(self.speeds) >= 1 and all(v > 0 for v in self.speeds), "speeds",
               f"must be a non-empty list of playback speeds > 0, got {list(self.speeds)}")
        _check(n, len(self.channel_mults) >= 1 and all(m >= 1 for m in self.channel_mults),
               "channel_mults",
               f"must be a non-empty list of integers >= 1, got {self.channel_mults}")
        div = 2 ** (len(self.channel_mults) - 1)
        _check(n, self.window >= 4 and self.window % div == 0, "window",
               f"must be >= 4 and a multiple of {div} (2 ** (len(channel_mults) - 1)), got "
               f"{self.window}")
        for f in ("base_channels", "res_blocks", "groups", "time_dim", "mask_size", "patch",
                  "vit_dim", "vit_depth", "vit_heads", "mask_dim", "kp_hidden", "kp_dim",
                  "num_timesteps", "ddim_steps",
                  "num_samples", "batch_size", "steps", "segment_min", "segment_max", "log_every",
                  "checkpoint_every", "keep_checkpoints"):
            v = getattr(self, f)
            _check(n, isinstance(v, int) and not isinstance(v, bool) and v >= 1, f,
                   f"must be an integer >= 1, got {v!r}")
        for m in self.channel_mults:
            _check(n, (self.base_channels * m) % self.groups == 0, "groups",
                   f"{self.groups} must divide every channel count base_channels * mult "
                   f"({self.base_channels} * {m})")
        _check(n, self.mask_size % self.patch == 0, "patch",
               f"must divide mask_size {self.mask_size}, got {self.patch}")
        _check(n, self.vit_dim % self.vit_heads == 0, "vit_heads",
               f"must divide vit_dim {self.vit_dim}, got {self.vit_heads}")
        _check(n, self.schedule in SCHEDULES, "schedule",
               f"expected one of {SCHEDULES}, got {self.schedule!r}")
        _check(n, self.prediction in PREDICTIONS, "prediction",
               f"expected one of {PREDICTIONS}, got {self.prediction!r}")
        _check(n, self.sampler in SAMPLERS, "sampler",
               f"expected one of {SAMPLERS}, got {self.sampler!r}")
        _check(n, self.ddim_steps <= self.num_timesteps, "ddim_steps",
               f"must be <= num_timesteps {self.num_timesteps}, got {self.ddim_steps}")
        for f in ("cond_dropout", "mask_dropout", "kp_dropout", "end_segment_prob", "mask_margin",
                  "kp_vis_threshold", "kp_miss"):
            v = getattr(self, f)
            _check(n, 0.0 <= v <= 1.0, f, f"must be in [0, 1], got {v}")
        _check(n, 0.0 <= self.ema_decay < 1.0, "ema_decay",
               f"must be in [0, 1), got {self.ema_decay}")
        for f in ("kp_noise_px", "guidance_scale", "w_root", "w_rot", "w_pos", "w_target", "w_fk",
                  "learning_rate", "weight_decay", "grad_clip", "warmup_steps"):
            v = getattr(self, f)
            _check(n, v >= 0, f, f"must be >= 0, got {v}")
        _check(n, self.segment_min <= self.segment_max <= self.window - 1, "segment_max",
               f"must satisfy segment_min <= segment_max <= window - 1, got {self.segment_min}, "
               f"{self.segment_max}, window {self.window}")
        for f in ("camera_distance", "camera_height", "camera_fov_deg"):
            v = getattr(self, f)
            _check(n, len(v) == 2 and v[0] <= v[1], f,
                   f"must be a range [lo, hi] with lo <= hi, got {v}")
        _check(n, 0 < self.camera_fov_deg[0] and self.camera_fov_deg[1] < 180, "camera_fov_deg",
               f"must lie in (0, 180), got {self.camera_fov_deg}")

    def replace(self, **changes) -> "InbetweenConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<config>") -> "InbetweenConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{source}: InbetweenConfig has no field(s) {unknown}")
        return cls(**d)
