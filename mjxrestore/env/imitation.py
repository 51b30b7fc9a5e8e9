"""The imitation env as pure functions over MJX: `reset(params, rng)` and `step(params, state, action)`.

`params` (an `EnvParams` pytree) holds the MJX model, a data template, the motion library, the
numeric hyperparameters and, as static fields, the program-shaping settings. `state` (an `EnvState`
pytree) holds `mjx.Data` and the per-episode values. Neither function jits or vmaps: the caller does
(`jax.jit(jax.vmap(step, in_axes=(None, 0, 0)))`).

The humanoid's body states are computed from qpos/qvel with `motion.kinematics.body_velocities` (exact
and identical to MuJoCo's body frames), so observation, reward and termination see the state after
the last physics substep, and resetting only needs to write qpos/qvel: the next `mjx.step` runs the
forward pass itself.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from mjxrestore.env.config import EnvConfig
from mjxrestore.env.observation import BodyState, amp_features, body_state, obs_size, observation
from mjxrestore.env.residual import residual_dim, residual_xfrc
from mjxrestore.env.reward import foot_contact, reward_terms, tracking_errors
from mjxrestore.env.termination import termination_terms
from mjxrestore.humanoid.mjcf import HumanoidConfig, build_model, humanoid_index, put_model
from mjxrestore.motion.library import MotionLibrary, sample, sample_clip_ids

NUM_HINGES = 69
# MuJoCo Warp buffer sizes per env by contact mode: (contact slots, constraint rows). Rows: 4 per
# pyramidal contact (condim 3) plus the 69 joint limits.
WARP_BUFFERS = {"feet": (16, 160), "floor": (48, 272), "full": (96, 464)}


@struct.dataclass
class EnvHP:
    """Numeric hyperparameters (traced: sweepable with vmap). Reward weights and coefficients,
    termination thresholds and residual-force scales; see env.config for their meaning."""

    w_task: jax.Array
    w_energy: jax.Array
    w_pos: jax.Array
    w_rot: jax.Array
    w_linvel: jax.Array
    w_angvel: jax.Array
    k_pos: jax.Array
    k_rot: jax.Array
    k_linvel: jax.Array
    k_angvel: jax.Array
    energy_coef: jax.Array
    residual_coef: jax.Array
    action_rate_coef: jax.Array
    slip_coef: jax.Array
    depth_coef: jax.Array
    max_body_dist: jax.Array
    min_root_height: jax.Array
    d_term: jax.Array
    fall_height: jax.Array
    contact_height: jax.Array
    margin: jax.Array
    root_force_scale: jax.Array
    root_torque_scale: jax.Array
    body_force_scale: jax.Array
    action_scale: jax.Array


# The EnvConfig key of every EnvHP field: the attribute of the same name in that section. A sweep
# over these keys is one vmapped program (`rl.sweep.sweepable_keys`).
HP_KEYS = {
    **{f: f"reward.{f}" for f in ("w_task", "w_energy", "w_pos", "w_rot", "w_linvel", "w_angvel",
                                  "k_pos", "k_rot", "k_linvel", "k_angvel", "energy_coef",
                                  "residual_coef", "action_rate_coef", "slip_coef",
                                  "depth_coef")},
    **{f: f"termination.{f}" for f in ("max_body_dist", "min_root_height", "d_term",
                                       "fall_height", "contact_height", "margin")},
    **{f: f"residual.{f}" for f in ("root_force_scale", "root_torque_scale",
                                    "body_force_scale")},
    "action_scale": "action_scale",
}


def env_hparams(cfg: EnvConfig) -> EnvHP:
    """The numeric hyperparameters of an env config, float32 scalars: the one place EnvHP is
    built (by `make_params`, and per member of a vmapped sweep)."""
    def get(key):
        value = cfg
        for part in key.split("."):
            value = getattr(value, part)
        return value

    return EnvHP(**{name: jnp.asarray(get(key), jnp.float32) for name, key in HP_KEYS.items()})


@dataclasses.dataclass(frozen=True)
class EnvStatic:
    """Settings that shape the program (hashable; a change recompiles)."""

    substeps: int
    control_dt: float
    action_mode: str
    future_frames: int
    start_zero: bool
    auto_reset: bool
    max_steps: int
    relative_reward: bool
    strict_termination: bool
    use_height: bool
    use_contact: bool
    residual: bool
    body_forces: bool
    nbody: int
    body_ids: tuple
    impl: str

    @property
    def action_size(self) -> int:
        return NUM_HINGES + residual_dim(self.residual, self.body_forces)

    @property
    def observation_size(self) -> int:
        return obs_size(self.future_frames)


@struct.dataclass
class EnvParams:
    model: mjx.Model
    data0: mjx.Data
    lib: MotionLibrary
    hp: EnvHP
    ctrl_mid: jax.Array   # [69] centre of each hinge's range
    ctrl_half: jax.Array  # [69] half range
    damping_lead: jax.Array  # [69] kd / kp of each actuator (s)
    static: EnvStatic = struct.field(pytree_node=False)


@struct.dataclass
class EnvState:
    """One env's state (add a leading batch axis with vmap)."""

    data: mjx.Data
    obs: jax.Array          # [obs_size]
    reward: jax.Array       # [] reward of the last step
    done: jax.Array         # [] 1.0 when the last step ended the episode (either way)
    terminated: jax.Array   # [] 1.0 on failure (early termination or non-finite physics)
    truncated: jax.Array    # [] 1.0 when the clip (or max_episode_seconds) ran out
    final_obs: jax.Array    # [obs_size] observation before an auto-reset (bootstrap on truncation)
    amp_obs: jax.Array      # [AMP_DIM] AMP features of the current state (after any auto-reset)
    final_amp_obs: jax.Array  # [AMP_DIM] AMP features of the state the last step reached
    clip_id: jax.Array      # [] int32
    time: jax.Array         # [] reference time (s) that the current physics state corresponds to
    steps: jax.Array        # [] int32 control steps in this episode
    prev_action: jax.Array  # [69]
    rng: jax.Array
    metrics: dict


