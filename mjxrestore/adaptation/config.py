"""Configuration of test-time adaptation (the paper's PTM on one clip)."""

from __future__ import annotations

import dataclasses

from mjxrestore.humanoid import contacts


@dataclasses.dataclass
class AdaptConfig:
    """PPO on one clip from the pretrained controller, until a deterministic rollout from frame 0
    reaches the clip's end or `max_iters` runs out.

    The three settings of the paper's ablation can each be switched off: relative reward (rela()
    positions), relative early termination (d_term with height and contact conditions) and
    residual forces (a root wrench the policy controls, penalised). The PPO shapes here replace
    those of the `ppo` section; its numeric settings (gamma, clip, ...) are kept.
    """

    num_envs: int = 1024
    max_iters: int = 300        # 0: no adaptation (evaluate the starting controller)
    eval_every: int = 5
    unroll_length: int = 16
    num_minibatches: int = 4
    num_epochs: int = 4
    learning_rate: float = 1e-4  # the first update's step size (then KL-adaptive)
    # Adaptation keeps the prior: every update's policy change is bounded. A minibatch step after
    # which the policy's approx KL to the rollout policy exceeds kl_stop is cut back inside
    # by a line search (undone if none is inside) and the policy waits for the next iteration (`ppo.kl_stop`); the step size then follows PPO's KL-adaptive
    # rule around `ppo.kl_target` (lr_schedule "kl_adaptive"; "fixed" keeps learning_rate). On
    # 2026-12-23 (CPU) a fixed 1e-4 moved the shipped controller by a KL of 1,470-2,350 in its
    # first update: the prior was overwritten in one step.
    kl_stop: float = 0.05       # 0: no trust region
    lr_schedule: str = "kl_adaptive"
    critic_warmup: int = 0      # first iterations train the value function only (the policy and
    #                             its observation normaliser are kept), then Adam restarts: the
    #                             pretrained critic was fitted to another reward (AMP style, all
    #                             clips), and a wrong critic's advantages first make PPO worse
    relative_reward: bool = True
    relative_termination: bool = True
    residual_forces: bool = True
    d_term: float = 0.5
    bucket: int = 64            # clips are padded to a multiple of this many frames
    success_threshold: float = 0.5  # metres: mean joint error that counts as failure
    window_s: float = 0.0       # > 0: a clip longer than this many seconds is adapted as
    #                             overlapping windows of it, stitched (adaptation/windows.py);
    #                             0: whole
    window_overlap_s: float = 1.0  # seconds consecutive windows share (cross-faded)
    policy: str = ""            # policy export to start from; "" = the shipped default
    humanoid_from_policy: bool = True  # simulate the humanoid the policy was trained on (its
    #                                    contact mode, gains, limits), not the `humanoid` section
    contact_mode: str = ""  # simulate these contacts (feet | floor | full) whatever the
    #   controller trained with; "": its own. configs/cpu.yaml: floor (self-collision, `full`,
    #   makes the CPU's compile and steps 5-9x slower; a controller that learned to keep its
    #   limbs apart still moves without it)
    smooth_s: float = 0.0  # > 0: smooth the reference over time first (Gaussian sigma, s;
    #   motion.processing.smoothed): a video estimate's frame-to-frame jitter, tracked, drives
    #   the planted feet and they slide; 0: track it as given
    ground: bool = True  # lift a clip whose body stands below the floor onto it first
    #   (motion.support.grounded: a video estimate's depth error; the largest lift in
    #   meta['ground_shift_m'])
    solver_from_policy: bool = True  # also its step, solver and contact softness (the
    #   humanoid's SOLVER_FIELDS); false: the config's, e.g. a controller trained at 1/120 s
    #   restoring on today's stiffer contacts (clean clips: as many tracked, a third of the
    #   ground penetration; the degraded example: lost on CPU; BENCHMARKS.md)

    def __post_init__(self):
        if self.contact_mode:
            try:
                contacts.check_mode(self.contact_mode)
            except ValueError as e:
                raise ValueError(f"adapt.contact_mode: {e} (or \"\": the controller's own)") from None
        if not isinstance(self.max_iters, int) or self.max_iters < 0:
            raise ValueError(f"adapt.max_iters must be an int >= 0 (0: evaluate the starting "
                             f"controller only), got {self.max_iters!r}")
        if not isinstance(self.critic_warmup, int) or self.critic_warmup < 0:
            raise ValueError(f"adapt.critic_warmup must be an int >= 0 (iterations that train "
                             f"the value function only), got {self.critic_warmup!r}")
        for name in ("num_envs", "eval_every", "unroll_length", "num_minibatches",
                     "num_epochs", "bucket"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"adapt.{name} must be an int >= 1, got {v!r}")
        if self.window_s < 0 or self.window_overlap_s < 0 or (
                self.window_s > 0 and self.window_overlap_s >= self.window_s):
            raise ValueError(f"adapt.window_s must be >= 0 (0: no windows) and "
                             f"adapt.window_overlap_s in [0, window_s), got window_s "
                             f"{self.window_s!r}, window_overlap_s {self.window_overlap_s!r}")
        if not (isinstance(self.smooth_s, (int, float)) and 0 <= self.smooth_s < 1):
            raise ValueError(f"adapt.smooth_s must be a number of seconds in [0, 1) (0: no "
                             f"smoothing; one or two frames, 0.03-0.07 s, at 30 fps), got "
                             f"{self.smooth_s!r}")
        if self.kl_stop < 0:
            raise ValueError(f"adapt.kl_stop must be >= 0 (0: no trust region), got "
                             f"{self.kl_stop!r}")
        if self.lr_schedule not in ("fixed", "kl_adaptive"):
            raise ValueError(f"adapt.lr_schedule must be one of ('fixed', 'kl_adaptive'), got "
                             f"{self.lr_schedule!r}")
        if self.learning_rate <= 0 or self.d_term <= 0 or self.success_threshold <= 0:
            raise ValueError("adapt.learning_rate, adapt.d_term and adapt.success_threshold must "
                             "be > 0")
