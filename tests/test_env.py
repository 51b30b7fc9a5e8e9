"""The imitation env: tracking under reference replay, residual forces, termination conditions,
relative reward, observation invariance, determinism and NaN isolation.

Two env configs are compiled once per module (MJX compiles take minutes on this CPU): a plain
pre-training env and an adaptation env (relative reward and termination, residual forces).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.env import imitation as E
from mjxrestore.env.config import EnvConfig, TerminationConfig, adaptation_env_config
from mjxrestore.env.observation import BodyState, body_state, observation, obs_size
from mjxrestore.env.reward import tracking_errors
from mjxrestore.env.termination import termination_terms
from mjxrestore.humanoid.mjcf import HumanoidConfig
from mjxrestore.motion import rotations as R
from mjxrestore.motion.formats.deepmimic import load_deepmimic
from mjxrestore.motion.kinematics import clip_kinematics
from mjxrestore.motion.library import build_library

N = 2


@pytest.fixture(scope="module")
def walk(motions_dir):
    return load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30)


@pytest.fixture(scope="module")
def walk_kin(walk):
    return {k: np.asarray(v) for k, v in clip_kinematics(walk).items()}


def _compiled(params):
    reset = jax.jit(jax.vmap(E.reset, in_axes=(None, 0)))
    step = jax.jit(jax.vmap(E.step, in_axes=(None, 0, 0)))
    return reset, step


@pytest.fixture(scope="module")
def plain_env(walk):
    cfg = EnvConfig(num_envs=N, start="zero", action_mode="reference_offset")
    params = E.make_params(cfg, build_library([walk], fps=30), HumanoidConfig(contact_mode="feet"))
    return params, *_compiled(params)


@pytest.fixture(scope="module")
def adapt_env(walk):
    # The walk lifted 1 m into the air: gravity pulls the humanoid down unless a wrench holds it.
    lifted = walk.replace(root_pos=np.asarray(walk.root_pos) + np.array([0.0, 0.0, 1.0]))
    cfg = adaptation_env_config(EnvConfig(num_envs=N, start="zero",
                                          action_mode="reference_offset"))
    params = E.make_params(cfg, build_library([lifted], fps=30), HumanoidConfig(contact_mode="feet"))
    return params, *_compiled(params)


def _keys(seed):
    return jax.random.split(jax.random.PRNGKey(seed), N)


def test_sizes_documented(plain_env, adapt_env):
    params = plain_env[0]
    assert params.static.observation_size == obs_size(1) == 358 + 576
    assert params.static.action_size == 69
    assert adapt_env[0].static.action_size == 69 + 6
    assert params.static.substeps == 8  # 240 Hz physics, 30 Hz control


def test_reference_replay_tracks_walk_for_half_a_second(plain_env, walk_kin):
    """Zero action in reference_offset mode = PD replay of the reference. Open-loop replay drifts
    (the unactuated pelvis is balanced by nothing), so strict termination is relaxed here (a traced
    hyperparameter: no recompile) to measure the tracking itself over 0.5 s."""
    params, reset, step = plain_env
    params = params.replace(hp=params.hp.replace(max_body_dist=jnp.float32(1.0)))
    s = reset(params, _keys(0))
    np.testing.assert_allclose(s.data.qpos[0], walk_kin["qpos"][0], atol=1e-5)
    a = jnp.zeros((N, params.static.action_size))
    errors = []
    for t in range(1, 16):
        s = step(params, s, a)
        assert float(s.done.max()) == 0.0, f"episode ended at step {t}"
        pos = np.asarray(body_state(s.data.qpos[0], s.data.qvel[0]).pos)
        errors.append(np.linalg.norm(pos - walk_kin["joint_pos"][t], axis=-1).mean())
    # Mean joint error over the half second under 10 cm; the first third of a second much closer.
    assert np.mean(errors) < 0.10 and max(errors[:10]) < 0.06, np.round(errors, 3)
    # The humanoid really moved with the clip (it walked ~0.5 m forward).
    assert float(s.data.qpos[0, 0] - walk_kin["qpos"][0, 0]) > 0.3
    # The step did not recompile on the second and later calls.
    assert step._cache_size() == 1


def test_reward_terms_logged_and_bounded(plain_env):
    params, reset, step = plain_env
    s = step(params, reset(params, _keys(1)), jnp.zeros((N, 69)))
    m = {k: np.asarray(v) for k, v in s.metrics.items()}
    for k in ("reward/pos", "reward/rot", "reward/linvel", "reward/angvel", "reward/energy"):
        assert k in m and np.all(np.isfinite(m[k]))
    track = m["reward/pos"] + m["reward/rot"] + m["reward/linvel"] + m["reward/angvel"]
    assert np.all(track > 0.5) and np.all(track <= 1.0)  # near-perfect tracking after one step
    assert np.all(m["reward/energy"] < 0.0)
    np.testing.assert_allclose(np.asarray(s.reward), sum(m[k] for k in m if k.startswith("reward/")),
                               rtol=1e-5)


def test_same_seed_same_trajectory(plain_env):
    params, reset, step = plain_env
    actions = 0.1 * jax.random.normal(jax.random.PRNGKey(3), (4, N, 69))

    def run():
        s = reset(params, _keys(7))
        for a in actions:
            s = step(params, s, a)
        return np.asarray(s.data.qpos), np.asarray(s.obs)

    q1, o1 = run()
    q2, o2 = run()
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(o1, o2)


def test_nan_terminates_only_the_affected_env(plain_env):
    params, reset, step = plain_env
    s = reset(params, _keys(2))
    clean = step(params, s, jnp.zeros((N, 69)))
    poisoned = s.replace(data=s.data.replace(qvel=s.data.qvel.at[1, 10].set(jnp.nan)))
    out = step(params, poisoned, jnp.zeros((N, 69)))
    assert float(out.terminated[1]) == 1.0 and float(out.metrics["nonfinite"][1]) == 1.0
    assert bool(jnp.all(jnp.isfinite(out.obs))) and bool(jnp.all(jnp.isfinite(out.data.qpos)))
    # The poisoned env was reset to its start; the other is exactly as without the poison.
    assert int(out.steps[1]) == 0 and float(out.time[1]) == 0.0
    np.testing.assert_array_equal(np.asarray(out.data.qpos[0]), np.asarray(clean.data.qpos[0]))
    assert float(out.terminated[0]) == 0.0


def test_residual_wrench_cancelling_gravity_makes_it_float(adapt_env):
    params, reset, step = adapt_env
    g = 9.81 * float(params.model.body_mass.sum())
    hold = jnp.zeros((N, 75)).at[:, 69 + 2].set(g / float(params.hp.root_force_scale))
    s0 = reset(params, _keys(4))
    z0 = np.asarray(s0.data.qpos[:, 2])
    s_hold, s_fall = s0, s0
    for _ in range(9):  # 0.3 s: free fall would drop 0.44 m
        s_hold = step(params, s_hold, hold)
        s_fall = step(params, s_fall, jnp.zeros((N, 75)))
    assert np.all(np.abs(np.asarray(s_hold.data.qpos[:, 2]) - z0) < 0.05)
    assert np.all(z0 - np.asarray(s_fall.data.qpos[:, 2]) > 0.3)
    # The force penalty is applied and the force logged.
    assert np.all(np.asarray(s_hold.metrics["reward/residual"]) < 0.0)
    np.testing.assert_allclose(np.asarray(s_hold.metrics["residual_force"]), g, rtol=1e-4)
    assert np.all(np.asarray(s_fall.metrics["reward/residual"]) == 0.0)


def _frame_bodies(walk_kin, t):
    return BodyState(*(jnp.asarray(walk_kin[k][t]) for k in
                       ("joint_pos", "joint_rot", "joint_linvel", "joint_angvel")))


def _hp():
    cfg = EnvConfig()
    t = cfg.termination
    return E.EnvHP(**{f.name: jnp.float32(getattr(t, f.name, getattr(cfg.reward, f.name, 1.0)))
                      for f in dataclasses.fields(E.EnvHP)})


def test_termination_conditions_fire_only_when_they_should(walk_kin):
    hp = _hp()
    ref = _frame_bodies(walk_kin, 10)
    for strict in (True, False):
        terms = termination_terms(hp, ref, ref, strict, True, True)
        assert not any(bool(v) for v in terms.values()), terms
    # strict: one body 0.3 m off; the pelvis on the floor.
    far = ref._replace(pos=ref.pos.at[20, 0].add(0.3))
    assert bool(termination_terms(hp, far, ref, True, True, True)["body_far"])
    low = ref._replace(pos=ref.pos.at[0, 2].set(0.1))
    assert bool(termination_terms(hp, low, ref, True, True, True)["root_low"])
    # relative: drifting 0.6 m sideways trips d_term; a vertical offset alone does not.
    side = ref._replace(pos=ref.pos + jnp.array([0.0, 0.6, 0.0]))
    terms = termination_terms(hp, side, ref, False, True, True)
    assert bool(terms["rel_dist"]) and not bool(terms["fallen"])
    up = ref._replace(pos=ref.pos + jnp.array([0.0, 0.0, 0.2]))
    assert not any(bool(v) for v in termination_terms(hp, up, ref, False, True, True).values())
    # Lying on the floor while the reference walks: height and contact conditions fire.
    lying = ref._replace(pos=ref.pos.at[:, 2].set(0.1))
    terms = termination_terms(hp, lying, ref, False, True, True)
    assert bool(terms["fallen"]) and bool(terms["bad_contact"])
    # ... but not when the reference lies there too (e.g. a get-up clip).
    terms = termination_terms(hp, lying, lying, False, True, True)
    assert not bool(terms["fallen"]) and not bool(terms["bad_contact"])


def test_relative_reward_ignores_vertical_offset_of_reference(walk_kin):
    sim = _frame_bodies(walk_kin, 12)
    ref = _frame_bodies(walk_kin, 13)
    up = ref._replace(pos=ref.pos + jnp.array([0.0, 0.0, 0.15]))
    rel, rel_up = tracking_errors(sim, ref, True), tracking_errors(sim, up, True)
    full, full_up = tracking_errors(sim, ref, False), tracking_errors(sim, up, False)
    np.testing.assert_allclose(float(rel["pos"]), float(rel_up["pos"]), rtol=1e-5)
    # Full reward sees the offset: mean squared error grows by about 0.15^2.
    assert float(full_up["pos"]) > float(full["pos"]) + 0.015


def test_observation_invariant_to_heading_and_horizontal_shift(walk_kin):
    rng = np.random.default_rng(0)
    qpos = jnp.asarray(walk_kin["qpos"][20])
    qvel = jnp.asarray(walk_kin["qvel"][20]) + 0.1 * jnp.asarray(rng.normal(size=75), jnp.float32)
    sim = body_state(qpos, qvel)
    refs = BodyState(*(jnp.asarray(walk_kin[k][21:23]) for k in
                       ("joint_pos", "joint_rot", "joint_linvel", "joint_angvel")))
    yaw = R.quat_from_axis(2, jnp.float32(1.1))
    shift = jnp.array([3.0, -2.0, 0.0])

    def move(b: BodyState) -> BodyState:
        q = jnp.broadcast_to(yaw, b.rot.shape)
        return BodyState(R.quat_rotate(q, b.pos) + shift, R.quat_mul(q, b.rot),
                         R.quat_rotate(q, b.lin), R.quat_rotate(q, b.ang))

    o1 = observation(sim, refs)
    o2 = observation(move(sim), move(refs))
    assert o1.shape == (obs_size(2),)
    np.testing.assert_allclose(np.asarray(o1), np.asarray(o2), atol=2e-5)
    # It does change when only the humanoid moves.
    assert float(jnp.abs(observation(move(sim), refs) - o1).max()) > 0.1


def test_termination_config_validated():
    with pytest.raises(ValueError, match="env.termination.mode"):
        TerminationConfig(mode="lenient")


def test_foot_contact_slip_and_depth_by_hand():
    """The sole points of a standing rest pose lie on the floor: sliding the whole body at
    0.5 m/s gives slip 4 x 0.5 = 2 m/s (four points, weight 1) and depth 0; lifted by half the
    contact band the weight is 1/2 (slip 1 m/s); lifted above it 0; sunk by 1 cm, depth
    4 x 0.01 m and full weight. A spin about the vertical through the pelvis at 1 rad/s moves
    each point at its horizontal distance from the axis."""
    from mjxrestore.env.reward import SOLE_CONTACT_BAND, foot_contact
    from mjxrestore.humanoid.skeleton import Skeleton
    from mjxrestore.metrics import body

    qpos = np.zeros(76, np.float32)
    qpos[2], qpos[3] = Skeleton().rest_root_height(), 1.0
    pts = np.asarray(body.sole_points(*body_state(jnp.asarray(qpos),
                                                  jnp.zeros(75)).__getitem__(slice(0, 2))))
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-5)  # the rest pose stands on its soles

    def at(dz, vx=0.0, wz=0.0):
        q = qpos.copy()
        q[2] += dz
        v = np.zeros(75, np.float32)
        v[0], v[5] = vx, wz
        return {k: float(x) for k, x in foot_contact(body_state(jnp.asarray(q),
                                                                jnp.asarray(v))).items()}

    np.testing.assert_allclose(at(0.0, vx=0.5)["slip"], 2.0, rtol=1e-4)
    assert at(0.0, vx=0.5)["depth"] == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(at(0.5 * SOLE_CONTACT_BAND, vx=0.5)["slip"], 1.0, rtol=1e-3)
    assert at(1.5 * SOLE_CONTACT_BAND, vx=0.5)["slip"] == 0.0
    sunk = at(-0.01, vx=0.5)
    np.testing.assert_allclose([sunk["slip"], sunk["depth"]], [2.0, 0.04], rtol=1e-3)
    spin = at(0.0, wz=1.0)["slip"]
    np.testing.assert_allclose(spin, np.sum(np.linalg.norm(pts[:, :2] - qpos[:2], axis=-1)),
                               rtol=1e-4)