def resolve_impl(impl: str) -> str:
    """'auto' -> 'warp' on a GPU with MuJoCo Warp installed, else 'jax'."""
    if impl != "auto":
        return impl
    if jax.default_backend() == "gpu":
        try:
            from mujoco.mjx import warp as mjx_warp  # optional: MuJoCo Warp (the `warp` extra)

            if getattr(mjx_warp, "WARP_INSTALLED", False):
                return "warp"
        except ImportError:
            pass
    return "jax"


def make_params(cfg: EnvConfig, lib: MotionLibrary, humanoid: HumanoidConfig | None = None,
                skeleton=None, copies: int = 1) -> EnvParams:
    """Build the model and everything the pure functions need, once, on the host.

    `copies`: how many env batches one program steps together (a vmap over clips in adapt, over
    members in a vmapped sweep). MuJoCo Warp keeps one contact buffer for every world it steps,
    so its size is per-env slots x num_envs x copies; MJX-JAX ignores it."""
    humanoid = humanoid or HumanoidConfig()
    mj_model = build_model(humanoid, skeleton)
    index = humanoid_index(mj_model)
    impl = resolve_impl(cfg.impl)
    model = put_model(mj_model, impl=impl)
    kw = {}
    if impl == "warp":
        # MuJoCo Warp keeps one contact buffer for all worlds and njmax rows per world.
        per_env, rows = WARP_BUFFERS[humanoid.contact_mode]
        kw = {"naconmax": (cfg.naconmax or per_env) * cfg.num_envs * max(int(copies), 1),
              "njmax": cfg.njmax or rows}
    data0 = mjx.make_data(mj_model, impl=impl, **kw)
    substeps = int(round(1.0 / (cfg.control_hz * mj_model.opt.timestep)))
    if substeps < 1 or abs(substeps * mj_model.opt.timestep * cfg.control_hz - 1.0) > 1e-3:
        raise ValueError(f"env.control_hz={cfg.control_hz} must divide the physics rate "
                         f"{1.0 / mj_model.opt.timestep:g} Hz (humanoid.timestep)")
    lo = mj_model.jnt_range[index.hinge_joint_ids, 0]
    hi = mj_model.jnt_range[index.hinge_joint_ids, 1]
    limited = mj_model.jnt_limited[index.hinge_joint_ids].astype(bool)
    mid = np.where(limited, 0.5 * (lo + hi), 0.0)
    half = np.where(limited, 0.5 * (hi - lo), np.pi)
    r, t, res = cfg.reward, cfg.termination, cfg.residual
    f32 = lambda v: jnp.asarray(v, dtype=jnp.float32)  # noqa: E731
    hp = env_hparams(cfg)
    max_steps = int(round(cfg.max_episode_seconds * cfg.control_hz)) if cfg.max_episode_seconds else 0
    static = EnvStatic(
        substeps=substeps, control_dt=1.0 / cfg.control_hz, action_mode=cfg.action_mode,
        future_frames=cfg.future_frames, start_zero=cfg.start == "zero",
        auto_reset=cfg.auto_reset, max_steps=max_steps,
        relative_reward=r.mode == "relative", strict_termination=t.mode == "strict",
        use_height=t.use_height, use_contact=t.use_contact, residual=res.enabled,
        body_forces=res.body_forces, nbody=int(mj_model.nbody),
        body_ids=tuple(int(b) for b in index.body_ids), impl=impl)
    if abs(lib.fps * static.control_dt - round(lib.fps * static.control_dt)) > 1e-6 and \
            lib.fps < cfg.control_hz:
        raise ValueError(f"motion library at {lib.fps:g} fps is coarser than the control rate "
                         f"{cfg.control_hz:g} Hz; build it at >= env.control_hz")
    return EnvParams(model=model, data0=data0, lib=lib, hp=hp, ctrl_mid=f32(mid),
                     ctrl_half=f32(half), damping_lead=f32(index.kd / index.kp), static=static)


