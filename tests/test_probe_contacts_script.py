"""experiments/probe_contacts.py's MuJoCo geometry: the lowest point of each geom and the foot
contacts it tracks, on a humanoid lowered into the floor by a known depth."""

import mujoco
import numpy as np

from experiment_scripts import load_script
from mjxrestore.humanoid.mjcf import HumanoidConfig, build_model, humanoid_index

probe = load_script("probe_contacts")


def test_lowest_points_and_foot_contacts_at_a_known_depth():
    m = build_model(HumanoidConfig(contact_mode="floor"))
    d = mujoco.MjData(m)
    feet = list(humanoid_index(m).foot_geom_ids)
    d.qpos[:] = m.qpos0
    mujoco.mj_forward(m, d)
    low = probe.geom_lowest_z(m, d)
    assert np.isinf(low[0])  # the floor plane has no lowest point
    # The rest pose stands on its foot boxes: their bottoms at the floor.
    np.testing.assert_allclose(low[feet], 0.0, atol=1e-4)
    d.qpos[2] -= 0.004  # 4 mm into the floor
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(probe.geom_lowest_z(m, d)[feet], -0.004, atol=1e-4)
    contacts = probe.foot_contacts(m, d, feet)
    assert {g for g, _, _ in contacts} == set(feet)  # every foot and toe box touches
    for g, local, world in contacts:
        assert abs(world[2]) < 1e-4  # the foot's material point at the floor's surface
        back = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3) @ local
        np.testing.assert_allclose(back, world, atol=1e-9)
