"""Configuration of the imitation env: control, reward, termination, residual forces.

Plain dataclasses (the root config schema in `mjxrestore.config` uses them). At env construction they
are split in two: the static part (modes, sizes, flags: Python values that shape the program) and the
numeric hyperparameters (reward weights and coefficients, thresholds) that become a pytree of
arrays, so a sweep over them can be one vmapped program (STYLE.md habit 5).
"""

from __future__ import annotations

import dataclasses

ACTION_MODES = ("absolute", "reference_offset")
REWARD_MODES = ("full", "relative")
TERMINATION_MODES = ("strict", "relative")
START_MODES = ("random", "zero")
IMPLS = ("auto", "jax", "warp")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


@dataclasses.dataclass
class RewardConfig:
    """r = w_task r_g + w_energy r_energy (+ w_amp r_amp, added by the trainer with
    w_amp = amp.reward_weight).

    r_g = w_pos e^{-k_pos |dp|^2} + w_rot e^{-k_rot |dθ|^2} + w_linvel e^{-k_linvel |dv|^2}
          + w_angvel e^{-k_angvel |dω|^2}, errors averaged over the 24 bodies (PHC's weights and
    coefficients by default). In "relative" mode position errors use rela(p) = p - (0, 0, root_z)
    for both humanoid and reference, so a vertical offset of the reference (floating or ground
    penetration in the capture) is not imitated.
    r_energy = -(energy_coef Σ|τ q̇| + residual_coef |residual action|^2 + action_rate_coef |Δa|^2
                 + slip_coef slip + depth_coef depth), slip and depth from the sole points
    (`env.reward.foot_contact`: their horizontal speed on the floor, m/s, and their depth below
    it, m): penalties on foot skate and ground penetration as the metrics measure them.
    """

    mode: str = "full"
    w_task: float = 1.0
    w_energy: float = 1.0
    w_pos: float = 0.5
    w_rot: float = 0.3
    w_linvel: float = 0.1
    w_angvel: float = 0.1
    k_pos: float = 100.0
    k_rot: float = 10.0
    k_linvel: float = 0.1
    k_angvel: float = 0.1
    energy_coef: float = 2e-5
    residual_coef: float = 0.05
    action_rate_coef: float = 0.0
    slip_coef: float = 0.0           # per m/s of sole-point slip on the floor
    depth_coef: float = 0.0          # per m of sole-point depth below the floor

    def __post_init__(self):
        _choice("env.reward.mode", self.mode, REWARD_MODES)


@dataclasses.dataclass
class TerminationConfig:
    """Early termination (the episode ends as a failure).

    strict (pre-training): any body farther than `max_body_dist` from its reference, or the pelvis
    below `min_root_height`.
    relative (adaptation, the paper's): mean over joints of |rela(p̂) - rela(p)| > `d_term`, OR the
    height condition F^h (pelvis or head below `fall_height` while the reference's, measured from
    its own floor, is above fall_height + `margin`), OR the contact condition F^c (a body other than
    the feet and hands touches the floor, lowest point < `contact_height`, while the reference's is
    above contact_height + `margin`). Each condition can be switched off.
    Non-finite physics always terminates (and is counted).
    """

    mode: str = "strict"
    max_body_dist: float = 0.25
    min_root_height: float = 0.15
    d_term: float = 0.5
    use_height: bool = True
    use_contact: bool = True
    fall_height: float = 0.3
    contact_height: float = 0.02
    margin: float = 0.1

    def __post_init__(self):
        _choice("env.termination.mode", self.mode, TERMINATION_MODES)


@dataclasses.dataclass
class ResidualConfig:
    """Residual forces (adaptation): extra action dimensions for an external wrench on the pelvis
    (implicit residual force, expressed in the heading frame) and optionally a force on every body
    (explicit). Actions are clipped to [-1, 1] and scaled to newtons / newton-metres."""

    enabled: bool = False
    root_force_scale: float = 1000.0
    root_torque_scale: float = 200.0
    body_forces: bool = False
    body_force_scale: float = 100.0


@dataclasses.dataclass
class EnvConfig:
    """The imitation env.

    Actions: 69 PD targets (one per hinge, MuJoCo actuator order). "absolute": target = centre +
    action x half-range of each joint's limits (PHC's normalisation; action 0 = mid-range);
    "reference_offset": target = reference hinge angle at the next control step + (kd/kp) x the
    reference's hinge rate (damping feed-forward, so action 0 replays the reference) + action_scale
    x action (radians). With residual forces on, 6 (root wrench) and 72 (per-body forces) more.
    Control at `control_hz` over physics substeps of the humanoid's timestep.
    The default is "reference_offset": action 0 already replays the clip for a few tenths of a
    second, so a policy learns corrections rather than the whole pose, which trains in far fewer
    env steps than PHC's absolute targets (kept as an option).
    """

    num_envs: int = 4096
    control_hz: float = 30.0
    action_mode: str = "reference_offset"
    action_scale: float = 0.5
    future_frames: int = 1
    start: str = "random"
    auto_reset: bool = True
    max_episode_seconds: float = 0.0  # 0: until the clip ends
    impl: str = "auto"
    naconmax: int = 0  # warp: contact slots per env (0: by contact mode); total = this x num_envs
    njmax: int = 0  # warp: constraint rows per env (0: by contact mode)
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    termination: TerminationConfig = dataclasses.field(default_factory=TerminationConfig)
    residual: ResidualConfig = dataclasses.field(default_factory=ResidualConfig)

    def __post_init__(self):
        _choice("env.action_mode", self.action_mode, ACTION_MODES)
        _choice("env.start", self.start, START_MODES)
        _choice("env.impl", self.impl, IMPLS)
        if self.control_hz <= 0 or self.num_envs < 1 or self.future_frames < 1:
            raise ValueError(f"env: control_hz > 0, num_envs >= 1 and future_frames >= 1 required, "
                             f"got {self.control_hz}, {self.num_envs}, {self.future_frames}")


def adaptation_env_config(base: EnvConfig | None = None) -> EnvConfig:
    """The paper's adaptation settings on top of `base`: relative reward, relative termination,
    residual forces on."""
    base = base or EnvConfig()
    return dataclasses.replace(
        base,
        reward=dataclasses.replace(base.reward, mode="relative"),
        termination=dataclasses.replace(base.termination, mode="relative"),
        residual=dataclasses.replace(base.residual, enabled=True))