def select(pred, on_true, on_false):
    """`jnp.where(pred, on_true, on_false)` over two pytrees that may hold `mjx.Data` (env
    states, training states).

    Why not a plain tree_map: MuJoCo Warp's Data keeps buffers shared by all worlds (contacts,
    constraint rows, counters) that vmap passes through unbatched; a `where` with a batched
    `pred` would give them a batch axis inside a vmap, and the tracer escapes it
    (UnexpectedTracerError). `Data.where` selects only the per-world fields and takes the shared
    ones from `on_false`: they are scratch that the next physics step rewrites."""
    is_data = lambda x: isinstance(x, mjx.Data)  # noqa: E731

    def pick(t, f):
        if is_data(f):
            return f.where(pred, t)
        return jnp.where(pred, t, f)

    return jax.tree_util.tree_map(pick, on_true, on_false, is_leaf=is_data)


def shared_from(reference: mjx.Data, data: mjx.Data) -> mjx.Data:
    """`data` with MuJoCo Warp's buffers shared by all worlds (contacts, counters) taken from
    `reference` (e.g. `params.data0`); the per-world fields stay `data`'s. A no-op for MJX-JAX.

    Why: a function vmapped over something besides worlds (adapt's clips) must not return those
    buffers computed inside it: they come out batched over that axis, while Warp's Data passes
    them through vmap unbatched, so the tracer escapes (UnexpectedTracerError). They are scratch
    that every physics step rewrites (collision zeroes the contact count first), so taking them
    from the reference loses nothing. Uses `Data.where`, which takes shared fields from `self`."""
    if data.impl != mjx.Impl.WARP:
        return data
    return reference.where(jnp.ones((), bool), data)


def stack(trees):
    """Pytrees (e.g. training states of separate runs) stacked along a new leading axis, as a
    vmap over them expects: MuJoCo Warp's shared buffers (see `shared_from`) are not stacked but
    taken from the first tree, since vmap passes them through unbatched."""
    is_data = lambda x: isinstance(x, mjx.Data)  # noqa: E731

    def stacked(*xs):
        if not is_data(xs[0]):
            return np.stack(xs)
        return shared_from(xs[0], jax.tree_util.tree_map(lambda *a: np.stack(a), *xs))

    return jax.tree_util.tree_map(stacked, *trees, is_leaf=is_data)


