"""Physical metrics on a SMPL mesh: lowest vertex (GP, Float), sole vertices (FS) and inscribed part
capsules (SP), on the synthetic SMPL model of test_smpl_model (8-vertex cubes of half-size 2 cm
around every joint, each vertex weighted fully to its joint), and the wiring into restore's summary
and the benchmark's evaluate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_smpl_model import _model_arrays

from mjxrestore.humanoid import skeleton as S
from mjxrestore.humanoid.smpl_model import SMPLModel, SMPLModelError
from mjxrestore.metrics import physical as P
from mjxrestore.motion import rotations as R
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import forward_kinematics

J = S.JOINT_INDEX
HALF = 0.02  # cube half-size of the synthetic model (m)
OWNER = np.repeat(np.arange(24), 8)  # vertex -> joint of the synthetic model
IDENT = np.array([1.0, 0.0, 0.0, 0.0])
T = 6  # frames of every test clip (one compiled program per function)
# The metrics under jit, as the harness runs them (compiled once per input signature).
MESH_METRICS = jax.jit(P.mesh_physical_metrics)
CAPSULE_METRICS = jax.jit(P.physical_metrics)
SELF_PEN = jax.jit(P.mesh_self_penetration)
SKATE = jax.jit(P.mesh_foot_skate)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    d, _ = _model_arrays()
    path = tmp_path_factory.mktemp("smpl_metrics") / "SMPL_SYNTH.npz"
    np.savez(path, **d)
    return str(path)


@pytest.fixture(scope="module")
def model(model_path):
    return SMPLModel.load(model_path)


@pytest.fixture(scope="module")
def surface(model):
    return P.smpl_surface(model)


@pytest.fixture(scope="module")
def skin(model):
    """The mean-shape mesh [T, V, 3] of (local_rot, root_pos), jitted once."""
    return jax.jit(lambda local, root: model.vertices(local, root))


def rest_on_floor(model, T=T, betas=None):
    """Rest-pose local rotations [T, 24, 4] and the root [3] putting the lowest vertex at z = 0."""
    local = np.tile(IDENT, (T, 24, 1))
    root = model.joints(betas)[0]
    low = float(np.min(np.asarray(model.vertices(local[:1], root[None], betas))[0, :, 2]))
    return local, root - np.array([0.0, 0.0, low])


def capsule_index(surface, part, child=None):
    """Index of the capsule of `part` (its bone to `child`; its only one without)."""
    ks = np.nonzero(np.asarray(surface.capsule_part) == J[part])[0]
    if child is None:
        assert len(ks) == 1
        return int(ks[0])
    kids = S.children()[J[part]]
    return int(ks[kids.index(J[child])])


def test_parts_soles_and_capsules(model, surface):
    rest = model.v_template @ S.SMPL_TO_WORLD.T  # [V, 3] our frame
    np.testing.assert_array_equal(surface.part, OWNER)
    # Soles: the foot vertices (ankle + toe weight >= 0.5) within 2 cm of the foot's lowest one;
    # the toe cube's bottom sits 5.5 cm below the ankle cube's, so each sole is the toe cube's
    # bottom face (4 vertices), left foot first.
    want = []
    for toe in ("L_Foot", "R_Foot"):
        idx = np.nonzero(OWNER == J[toe])[0]
        want += sorted(idx[np.isclose(rest[idx, 2], rest[idx, 2].min())])
    np.testing.assert_array_equal(surface.sole, want)
    # 23 bones + 5 leaves (Head, hands, toes).
    assert surface.radius.shape == (28,) and surface.ends.shape == (28, 2, 192)
    # Spine2 -> Spine3 is vertical: the Spine2 cube's upper corners lie 2 cm * sqrt(2) from it.
    assert surface.radius[capsule_index(surface, "Spine2")] == pytest.approx(HALF * np.sqrt(2))
    # A leaf cube's centroid is its joint: a sphere through the cube's corners, 2 cm * sqrt(3).
    for leaf in ("Head", "L_Hand", "R_Hand", "L_Foot", "R_Foot"):
        assert surface.radius[capsule_index(surface, leaf)] == pytest.approx(HALF * np.sqrt(3))
    # Which pairs are checked: distant parts only (>= 3 bones apart).
    tested = np.asarray(surface.tested)
    hand = OWNER == J["L_Hand"]
    assert np.all(tested[hand, capsule_index(surface, "Spine2")] == 1.0)
    assert np.all(tested[hand, capsule_index(surface, "L_Wrist")] == 0.0)  # adjacent
    assert np.all(tested[OWNER == J["Spine2"], capsule_index(surface, "Spine3", "Neck")] == 0.0)


def test_lifted_mesh_floats_sunk_mesh_penetrates(model, surface, skin):
    # Per frame the whole body is moved up by dz; the last two frames are padding (masked out).
    dz = np.array([0.12, -0.05, 0.01, 0.2, -0.3, -0.3])
    local, root = rest_on_floor(model)
    v = skin(local, root + dz[:, None] * np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(P.mesh_lowest_height(v), dz, atol=1e-6)
    mask = np.array([1, 1, 1, 1, 0, 0], bool)
    m = jax.device_get(MESH_METRICS(v, surface, mask))
    # Below the floor: frame 1 only, 50 mm deep; over the 4 valid frames 12.5 mm.
    np.testing.assert_allclose([m["gp"], m["gp_all"], m["gp_rate"]], [50.0, 12.5, 0.25],
                               rtol=1e-4)
    # Above 3 cm: frames 0 and 3, (120 + 200) / 2 mm; frame 2 (1 cm) is on the ground.
    np.testing.assert_allclose([m["float"], m["float_rate"]], [160.0, 0.5], rtol=1e-4)
    # A non-zero floor shifts every height.
    # A floor at 0.1 m: heights 0.02, -0.15, -0.09, 0.1.
    m = jax.device_get(MESH_METRICS(v, surface, mask, floor=0.1))
    np.testing.assert_allclose([m["gp"], m["gp_rate"], m["float"], m["float_rate"]],
                               [120.0, 0.5, 100.0, 0.25], rtol=1e-4)
    capsule_keys = set(jax.eval_shape(P.physical_metrics, jnp.zeros((2, 24, 3))))
    assert set(m) == capsule_keys | {"sp_share"}


def test_foot_sliding_in_contact_skates(model, surface, skin):
    # The body slides s per frame along x on the floor; frame 4 is lifted 10 cm (no contact) and
    # jumps 0.5 m. Contact pairs (0,1), (1,2), (2,3) slide s; (3,4), (4,5) are not in contact.
    s = 0.01
    x = np.array([0.0, s, 2 * s, 3 * s, 3 * s + 0.5, 4 * s + 0.5])
    z = np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.0])
    local, root = rest_on_floor(model)
    v = skin(local, root + np.stack([x, np.zeros_like(x), z], -1))
    m = jax.device_get(SKATE(v, surface))
    np.testing.assert_allclose([m["fs"], m["fs_contact"]], [1000 * s, 3 / 5], rtol=1e-4)
    # Frame 1 padding: the valid pairs are (2,3), (3,4), (4,5), one of them in contact.
    mask = np.array([1, 0, 1, 1, 1, 1], bool)
    m = jax.device_get(SKATE(v, surface, mask))
    np.testing.assert_allclose([m["fs"], m["fs_contact"]], [1000 * s, 1 / 3], rtol=1e-4)
    # Standing still: in contact, no skate.
    still = skin(local, np.tile(root, (T, 1)))
    m = jax.device_get(SKATE(still, surface))
    assert m["fs"] == pytest.approx(0.0, abs=1e-4) and m["fs_contact"] == 1.0


def test_vertex_on_another_parts_axis_hand_value(model, surface, skin):
    # Frames 0, 2-5: rest pose. Frame 1: the 8 left-hand vertices collapsed onto the middle of the
    # Spine2 -> Spine3 axis (5.5 cm long), so each is r = 2 cm * sqrt(2) = 28.28 mm deep in it
    # (the Spine1 and Spine3 capsules end 2.75 cm away: at most 34.6 - 27.5 = 7 mm there). The
    # hand's own capsule, a sphere of 2 cm * sqrt(3) at that point, now holds the upper Spine2 and
    # lower Spine3 corners (0.75 cm above / below it, 2 cm * sqrt(2) to the side):
    # 34.64 - sqrt(28.28^2 + 7.5^2) = 5.38 mm deep at least (the forearm capsule, which now ends
    # at the hand, may add to a few).
    local, root = rest_on_floor(model)
    v = np.array(skin(local, np.tile(root, (T, 1))))
    spine2, spine3 = v[0, OWNER == J["Spine2"]].mean(0), v[0, OWNER == J["Spine3"]].mean(0)
    np.testing.assert_allclose(spine3 - spine2, [0.0, 0.0, 0.055], atol=1e-6)
    hand = OWNER == J["L_Hand"]
    v[1, hand] = spine2 + [0.0, 0.0, 0.0275]
    depth = np.asarray(P.mesh_penetration_depths(v, surface))
    assert np.all(depth[[0, 2, 3, 4, 5]] == 0.0)
    r = HALF * np.sqrt(2)
    np.testing.assert_allclose(depth[1, hand], r, atol=2e-6)
    assert np.all(depth[1, ~hand] < r - 1e-3)
    corner = HALF * np.sqrt(3) - np.hypot(HALF * np.sqrt(2), 0.0075)
    for part, side in (("Spine2", 1.0), ("Spine3", -1.0)):
        idx = np.nonzero(OWNER == J[part])[0]
        near = idx[(v[1, idx, 2] - v[1, idx, 2].mean()) * side > 0.0]  # the 4 facing corners
        assert len(near) == 4 and np.all(depth[1, near] >= corner - 2e-6)
        far = np.setdiff1d(idx, near)
        assert np.all(depth[1, far] < corner)
    sp = jax.device_get(SELF_PEN(v, surface))
    np.testing.assert_allclose([sp["sp"], sp["sp_rate"]], [1000 * r / T, 1 / T], rtol=1e-4)
    share = np.mean(depth[1] > 0)
    assert share >= 16 / 192 and sp["sp_share"] == pytest.approx(share / T, rel=1e-6)
    # Masking out the penetrating frame leaves the rest pose: nothing.
    sp = jax.device_get(SELF_PEN(v, surface, np.arange(T) != 1))
    assert sp["sp"] == 0.0 and sp["sp_rate"] == 0.0 and sp["sp_share"] == 0.0


def _segment_distance_np(p, a, b):
    d = b - a
    t = np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0)
    return np.linalg.norm(p - a - t * d)


def test_hand_pushed_into_the_chest(model, surface, skin):
    # Odd frames: left arm forward (shoulder -90 deg about z), elbow folded 140 deg back: the left
    # hand ends on the torso's midline at shoulder height, inside the Spine3 -> Neck capsule.
    # Even frames: rest pose.
    local = np.tile(IDENT, (T, 24, 1))
    local[1::2, J["L_Shoulder"]] = np.asarray(R.quat_from_axis(2, -np.pi / 2))
    local[1::2, J["L_Elbow"]] = np.asarray(R.quat_from_axis(2, np.deg2rad(-140.0)))
    root = np.tile(model.joints()[0], (T, 1))
    v = np.asarray(skin(local, root))
    depth = np.asarray(P.mesh_penetration_depths(v, surface))
    assert np.all(depth[0::2] == 0.0)
    np.testing.assert_allclose(depth[3], depth[1], atol=1e-7)
    inside = np.nonzero(depth[1] > 0)[0]
    assert len(inside) > 0 and np.all(OWNER[inside] == J["L_Hand"])
    # Against the capsule of the Spine3 -> Neck bone posed by forward kinematics: radius = the
    # Spine3 cube's nearest rest corner to that bone; depth = radius - distance.
    rest_j = model.joints()
    rest_v = model.v_template @ S.SMPL_TO_WORLD.T
    r = min(_segment_distance_np(p, rest_j[J["Spine3"]], rest_j[J["Neck"]])
            for p in rest_v[OWNER == J["Spine3"]])
    pos = np.asarray(forward_kinematics(root, local, model.offsets())[0])[1]
    for i in np.nonzero(OWNER == J["L_Hand"])[0]:
        want = max(0.0, r - _segment_distance_np(v[1, i], pos[J["Spine3"]], pos[J["Neck"]]))
        assert depth[1, i] == pytest.approx(want, abs=2e-6)
    sp = jax.device_get(SELF_PEN(v, surface))
    assert sp["sp"] == pytest.approx(1000 * depth[1].max() / 2, rel=1e-5)
    assert depth[1].max() > 1e-3
    assert sp["sp_rate"] == 0.5 and sp["sp_share"] == pytest.approx(len(inside) / 192 / 2)
    # The capsule proxy sees the same pose penetrate too, and the rest pose not.
    fk_pos, fk_rot = forward_kinematics(root, local)
    caps = np.asarray(jax.jit(P.penetration_depths)(fk_pos, fk_rot)).max(-1)
    assert np.all(caps[0::2] == 0.0) and np.all(caps[1::2] > 0.0)


def test_real_walk_jit_vmap_and_dispatch(model, surface, skin, motions_dir):
    from mjxrestore.motion.formats.deepmimic import load_deepmimic

    walk = load_deepmimic(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    clip = walk.replace(root_pos=np.asarray(walk.root_pos)[: 5 * T: 5],
                        local_rot=np.asarray(walk.local_rot)[: 5 * T: 5])  # 1 s, every 5th frame
    v = skin(clip.local_rot, clip.root_pos)
    m = jax.device_get(MESH_METRICS(v, surface))
    assert m["sp"] == 0.0 and m["sp_share"] == 0.0  # a walk: the arms swing clear of the body
    # Batched over two clips under jit: the second lifted 0.1 m.
    lifted = v + jnp.array([0.0, 0.0, 0.1])
    both = jax.jit(jax.vmap(lambda x: P.mesh_physical_metrics(x, surface)))(
        jnp.stack([v, lifted]))
    both = jax.device_get(both)
    for k in m:
        assert float(both[k][0]) == pytest.approx(float(m[k]), rel=1e-5, abs=1e-5), k
    h = np.asarray(P.mesh_lowest_height(v))
    assert np.all(h + 0.1 > 0.03)  # every lifted frame floats
    assert float(both["float_rate"][1]) == 1.0
    assert float(both["float"][1]) == pytest.approx(1000 * (h.mean() + 0.1), rel=1e-4)
    assert float(both["fs_contact"][1]) == 0.0 and float(both["gp_rate"][1]) == 0.0
    # Surfaces of two body shapes stack and vmap like the vertices.
    betas = np.array([0.0, 0.0, 3.0, 0.0])
    s2 = P.smpl_surface(model, betas)
    v2 = model.vertices(clip.local_rot, clip.root_pos, betas)
    stacked = jax.tree.map(lambda a, b: jnp.stack([a, b]), surface, s2)
    out = jax.jit(jax.vmap(P.mesh_physical_metrics))(jnp.stack([v, v2]), stacked)
    assert float(out["gp_all"][1]) == pytest.approx(
        float(MESH_METRICS(v2, s2)["gp_all"]), rel=1e-5, abs=1e-5)
    # The one entry point: capsules by default, the mesh with vertices and surface.
    pos, rot = forward_kinematics(clip.root_pos, clip.local_rot)
    via = jax.device_get(CAPSULE_METRICS(pos, rot, vertices=v, surface=surface))
    for k in m:
        assert float(via[k]) == pytest.approx(float(m[k]), rel=1e-6, abs=1e-6), k
    assert "sp_share" not in jax.eval_shape(P.physical_metrics, pos, rot)
    assert P.surface_name() == "capsules" and P.surface_name(surface) == "smpl_mesh"
    with pytest.raises(ValueError, match="needs both"):
        P.physical_metrics(pos, rot, vertices=v)
    with pytest.raises(ValueError, match=r"vertices must be \[\.\.\., 192, 3\]"):
        P.mesh_physical_metrics(v[:, :100], surface)


def test_restore_summary_reports_the_surface(model, model_path, tmp_path):
    from mjxrestore.pipeline import physical_summary

    betas = np.array([2.0, -1.0, 0.0, 1.5])
    local, root = rest_on_floor(model)
    root = root + np.array([0.0, 0.0, 0.1])  # mean shape floats 10 cm; this shape differs
    clip = Clip(30.0, np.tile(root, (T, 1)), local, betas=betas)
    caps = physical_summary(clip)
    pos, rot = forward_kinematics(clip.root_pos, clip.local_rot)
    direct = jax.device_get(CAPSULE_METRICS(pos, rot))
    assert caps["surface"] == "capsules" and set(caps) == set(direct) | {"surface"}
    for k, v in direct.items():
        assert caps[k] == pytest.approx(float(v), rel=1e-5, abs=1e-5), k
    mesh = physical_summary(clip, model_path)  # a model file path, as a user passes it
    v = model.vertices(clip.local_rot, clip.root_pos, betas)  # the clip's own betas
    direct = jax.device_get(MESH_METRICS(v, P.smpl_surface(model, betas)))
    assert mesh["surface"] == "smpl_mesh"
    for k, val in direct.items():
        assert mesh[k] == pytest.approx(float(val), rel=1e-5, abs=1e-5), k
    h = float(np.min(np.asarray(v)[..., 2]))
    assert mesh["float"] == pytest.approx(1000 * h, rel=1e-4) and abs(h - 0.1) > 1e-3
    with pytest.raises(SMPLModelError, match="nope.npz"):
        physical_summary(clip, str(tmp_path / "nope.npz"))


def test_benchmark_evaluate_on_the_mesh(model, surface, skin, motions_dir, tmp_path):
    from mjxrestore.bench import harness

    local, root = rest_on_floor(model)
    x = 0.02 * np.arange(T)  # slides 2 cm per frame on the floor
    clean = Clip(30.0, root + np.stack([x, 0 * x, 0 * x], -1), local)
    pred = clean.replace(root_pos=np.asarray(clean.root_pos) + [0.0, 0.0, 0.05])  # floats 5 cm
    video = dict(masks=np.zeros((T, 8, 8), bool), keypoints=np.zeros((T, 17, 3)),
                 cam_K=np.array([[10.0, 0, 4], [0, 10.0, 4], [0, 0, 1]]),
                 cam_R=np.tile(np.eye(3), (T, 1, 1)), cam_t=np.tile([0.0, 0.0, 5.0], (T, 1)))
    got = harness.evaluate(pred, clean, video, bucket=8, smpl_model=model)  # padded 6 -> 8
    want = jax.device_get(MESH_METRICS(skin(pred.local_rot, pred.root_pos), surface))
    for k, v in want.items():
        assert got[k] == pytest.approx(float(v), rel=1e-4, abs=1e-4), k
    assert got["float"] == pytest.approx(50.0, rel=1e-4) and got["float_rate"] == 1.0
    clean_row = harness.evaluate(clean, clean, video, bucket=8, smpl_model=model)
    assert clean_row["fs"] == pytest.approx(20.0, rel=1e-4)
    assert clean_row["gp_all"] == pytest.approx(0.0, abs=1e-3)
    # A bad model file fails before any benchmark work.
    walk = str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    with pytest.raises(SMPLModelError, match="nope.npz"):
        harness.run_benchmark([walk], out=str(tmp_path / "b"),
                              smpl_model=str(tmp_path / "nope.npz"))
    assert not (tmp_path / "b").exists()
