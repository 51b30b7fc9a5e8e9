"""The generated SMPL humanoid: layout, gains and limits, geometry, contact modes, PD standing."""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import yaml
from mujoco import mjx
from mujoco.mjx._src import collision_driver as mjx_collision_driver
from omegaconf import OmegaConf

from mjxrestore.humanoid import contacts, mjcf
from mjxrestore.humanoid.mjcf import HINGE_NAMES, HumanoidConfig
from mjxrestore.humanoid.skeleton import (FEET, JOINT_GROUP, JOINT_INDEX, JOINT_NAMES,
                                          MASSES, MJCF_ORDER, PARENTS, REST_OFFSETS,
                                          SOLE_BELOW_ANKLE, Skeleton)

HOLD_SECONDS = 2.0


@pytest.fixture(scope="module")
def models():
    return {mode: mjcf.build_model(HumanoidConfig(contact_mode=mode))
            for mode in contacts.CONTACT_MODES}


def _qadr(name):
    return 7 + HINGE_NAMES.index(name)


def _lowest_foot_point(geom_xpos, geom_xmat, half_sizes):
    """Lowest world z over the corners of the foot boxes: geom_xpos [..., 4, 3], geom_xmat
    [..., 4, 9] or [..., 4, 3, 3], half_sizes [4, 3]. Negative = penetration of the floor."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    local = signs[None] * np.asarray(half_sizes)[:, None]  # [4, 8, 3] corners in each box frame
    xmat = np.asarray(geom_xmat)
    if xmat.shape[-1] == 9:
        xmat = xmat.reshape(xmat.shape[:-1] + (3, 3))
    corner_z = np.asarray(geom_xpos)[..., None, 2] + np.einsum("...gj,gcj->...gc", xmat[..., 2, :],
                                                                local)
    return corner_z.min(axis=(-1, -2))


def _tilt_deg(quat):
    """Angle between the pelvis' up axis and the world's up axis (degrees)."""
    up = np.zeros(3)
    mujoco.mju_rotVecQuat(up, np.array([0.0, 0.0, 1.0]), np.asarray(quat, np.float64))
    return float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))


# --- layout ---------------------------------------------------------------------------------------


def test_layout_names_order_and_masses(models):
    m = models["feet"]
    assert (m.nq, m.nv, m.nu) == (76, 75, 69)
    assert [m.body(k).name for k in range(1, m.nbody)] == [JOINT_NAMES[j] for j in MJCF_ORDER]
    assert [m.joint(k).name for k in range(m.njnt)] == ["root"] + list(HINGE_NAMES)
    assert [m.actuator(k).name for k in range(m.nu)] == list(HINGE_NAMES)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    # Hinges x, y, z at the body origin, in that order.
    np.testing.assert_array_equal(m.jnt_axis[1:], np.tile(np.eye(3), (23, 1)))
    np.testing.assert_array_equal(m.jnt_pos[1:], 0.0)
    # Body k sits at its SMPL joint's rest offset with identity orientation; pelvis at rest height.
    for k in range(2, m.nbody):
        j = MJCF_ORDER[k - 1]
        assert m.body_parentid[k] == 1 + MJCF_ORDER.index(PARENTS[j])
        np.testing.assert_allclose(m.body_pos[k], REST_OFFSETS[j], atol=1e-9)
    np.testing.assert_allclose(m.body_quat[1:], np.tile([1.0, 0, 0, 0], (24, 1)))
    assert m.body_pos[1, 2] == pytest.approx(Skeleton().rest_root_height())
    # hips 0.09 + thigh 0.38 + shank 0.40 below the pelvis, then the sole.
    assert m.body_pos[1, 2] == pytest.approx(0.87 + SOLE_BELOW_ANKLE)
    np.testing.assert_allclose(m.qpos0, mjcf.rest_qpos())
    # Masses per body and in total.
    idx = mjcf.humanoid_index(m)
    np.testing.assert_allclose(m.body_mass[idx.body_ids], MASSES, rtol=1e-9)
    assert idx.total_mass == pytest.approx(MASSES.sum())
    assert m.body_mass.sum() == pytest.approx(MASSES.sum())


def test_index_maps(models):
    m = models["floor"]
    idx = mjcf.humanoid_index(m)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    # body_ids put MuJoCo's rest pose into SMPL order.
    np.testing.assert_allclose(d.xpos[idx.body_ids],
                               Skeleton().rest_positions() + [0, 0, m.qpos0[2]], atol=1e-9)
    np.testing.assert_array_equal(idx.hinge_qpos_adr, 7 + np.arange(69))
    np.testing.assert_array_equal(idx.hinge_dof_adr, 6 + np.arange(69))
    np.testing.assert_array_equal(idx.actuator_ids, np.arange(69))
    for h, name in enumerate(HINGE_NAMES):
        assert JOINT_NAMES[idx.hinge_smpl_joint[h]] + "_" + "xyz"[idx.hinge_axis[h]] == name
        assert m.joint(int(idx.hinge_joint_ids[h])).name == name
    assert [m.geom(int(g)).name for g in idx.foot_geom_ids] == list(FEET)
    assert [m.body(int(b)).name for b in idx.foot_body_ids] == list(FEET)
    assert m.geom_type[idx.floor_geom_id] == mujoco.mjtGeom.mjGEOM_PLANE
    assert (idx.root_joint_id, idx.root_qpos_adr, idx.root_dof_adr) == (0, 0, 0)
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="nq 76"):
        mjcf.humanoid_index(other)


def test_gains_ranges_and_joint_options(models):
    cfg = HumanoidConfig()
    m = models["feet"]
    idx = mjcf.humanoid_index(m)
    for h, name in enumerate(HINGE_NAMES):
        group = JOINT_GROUP[name[:-2]]
        assert idx.kp[h] == pytest.approx(cfg.kp[group])
        assert idx.kd[h] == pytest.approx(cfg.kd[group])
        lo, hi = np.deg2rad(cfg.joint_limits[name])
        np.testing.assert_allclose(m.jnt_range[idx.hinge_joint_ids[h]], [lo, hi], rtol=1e-8)
        np.testing.assert_allclose([idx.ctrl_lower[h], idx.ctrl_upper[h]], [lo, hi], rtol=1e-8)
    assert m.jnt_limited[1:].all() and m.actuator_ctrllimited.all()
    assert not m.actuator_forcelimited.any()
    np.testing.assert_allclose(m.dof_armature[6:], cfg.armature)
    np.testing.assert_allclose(m.dof_damping[6:], cfg.damping)
    np.testing.assert_array_equal(m.dof_armature[:6], 0.0)  # the free joint is not a motor
    np.testing.assert_array_equal(m.dof_damping[:6], 0.0)
    assert m.opt.timestep == pytest.approx(1 / 240)
    np.testing.assert_allclose(m.geom_solref[0], [0.01, 1.0])
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (m.opt.iterations, m.opt.ls_iterations) == (4, 8)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    # The actuator is tau = kp (ctrl - q) - kd qdot: check MuJoCo's force for a set state.
    d = mujoco.MjData(m)
    h = HINGE_NAMES.index("L_Knee_y")
    d.qpos[7 + h], d.qvel[6 + h], d.ctrl[h] = 0.3, -1.5, 0.5
    mujoco.mj_forward(m, d)
    assert d.actuator_force[h] == pytest.approx(800.0 * (0.5 - 0.3) - 80.0 * (-1.5))

    # Overrides: other options, a torque cap, a hinge left unlimited.
    limits = dict(cfg.joint_limits)
    del limits["Head_z"]
    cfg2 = HumanoidConfig(solver="cg", iterations=7, jacobian="dense", integrator="euler",
                          torque_limits={"legs": 250.0}, joint_limits=limits,
                          kp={**cfg.kp, "hands": 123.0})
    m2 = mjcf.build_model(cfg2)
    idx2 = mjcf.humanoid_index(m2)
    assert m2.opt.solver == mujoco.mjtSolver.mjSOL_CG and m2.opt.iterations == 7
    assert m2.opt.jacobian == mujoco.mjtJacobian.mjJAC_DENSE
    assert m2.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    legs = np.array([JOINT_GROUP[n[:-2]] == "legs" for n in HINGE_NAMES])
    assert m2.actuator_forcelimited[legs].all() and not m2.actuator_forcelimited[~legs].any()
    np.testing.assert_allclose(m2.actuator_forcerange[legs], [[-250.0, 250.0]] * legs.sum())
    hz = HINGE_NAMES.index("Head_z")
    assert not m2.jnt_limited[idx2.hinge_joint_ids[hz]]
    assert (idx2.ctrl_lower[hz], idx2.ctrl_upper[hz]) == (-np.inf, np.inf)
    assert idx2.kp[HINGE_NAMES.index("L_Hand_x")] == pytest.approx(123.0)


def test_limits_mirror_and_follow_the_geometry(models):
    cfg = HumanoidConfig()
    for name in HINGE_NAMES:
        if name.startswith("R_"):
            lo, hi = cfg.joint_limits["L_" + name[2:]]
            expect = [lo, hi] if name.endswith("_y") else [-hi, -lo]
            assert cfg.joint_limits[name] == expect, name

    m = models["feet"]
    idx = mjcf.humanoid_index(m)
    d = mujoco.MjData(m)

    def pos_after(hinge, deg, joint):
        assert cfg.joint_limits[hinge][0] <= deg <= cfg.joint_limits[hinge][1], hinge
        d.qpos[:] = m.qpos0
        d.qpos[_qadr(hinge)] = np.deg2rad(deg)
        mujoco.mj_kinematics(m, d)
        return d.xpos[idx.body_ids[JOINT_INDEX[joint]]].copy()

    def rest(joint):
        d.qpos[:] = m.qpos0
        mujoco.mj_kinematics(m, d)
        return d.xpos[idx.body_ids[JOINT_INDEX[joint]]].copy()

    for side, s in (("L", 1.0), ("R", -1.0)):
        # Knee flexion 90 deg: the ankle goes backwards to the knee's height.
        ankle, knee = pos_after(f"{side}_Knee_y", 90.0, f"{side}_Ankle"), rest(f"{side}_Knee")
        assert ankle[0] < knee[0] - 0.35 and abs(ankle[2] - knee[2]) < 0.05
        # Hip flexion (negative y) 90 deg: the knee comes forwards to the hip's height.
        knee, hip = pos_after(f"{side}_Hip_y", -90.0, f"{side}_Knee"), rest(f"{side}_Hip")
        assert knee[0] > hip[0] + 0.35 and abs(knee[2] - hip[2]) < 0.05
        # Hip abduction 45 deg moves the knee outwards.
        knee = pos_after(f"{side}_Hip_x", s * 45.0, f"{side}_Knee")
        assert s * knee[1] > s * rest(f"{side}_Knee")[1] + 0.2
        # Plantarflexion (positive y) points the toes down.
        toe = pos_after(f"{side}_Ankle_y", 45.0, f"{side}_Foot")
        assert toe[2] < rest(f"{side}_Foot")[2] - 0.05
        # Arm down to the side: the elbow ends below the shoulder.
        elbow, shoulder = pos_after(f"{side}_Shoulder_x", -s * 90.0, f"{side}_Elbow"), rest(
            f"{side}_Shoulder")
        assert elbow[2] < shoulder[2] - 0.25 and abs(elbow[1] - shoulder[1]) < 0.03
        # Arm forwards: the elbow ends in front of the shoulder.
        elbow = pos_after(f"{side}_Shoulder_z", -s * 90.0, f"{side}_Elbow")
        assert elbow[0] > shoulder[0] + 0.25
        # Elbow flexion 90 deg brings the wrist forwards.
        wrist, elbow = pos_after(f"{side}_Elbow_z", -s * 90.0, f"{side}_Wrist"), rest(
            f"{side}_Elbow")
        assert wrist[0] > elbow[0] + 0.2


def test_feet_are_boxes_on_the_sole(models):
    m = models["feet"]
    idx = mjcf.humanoid_index(m)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    for name in FEET:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        # Axis-aligned at rest: the bottom face is centre z minus half height, on the floor.
        assert d.geom_xpos[g, 2] - m.geom_size[g, 2] == pytest.approx(0.0, abs=1e-9)
    for side in "LR":
        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_Ankle")
        toe_joint = d.xpos[idx.body_ids[JOINT_INDEX[f"{side}_Foot"]]]
        ankle_joint = d.xpos[idx.body_ids[JOINT_INDEX[f"{side}_Ankle"]]]
        # The foot box reaches from behind the ankle forward to the toe joint.
        assert d.geom_xpos[foot, 0] + m.geom_size[foot, 0] == pytest.approx(toe_joint[0])
        assert d.geom_xpos[foot, 0] - m.geom_size[foot, 0] < ankle_joint[0] - 0.03
        assert ankle_joint[2] == pytest.approx(SOLE_BELOW_ANKLE)
    kinds = {mujoco.mjtGeom(t).name for t in m.geom_type}
    assert kinds == {"mjGEOM_PLANE", "mjGEOM_CAPSULE", "mjGEOM_BOX", "mjGEOM_SPHERE"}


# --- contacts -------------------------------------------------------------------------------------


def _colliding_geom_pairs_with_huge_margin(m):
    """Ask MuJoCo itself which geom pairs it tests: with a 5 m margin every allowed pair of the
    (< 2 m tall) humanoid and the floor reports a contact."""
    big = copy.copy(m)
    big.geom_margin[:] = 5.0
    d = mujoco.MjData(big)
    mujoco.mj_kinematics(big, d)
    mujoco.mj_collision(big, d)
    return {tuple(sorted((int(c.geom1), int(c.geom2)))) for c in d.contact[:d.ncon]}


def test_candidate_pairs_per_mode(models):
    idx = mjcf.humanoid_index(models["feet"])
    floor = int(idx.floor_geom_id)
    body_geoms = [g for g in range(models["feet"].ngeom) if g != floor]
    expected = {
        "feet": {(floor, int(g)) for g in idx.foot_geom_ids},
        "floor": {(floor, g) for g in body_geoms},
    }
    m_full = models["full"]
    # The same model without its <exclude> list: which bodies touch at rest?
    xml = mjcf.build_mjcf(HumanoidConfig(contact_mode="full"))
    probe = mujoco.MjModel.from_xml_string(xml[:xml.index("<contact>")]
                                           + xml[xml.index("</contact>") + len("</contact>"):])
    assert probe.nexclude == 0
    excluded = {frozenset(p) for p in contacts.rest_touching_body_pairs(probe, probe.qpos0)}
    assert contacts.rest_touching_body_pairs(m_full, m_full.qpos0) == []
    self_pairs = set()
    for a in body_geoms:
        for b in body_geoms:
            ba, bb = m_full.geom_bodyid[a], m_full.geom_bodyid[b]
            names = frozenset((m_full.body(ba).name, m_full.body(bb).name))
            if (a < b and m_full.body_parentid[ba] != bb and m_full.body_parentid[bb] != ba
                    and names not in excluded):
                self_pairs.add((a, b))
    expected["full"] = expected["floor"] | self_pairs
    box = mujoco.mjtGeom.mjGEOM_BOX
    for mode, m in models.items():
        assert contacts.candidate_geom_pairs(m) == expected[mode], mode
        # MJX's own pair filter (what mjx.step will test) agrees.
        mjx_pairs = {tuple(sorted((int(a), int(b))))
                     for a, b, _ in mjx_collision_driver.geom_pairs(m)}
        assert mjx_pairs == expected[mode], mode
        # So does MuJoCo C's collision detector (its box-box test drops far pairs even within the
        # margin, so those may be missing but nothing else).
        reported = _colliding_geom_pairs_with_huge_margin(m)
        assert reported <= expected[mode], mode
        assert {p for p in expected[mode] if not (m.geom_type[list(p)] == box).all()} <= reported
    # The thighs overlap under the pelvis and the lower and upper chest overlap: excluded; shins,
    # arms and the head stay free to collide with the rest.
    assert excluded == {frozenset(("L_Hip", "R_Hip")), frozenset(("Spine1", "Spine3"))}
    assert m_full.nexclude == 2
    assert len(self_pairs) == 23 * 22 // 2 - 2


def test_contacts_standing_lying_and_crossing(models):
    feet_pairs = {(n, "world") for n in FEET}
    for mode, m in models.items():
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        d.qpos[2] -= 1e-3  # rest pose standing, the soles 1 mm into the floor
        mujoco.mj_forward(m, d)
        assert contacts.contact_body_pairs(m, d) == feet_pairs, mode
        np.testing.assert_allclose([c.dist for c in d.contact[:d.ncon]], -1e-3, atol=1e-9)

    # Dropped on its back from 30 cm: with floor contacts the torso lands on the floor; with feet
    # contacts only the heels catch and the upper body sinks through the floor.
    result = {}
    for mode in ("feet", "floor"):
        m = models[mode]
        idx = mjcf.humanoid_index(m)
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        d.qpos[2] = 0.3
        d.qpos[3:7] = [np.cos(-np.pi / 4), 0.0, np.sin(-np.pi / 4), 0.0]  # -90 deg about y
        d.ctrl[:] = m.qpos0[7:]
        for _ in range(120):
            mujoco.mj_step(m, d)
        result[mode] = (contacts.contact_body_pairs(m, d),
                        d.xpos[idx.body_ids[JOINT_INDEX["Spine3"]], 2],
                        min(c.dist for c in d.contact[:d.ncon]))
    pairs, chest_z, min_dist = result["floor"]
    assert ("Spine3", "world") in pairs and 0.05 < chest_z < 0.2 and min_dist > -0.01
    pairs, chest_z, _ = result["feet"]
    assert all(p in feet_pairs for p in pairs) and chest_z < -0.3

    # Right leg swung 35 deg across the left one (pelvis raised): shin hits shin in "full" only.
    for mode, m in models.items():
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        d.qpos[2] += 0.2
        d.qpos[_qadr("R_Hip_x")] = np.deg2rad(35.0)
        mujoco.mj_forward(m, d)
        pairs = contacts.contact_body_pairs(m, d)
        if mode == "full":
            assert ("L_Knee", "R_Knee") in pairs
        else:
            assert pairs == set()


def test_put_model_each_mode(models):
    for mode, m in models.items():
        mx = mjcf.put_model(m)
        assert isinstance(mx, mjx.Model) and mx.nq == 76 and mx.nu == 69
    with pytest.raises(ValueError, match="impl"):
        mjcf.put_model(models["feet"], impl="cuda")
    try:
        import warp  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="warp"):
            mjcf.put_model(models["feet"], impl="warp")


# --- PD standing ----------------------------------------------------------------------------------


def _check_stand(pelvis_z, pelvis_quat, ankle_z, min_dist, z0, where):
    """pelvis_z [T], pelvis_quat [T, 4], ankle_z [T, 2], min_dist [T] (lowest foot point)."""
    assert np.all(np.abs(np.asarray(pelvis_z) - z0) < 0.03), where
    assert max(_tilt_deg(q) for q in np.asarray(pelvis_quat)) < 3.0, where
    assert np.all(np.abs(np.asarray(ankle_z) - SOLE_BELOW_ANKLE) < 0.01), where
    assert np.min(min_dist) > -0.01, where


@pytest.fixture(scope="module")
def mujoco_hold(models):
    """Two seconds of PD hold of the rest pose in MuJoCo C for every mode."""
    out = {}
    for mode, m in models.items():
        idx = mjcf.humanoid_index(m)
        ankles = idx.body_ids[[JOINT_INDEX["L_Ankle"], JOINT_INDEX["R_Ankle"]]]
        d = mujoco.MjData(m)
        d.ctrl[:] = m.qpos0[7:]
        rec = {"z": [], "quat": [], "ankle_z": [], "dist": []}
        for _ in range(int(round(HOLD_SECONDS / m.opt.timestep))):
            mujoco.mj_step(m, d)
            rec["z"].append(d.qpos[2])
            rec["quat"].append(d.qpos[3:7].copy())
            rec["ankle_z"].append(d.xpos[ankles, 2].copy())
            rec["dist"].append(_lowest_foot_point(d.geom_xpos[idx.foot_geom_ids],
                                              d.geom_xmat[idx.foot_geom_ids],
                                              m.geom_size[idx.foot_geom_ids]))
            assert contacts.contact_body_pairs(m, d) <= {(n, "world") for n in FEET}
        out[mode] = {k: np.array(v) for k, v in rec.items()}
    return out


def test_pd_hold_mujoco(models, mujoco_hold):
    for mode, rec in mujoco_hold.items():
        _check_stand(rec["z"], rec["quat"], rec["ankle_z"], rec["dist"], models[mode].qpos0[2],
                     f"MuJoCo {mode}")


def test_pd_hold_mjx(models, mujoco_hold):
    m = models["feet"]
    idx = mjcf.humanoid_index(m)
    mx = mjcf.put_model(m)
    ankles = jnp.asarray(idx.body_ids[[JOINT_INDEX["L_Ankle"], JOINT_INDEX["R_Ankle"]]])
    feet = jnp.asarray(idx.foot_geom_ids)
    steps = int(round(HOLD_SECONDS / m.opt.timestep))

    @jax.jit
    def hold(d):
        def step(d, _):
            d = mjx.step(mx, d)
            return d, (d.qpos[2], d.qpos[3:7], d.xpos[ankles, 2], d.geom_xpos[feet],
                       d.geom_xmat[feet])
        return jax.lax.scan(step, d, None, length=steps)[1]

    d0 = mjx.make_data(mx).replace(qpos=jnp.asarray(m.qpos0, jnp.float32),
                                   ctrl=jnp.asarray(m.qpos0[7:], jnp.float32))
    z, quat, ankle_z, foot_pos, foot_mat = jax.device_get(hold(d0))
    dist = _lowest_foot_point(foot_pos, foot_mat, m.geom_size[idx.foot_geom_ids])
    assert np.all(np.isfinite(z))
    _check_stand(z, quat, ankle_z, dist, m.qpos0[2], "MJX feet")
    # MJX and MuJoCo C settle to the same height.
    assert z[-1] == pytest.approx(mujoco_hold["feet"]["z"][-1], abs=2e-3)


# --- config ---------------------------------------------------------------------------------------


def test_yaml_matches_defaults_and_works_as_omegaconf_schema(repo_root):
    with open(repo_root / "configs" / "humanoid.yaml") as f:
        from_yaml = yaml.safe_load(f)["humanoid"]  # a partial root config (mjxrestore.config)
    assert from_yaml == dataclasses.asdict(HumanoidConfig())

    schema = OmegaConf.structured(HumanoidConfig)
    merged = OmegaConf.merge(schema, OmegaConf.create(from_yaml),
                             OmegaConf.from_dotlist(["contact_mode=full",
                                                     "joint_limits.L_Knee_y=[0.0,120.0]",
                                                     "kp.legs=900"]))
    cfg = OmegaConf.to_object(merged)
    assert isinstance(cfg, HumanoidConfig) and cfg.contact_mode == "full"
    assert cfg.joint_limits["L_Knee_y"] == [0.0, 120.0]
    assert cfg.joint_limits["R_Knee_y"] == [-5.0, 160.0]  # merged, not replaced
    m = mjcf.build_model(cfg)
    h = HINGE_NAMES.index("L_Knee_y")
    np.testing.assert_allclose(m.jnt_range[1 + h], np.deg2rad([0.0, 120.0]))
    assert m.actuator_gainprm[h, 0] == 900.0
    with pytest.raises(Exception):
        OmegaConf.merge(schema, {"iterations": "many"})


@pytest.mark.parametrize("field, value, match", [
    ("contact_mode", "hands", "contact_mode"),
    ("solver", "pgs", "solver"),
    ("jacobian", "diagonal", "jacobian"),
    ("integrator", "verlet", "integrator"),
    ("timestep", 0.0, "timestep"),
    ("iterations", 0, "iterations"),
    ("ls_iterations", 2.5, "ls_iterations"),
    ("armature", -0.1, "armature"),
    ("friction", float("nan"), "friction"),
    ("kp", {"legs": 1.0}, "kp"),
    ("kd", {**HumanoidConfig().kd, "legs": -1.0}, "kd.legs"),
    ("torque_limits", {"wings": 5.0}, "torque_limits"),
    ("torque_limits", None, "torque_limits"),
    ("joint_limits", {"L_Knee_q": [0.0, 1.0]}, "L_Knee_q"),
    ("joint_limits", {"Pelvis_x": [0.0, 1.0]}, "Pelvis_x"),
    ("joint_limits", {"L_Knee_y": [10.0, -10.0]}, "L_Knee_y"),
    ("joint_limits", {"L_Knee_y": [0.0]}, "L_Knee_y"),
    ("solref", [0.02], "solref"),
    ("solimp", [0.9, 0.95, 0.0], "solimp"),
    ("solimp", [0.99, 0.9, 0.001], "solimp"),
    ("cone", "conical", "cone"),
    ("impratio", 0.0, "impratio"),
    ("refsafe", "no", "refsafe"),
])
def test_config_rejects_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        HumanoidConfig(**{field: value})
    cfg = HumanoidConfig()
    setattr(cfg, field, value)  # mutated after construction: caught when building
    with pytest.raises(ValueError, match=match):
        mjcf.build_mjcf(cfg)


def test_contact_softness_and_cone_reach_every_geom():
    """solref/solimp are set on every geom (the floor's and the body's, so their contacts use
    them), cone and impratio on the model's options; the defaults are MuJoCo's own but for the
    time constant (0.01 s, MuJoCo's 0.02: the 1/240 s step allows it)."""
    default = mjcf.build_model(HumanoidConfig(contact_mode="floor"))
    np.testing.assert_allclose(default.geom_solref, np.tile([0.01, 1.0], (default.ngeom, 1)))
    np.testing.assert_allclose(default.geom_solimp[:, :3],
                               np.tile([0.9, 0.95, 0.001], (default.ngeom, 1)))
    assert default.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and default.opt.impratio == 1.0
    m = mjcf.build_model(HumanoidConfig(contact_mode="floor", solref=[0.0167, 1.0],
                                        solimp=[0.99, 0.995, 0.001], cone="elliptic",
                                        impratio=10.0))
    np.testing.assert_allclose(m.geom_solref, np.tile([0.0167, 1.0], (m.ngeom, 1)))
    np.testing.assert_allclose(m.geom_solimp[:, :3], np.tile([0.99, 0.995, 0.001], (m.ngeom, 1)))
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 10.0


def test_refsafe_off_disables_mujocos_time_constant_floor():
    """refsafe=false sets MuJoCo's disable flag, so a 1/120 s step keeps a 0.01 s contact time
    constant (with the flag, MuJoCo raises it to two steps, 0.0167 s): the contact's reference
    stiffness, visible in the constraint's efc_KBIP, differs between the two."""
    import mujoco as mj

    def stiffness(refsafe):
        m = mjcf.build_model(HumanoidConfig(contact_mode="floor", timestep=1 / 120,
                                            solref=[0.01, 1.0], refsafe=refsafe))
        d = mj.MjData(m)
        d.qpos[2] -= 0.02  # the rest pose pushed into the floor: contacts exist
        mj.mj_forward(m, d)
        assert d.ncon > 0
        return m, d.efc_KBIP[: d.nefc, 0].max()

    safe, k_safe = stiffness(True)
    unsafe, k_unsafe = stiffness(False)
    assert not safe.opt.disableflags & mj.mjtDisableBit.mjDSBL_REFSAFE
    assert unsafe.opt.disableflags & mj.mjtDisableBit.mjDSBL_REFSAFE
    # K ~ 1 / (dmax^2 timeconst^2 dampratio^2): (0.0167 / 0.01)^2 = 2.8x stiffer without the floor
    np.testing.assert_allclose(k_unsafe / k_safe, (2 / 120 / 0.01) ** 2, rtol=1e-3)


def test_other_offsets_scale_the_model():
    sk = Skeleton(offsets=REST_OFFSETS * 1.1)
    m = mjcf.build_model(HumanoidConfig(contact_mode="floor"), sk)
    for k in range(2, m.nbody):
        np.testing.assert_allclose(m.body_pos[k], 1.1 * REST_OFFSETS[MJCF_ORDER[k - 1]], atol=1e-9)
    assert m.qpos0[2] == pytest.approx(1.1 * 0.87 + SOLE_BELOW_ANKLE)
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[2] -= 1e-3  # still standing on the soles only
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose([c.dist for c in d.contact[:d.ncon]], -1e-3, atol=1e-9)
    assert contacts.contact_body_pairs(m, d) == {(n, "world") for n in FEET}
    thigh = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "L_Hip")
    # Capsule half length grows with the bone: (1.1 * 0.382 - 2 * 0.065) / 2.
    thigh_length = 1.1 * np.linalg.norm(REST_OFFSETS[JOINT_INDEX["L_Knee"]])
    assert m.geom_size[thigh, 1] == pytest.approx((thigh_length - 0.13) / 2)
    with pytest.raises(ValueError, match="SMPL-24"):
        mjcf.build_mjcf(skeleton=Skeleton(parents=(-1,) + (0,) * 23))


def test_importing_the_env_prints_nothing_where_warp_is_absent():
    """MJX prints "Failed to import warp" lines on import without warp-lang; ours stay quiet there
    (and keep them where warp-lang is installed but broken: only the absent case is expected)."""
    import importlib.util
    import subprocess
    import sys

    code = ("import mjxrestore.env.imitation, mjxrestore.env.brax_env\n"
            "from mujoco import mjx\nprint('ok', hasattr(mjx, 'step'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    if importlib.util.find_spec("warp") is None:
        assert r.stdout == "ok True\n"
    else:
        assert r.stdout.endswith("ok True\n")