def _ref_bodies(params: EnvParams, clip_id, times) -> BodyState:
    ids = jnp.broadcast_to(clip_id, jnp.shape(times))
    f = sample(params.lib, ids, times)
    return BodyState(f.joint_pos, f.joint_rot, f.joint_linvel, f.joint_angvel)


def _future_times(params: EnvParams, time):
    k = jnp.arange(1, params.static.future_frames + 1, dtype=jnp.float32)
    return time + k * params.static.control_dt


def _observe(params: EnvParams, sim: BodyState, clip_id, time):
    return observation(sim, _ref_bodies(params, clip_id, _future_times(params, time)))


def _zero_metrics(params: EnvParams) -> dict:
    names = ["reward/pos", "reward/rot", "reward/linvel", "reward/angvel", "reward/energy",
             "reward/residual", "reward/action_rate", "reward/foot_slip", "reward/foot_depth",
             "residual_force", "power", "nonfinite", "err/pos", "err/rot", "foot/slip",
             "foot/depth"]
    if params.static.strict_termination:
        names += ["term/body_far", "term/root_low"]
    else:
        names += ["term/rel_dist"] + (["term/fallen"] if params.static.use_height else []) + \
                 (["term/bad_contact"] if params.static.use_contact else [])
    return {n: jnp.zeros((), jnp.float32) for n in names}


def _start(params: EnvParams, rng):
    """Clip id, start time and the physics data of a reference-state initialisation."""
    r_id, r_t = jax.random.split(rng)
    lib = params.lib
    clip_id = sample_clip_ids(lib, r_id).astype(jnp.int32)
    if params.static.start_zero:
        time = jnp.zeros((), jnp.float32)
    else:
        span = jnp.maximum(lib.durations()[clip_id] - params.static.control_dt, 0.0)
        time = (jax.random.uniform(r_t) * span).astype(jnp.float32)
    return clip_id, time, _data_at(params, clip_id, time)


def _data_at(params: EnvParams, clip_id, time):
    """Physics data set to the reference state of clip `clip_id` at `time`."""
    ref = sample(params.lib, clip_id, time)
    return _data_in(params, ref.qpos, ref.qvel)


def _data_in(params: EnvParams, qpos, qvel):
    """Physics data in state (qpos, qvel), PD targets holding the pose, solver warm start, applied
    forces and time cleared."""
    d0 = params.data0
    return d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype),
                      ctrl=qpos[7:].astype(d0.ctrl.dtype),
                      qacc_warmstart=jnp.zeros_like(d0.qacc_warmstart),
                      xfrc_applied=jnp.zeros_like(d0.xfrc_applied), time=jnp.zeros_like(d0.time))


def reset(params: EnvParams, rng) -> EnvState:
    """A new episode by reference state initialisation (random clip by the library's weights and
    random time, or frame 0 with `start="zero"`)."""
    rng, r_start = jax.random.split(rng)
    clip_id, time, data = _start(params, r_start)
    return _initial_state(params, rng, clip_id, time, data)


def reset_to(params: EnvParams, rng, clip_id, time) -> EnvState:
    """A new episode of clip `clip_id` at reference time `time` (s), e.g. frame 0 for evaluation."""
    clip_id = jnp.asarray(clip_id, jnp.int32)
    time = jnp.asarray(time, jnp.float32)
    return _initial_state(params, rng, clip_id, time, _data_at(params, clip_id, time))


class EnvSnapshot(NamedTuple):
    """What an env needs to go on with its episode after the process restarts, without the
    physics buffers (1.27 GiB at 8192 envs, 5 MiB as a snapshot): the physics state, its clip,
    reference time, step count and RNG. `from_snapshot` rebuilds the rest; a resumed training
    then continues its episodes instead of restarting them all (which biased the first logged
    episode lengths after every resume)."""

    qpos: jax.Array     # [76]
    qvel: jax.Array     # [75]
    clip_id: jax.Array  # [] int32
    time: jax.Array     # [] s
    steps: jax.Array    # [] int32
    rng: jax.Array


