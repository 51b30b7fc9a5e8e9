"""The physics of the simulated humanoid's feet, and the metrics on simulated motion.

A quiet standing body (PD targets holding the rest pose, body-floor contacts, the default contact
settings) must sink about a millimetre and not slide under a small push; and ground penetration
GP computed from its simulated states (through the same clip conversion a restored motion takes)
must agree with MuJoCo's own contact depth. Plain MuJoCo, no MJX compile: seconds.
"""

import mujoco
import numpy as np
import pytest

from mjxrestore.humanoid.mjcf import HumanoidConfig, build_model
from mjxrestore.metrics.physical import clip_physical_metrics
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import from_qpos

SECONDS = 2.0


@pytest.fixture(scope="module")
def standing():
    """2 s of a PD-held rest pose on the floor, a 30 N forward push on the pelvis in the second
    second: qpos at 30 Hz, MuJoCo's deepest contact per frame, the left foot geom's x."""
    m = build_model(HumanoidConfig(contact_mode="floor"))
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.ctrl[:] = m.qpos0[7:]
    pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "Pelvis")
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "L_Ankle")
    every = int(round(1.0 / (30.0 * m.opt.timestep)))
    qpos, depth, foot_x = [], [], []
    for t in range(int(round(SECONDS / m.opt.timestep))):
        if t * m.opt.timestep >= 1.0:
            d.xfrc_applied[pelvis, 0] = 30.0
        mujoco.mj_step(m, d)
        if (t + 1) % every == 0:
            qpos.append(d.qpos.copy())
            depth.append(max([-d.contact[i].dist for i in range(d.ncon)] + [0.0]))
            foot_x.append(d.geom_xpos[foot, 0])
    return np.array(qpos), np.array(depth), np.array(foot_x)


def test_a_standing_body_sinks_about_a_millimetre_and_holds(standing):
    qpos, depth, foot_x = standing
    settled = depth[15:30]  # 0.5-1.0 s, before the push
    assert 0.1e-3 < settled.mean() < 1.5e-3, settled.mean()
    # A 30 N push (5 % of the weight, far inside the friction cone) for 1 s: the foot creeps by
    # less than 5 mm (MuJoCo's soft friction), it does not slide.
    assert abs(foot_x[-1] - foot_x[30]) < 5e-3, foot_x[-1] - foot_x[30]
    assert qpos[-1, 2] > 0.85  # still standing


def test_ground_penetration_of_simulated_states_matches_mujoco(standing):
    """GP of the clip made from the simulated qpos (what `restored_clip` does) is MuJoCo's own
    depth to within half a millimetre: on simulated motion the metric measures the simulation."""
    qpos, depth, _ = standing
    root, local = from_qpos(qpos[15:30].astype(np.float32))
    gp = clip_physical_metrics(Clip(30.0, np.asarray(root), np.asarray(local)))
    assert gp["gp_rate"] == 1.0  # every settled frame slightly below the floor
    assert gp["gp"] == pytest.approx(1000 * depth[15:30].mean(), abs=0.5)
    assert gp["fs"] < 0.5  # mm/frame: a body that stands does not skate by the metric either
