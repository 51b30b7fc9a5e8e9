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


def test_degraded_clips_are_the_benchmarks_and_a_bad_field_is_refused(tmp_path, motions_dir):
    import pytest

    from mjxrestore.bench.harness import degrade_key
    from mjxrestore.degrade import degrade, preset
    from mjxrestore.motion.io import load_clip
    from mjxrestore.motion.support import grounded

    walk = str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    cfg = probe.degrade_config("default", ["skate_speed=0"])
    assert cfg.skate_speed == 0.0 and cfg.rot_jitter_deg == preset("default").rot_jitter_deg
    with pytest.raises(SystemExit, match="FIELD=NUMBER"):
        probe.degrade_config("default", ["no_such_field=1"])
    paths, clean = probe.degraded_paths([walk], cfg, 0, 20, 0.0, str(tmp_path))
    got = load_clip(paths[0])
    ref = load_clip(walk, fps=30.0, ground_align=True).slice(0, 20)
    want = grounded(degrade(ref, cfg, degrade_key(0, ref.name))[0])
    assert got.num_frames == 20 and set(clean) == {ref.name}
    np.testing.assert_allclose(np.asarray(got.root_pos), np.asarray(want.root_pos), atol=1e-6)
    assert np.abs(np.asarray(got.root_pos) - np.asarray(ref.root_pos)).max() > 1e-3  # degraded
    smooth, _ = probe.degraded_paths([walk], cfg, 0, 20, 2.0, str(tmp_path / "s"))
    assert load_clip(smooth[0]).meta["smoothed_sigma_s"] == pytest.approx(2.0 / 30.0)