def snapshot(state: EnvState) -> EnvSnapshot:
    """The snapshot of an env state (batched or not)."""
    return EnvSnapshot(state.data.qpos, state.data.qvel, state.clip_id, state.time, state.steps,
                       state.rng)


def from_snapshot(params: EnvParams, snap: EnvSnapshot) -> EnvState:
    """One env (vmap for a batch) in the physics state, clip, time and step count of `snap`:
    observations and AMP features recomputed from it; the solver's warm start, the previous
    action (only the action-rate penalty reads it) and the episode metrics start as after a
    reset."""
    state = _initial_state(params, snap.rng, jnp.asarray(snap.clip_id, jnp.int32),
                           jnp.asarray(snap.time, jnp.float32),
                           _data_in(params, snap.qpos, snap.qvel))
    return state.replace(steps=jnp.asarray(snap.steps, jnp.int32))


def _initial_state(params: EnvParams, rng, clip_id, time, data) -> EnvState:
    sim = body_state(data.qpos, data.qvel)
    obs = _observe(params, sim, clip_id, time)
    amp = amp_features(data.qpos, data.qvel, sim).astype(jnp.float32)
    zero = jnp.zeros((), jnp.float32)
    return EnvState(
        data=data, obs=obs, reward=zero, done=zero, terminated=zero, truncated=zero,
        final_obs=obs, amp_obs=amp, final_amp_obs=amp,
        clip_id=clip_id, time=time, steps=jnp.zeros((), jnp.int32),
        prev_action=jnp.zeros((NUM_HINGES,), jnp.float32), rng=rng, metrics=_zero_metrics(params))


def pd_targets(params: EnvParams, pd_action, ref_qpos_next, ref_qvel_now):
    """PD targets [69] from the policy's hinge actions (see EnvConfig.action_mode).

    In "reference_offset" mode action 0 replays the reference: the target is the next reference
    angle plus (kd / kp) times the reference's hinge rate over the step, which cancels the lag
    that the damping term -kd q̇ of tau = kp (a - q) - kd q̇ would otherwise cause.
    """
    if params.static.action_mode == "absolute":
        return params.ctrl_mid + params.ctrl_half * pd_action
    return (ref_qpos_next[7:] + params.damping_lead * ref_qvel_now[6:]
            + params.hp.action_scale * pd_action)


def physics(params: EnvParams, data, ctrl, xfrc):
    """`substeps` MJX steps with fixed controls; returns the data and the mean actuator power."""
    data = data.replace(ctrl=ctrl.astype(data.ctrl.dtype),
                        xfrc_applied=xfrc.astype(data.xfrc_applied.dtype))

    def body(_, carry):
        d, power = carry
        d = mjx.step(params.model, d)
        return d, power + jnp.sum(jnp.abs(d.actuator_force * d.qvel[6:]))

    data, power = jax.lax.fori_loop(0, params.static.substeps, body,
                                    (data, jnp.zeros((), jnp.float32)))
    return data, power / params.static.substeps


def step(params: EnvParams, state: EnvState, action) -> EnvState:
    """Apply one control action [action_size] for 1/control_hz seconds and score the result."""
    st = params.static
    action = action.astype(jnp.float32)
    pd_action = action[:NUM_HINGES]
    res_action = action[NUM_HINGES:]
    time = state.time + jnp.float32(st.control_dt)
    ref_next = sample(params.lib, state.clip_id, time)
    ref_now_qvel = sample(params.lib, state.clip_id, state.time).qvel
    ctrl = pd_targets(params, pd_action, ref_next.qpos, ref_now_qvel)
    if st.residual:
        xfrc = residual_xfrc(res_action, state.data.qpos[3:7], jnp.asarray(st.body_ids), st.nbody,
                             params.hp, st.body_forces)
    else:
        xfrc = jnp.zeros_like(state.data.xfrc_applied)
    data, power = physics(params, state.data, ctrl, xfrc)

    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    qpos = jnp.where(finite, data.qpos, params.data0.qpos)
    qvel = jnp.where(finite, data.qvel, 0.0)
    sim = body_state(qpos, qvel)
    ref = BodyState(ref_next.joint_pos, ref_next.joint_rot, ref_next.joint_linvel,
                    ref_next.joint_angvel)
    errors = tracking_errors(sim, ref, st.relative_reward)
    feet = foot_contact(sim)
    terms = reward_terms(params.hp, errors, power, res_action, pd_action, state.prev_action, feet)
    reward = jnp.where(finite, sum(terms.values()), 0.0).astype(jnp.float32)
    term = termination_terms(params.hp, sim, ref, st.strict_termination, st.use_height,
                             st.use_contact)
    terminated = jnp.logical_or(~finite, jnp.any(jnp.stack(list(term.values()))))
    steps = state.steps + 1
    clip_end = params.lib.durations()[state.clip_id]
    truncated = time >= clip_end - 0.5 * st.control_dt
    if st.max_steps:
        truncated = truncated | (steps >= st.max_steps)
    truncated = truncated & ~terminated
    done = terminated | truncated
    obs = jnp.where(finite, _observe(params, sim, state.clip_id, time), 0.0)

    res_force = jnp.linalg.norm(jnp.clip(res_action[:3], -1.0, 1.0)) * params.hp.root_force_scale \
        if st.residual else jnp.zeros((), jnp.float32)
    metrics = {f"reward/{k}": v.astype(jnp.float32) for k, v in terms.items()}
    metrics.update({f"term/{k}": v.astype(jnp.float32) for k, v in term.items()})
    metrics.update({"residual_force": res_force.astype(jnp.float32),
                    "power": power.astype(jnp.float32),
                    "nonfinite": (~finite).astype(jnp.float32),
                    "err/pos": jnp.sqrt(errors["pos"]).astype(jnp.float32),
                    "err/rot": jnp.sqrt(errors["rot"]).astype(jnp.float32),
                    "foot/slip": feet["slip"].astype(jnp.float32),
                    "foot/depth": feet["depth"].astype(jnp.float32)})
    data = data.replace(qpos=qpos, qvel=qvel)
    amp = amp_features(qpos, qvel, sim).astype(jnp.float32)
    rng, r_reset = jax.random.split(state.rng)
    new = EnvState(
        data=data, obs=obs, reward=reward, done=done.astype(jnp.float32),
        terminated=terminated.astype(jnp.float32), truncated=truncated.astype(jnp.float32),
        final_obs=obs, amp_obs=amp, final_amp_obs=amp,
        clip_id=state.clip_id, time=time.astype(jnp.float32), steps=steps,
        prev_action=pd_action, rng=rng, metrics=metrics)
    if st.auto_reset:
        new = _auto_reset(params, new, r_reset)
    return new


def _auto_reset(params: EnvParams, state: EnvState, rng) -> EnvState:
    """Envs whose episode ended start a new one; reward, done flags, final_obs and metrics of the
    finished step are kept."""
    clip_id, time, d_new = _start(params, rng)
    done = state.done > 0
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    d = state.data
    data = d.replace(qpos=pick(d_new.qpos, d.qpos), qvel=pick(d_new.qvel, d.qvel),
                     ctrl=pick(d_new.ctrl, d.ctrl),
                     qacc_warmstart=pick(d_new.qacc_warmstart, d.qacc_warmstart),
                     xfrc_applied=pick(d_new.xfrc_applied, d.xfrc_applied),
                     time=pick(d_new.time, d.time))
    clip_id = pick(clip_id, state.clip_id)
    time = pick(time, state.time)
    sim = body_state(data.qpos, data.qvel)
    obs = pick(_observe(params, sim, clip_id, time), state.obs)
    return state.replace(
        data=data, obs=obs, clip_id=clip_id, time=time,
        steps=jnp.where(done, 0, state.steps).astype(jnp.int32),
        prev_action=jnp.where(done, 0.0, state.prev_action),
        amp_obs=pick(amp_features(data.qpos, data.qvel, sim).astype(jnp.float32), state.amp_obs))
