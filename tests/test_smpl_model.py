"""SMPL model files: loading, joints/offsets in our frame, and linear blend skinning, on a small
synthetic model whose joints are the centroids of one-hot-weighted vertex cubes."""

import pickle
import sys
import types

import numpy as np
import pytest

from mjxrestore.humanoid import skeleton as S
from mjxrestore.humanoid.smpl_model import SMPLModel, SMPLModelError
from mjxrestore.motion import rotations as R
from mjxrestore.motion.formats import smpl as F
from mjxrestore.motion.kinematics import forward_kinematics

C = S.SMPL_TO_WORLD
CUBE = 0.02 * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _model_arrays(J=24, B=4, posedirs=False, seed=0):
    """Joints at the mean-shape rest pose (model coordinates, pelvis at MEAN_PELVIS); 8 vertices
    around each joint weighted fully to it; shape directions move each cube rigidly."""
    rng = np.random.default_rng(seed)
    if J == 24:
        parents = np.array(S.PARENTS)
        joints = S.Skeleton().rest_positions() @ C + F.MEAN_PELVIS  # ours -> model: x C
    else:  # SMPL-H: 30 finger joints in two chains of 15 hanging off the wrists
        parents = np.array(list(S.PARENTS[:22]) + [20 + (k >= 15) if k % 3 == 0 else 21 + k
                                                   for k in range(30)])
        base = S.Skeleton().rest_positions()[:22] @ C + F.MEAN_PELVIS
        fingers = [base[20 + (k >= 15)] + [0.03 * (1 + k % 3) * (1 if k < 15 else -1),
                                           0.0, 0.01 * (k % 15 // 3)] for k in range(30)]
        joints = np.concatenate([base, np.array(fingers)])
    v = (joints[:, None, :] + CUBE[None]).reshape(-1, 3)
    V = v.shape[0]
    weights = np.zeros((V, J))
    weights[np.arange(V), np.repeat(np.arange(J), 8)] = 1.0
    Jr = np.zeros((J, V))
    Jr[np.repeat(np.arange(J), 8), np.arange(V)] = 1.0 / 8
    shape_per_joint = rng.normal(scale=0.01, size=(J, 3, B))
    shapedirs = np.repeat(shape_per_joint, 8, axis=0)
    faces = np.array([[8 * j, 8 * j + 1, 8 * j + 2] for j in range(J)])
    kintree = np.stack([np.where(parents < 0, 2**32 - 1, parents), np.arange(J)])
    d = dict(v_template=v, shapedirs=shapedirs, J_regressor=Jr, weights=weights, f=faces,
             kintree_table=kintree.astype(np.uint32))
    if posedirs:
        d["posedirs"] = rng.normal(scale=0.01, size=(V, 3, 9 * (J - 1)))
    return d, joints


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    d, joints = _model_arrays()
    path = tmp_path_factory.mktemp("smpl") / "SMPL_TEST.npz"
    np.savez(path, **d)
    return str(path), d, joints


def test_joints_offsets_skeleton(model_file):
    path, d, joints = model_file
    m = SMPLModel.load(path)
    np.testing.assert_allclose(m.joints_model(), joints, atol=1e-12)
    np.testing.assert_allclose(m.joints(), joints @ C.T, atol=1e-12)
    # Mean shape: offsets are the skeleton's REST_OFFSETS (the model was built from them).
    np.testing.assert_allclose(m.offsets(), S.REST_OFFSETS, atol=1e-12)
    betas = np.array([1.0, -2.0, 0.5, 0.0])
    moved = joints + np.einsum("jcb,b->jc", d["shapedirs"][::8], betas)
    np.testing.assert_allclose(m.joints_model(betas), moved, atol=1e-12)
    sk = m.skeleton(betas)
    assert isinstance(sk, S.Skeleton)
    np.testing.assert_allclose(sk.rest_positions(), (moved - moved[0]) @ C.T, atol=1e-12)
    # The pelvis J0 used by the importers.
    np.testing.assert_allclose(F.pelvis_of(betas, m), moved[0], atol=1e-12)


def test_identity_pose_gives_template(model_file):
    path, d, _ = model_file
    m = SMPLModel.load(path)
    betas = np.array([0.3, 0.0, -1.0, 2.0])
    T = 2
    local = np.tile([1.0, 0, 0, 0], (T, 24, 1))
    root = np.tile(m.joints(betas)[0], (T, 1))  # pelvis where the model puts it
    v = np.asarray(m.vertices(local, root, betas))
    want = (d["v_template"] + d["shapedirs"] @ betas) @ C.T
    np.testing.assert_allclose(v, np.broadcast_to(want, v.shape), atol=1e-5)


def test_rotating_one_joint_moves_only_its_subtree(model_file):
    path, _, _ = model_file
    m = SMPLModel.load(path)
    local = np.tile([1.0, 0, 0, 0], (1, 24, 1))
    elbow = S.JOINT_INDEX["L_Elbow"]
    local[0, elbow] = np.asarray(R.quat_from_axis(2, np.pi / 2))  # bend the forearm 90 deg forward
    root = m.joints()[0][None]
    rest = np.asarray(m.vertices(np.tile([1.0, 0, 0, 0], (1, 24, 1)), root))[0]
    v = np.asarray(m.vertices(local, root))[0]
    owner = np.repeat(np.arange(24), 8)
    sub = np.isin(owner, [elbow, S.JOINT_INDEX["L_Wrist"], S.JOINT_INDEX["L_Hand"]])
    np.testing.assert_allclose(v[~sub], rest[~sub], atol=1e-6)
    # The wrist (0.25 m along +y from the elbow) swings to 0.25 m along -x: Rz(90) y -> -x.
    e = m.joints()[elbow]
    wrist = v[owner == S.JOINT_INDEX["L_Wrist"]].mean(axis=0)
    off = S.REST_OFFSETS[S.JOINT_INDEX["L_Wrist"]]
    np.testing.assert_allclose(wrist - e, [-off[1], off[0], off[2]], atol=1e-5)


def test_skinned_joints_equal_forward_kinematics(model_file):
    path, _, _ = model_file
    m = SMPLModel.load(path)
    rng = np.random.default_rng(5)
    T = 3
    betas = rng.normal(size=4)
    local = np.asarray(R.axis_angle_to_quat(rng.normal(scale=0.7, size=(T, 24, 3))))
    root = rng.normal(size=(T, 3))
    v = np.asarray(m.vertices(local, root, betas))
    regressed = np.einsum("jv,tvc->tjc", m.J_regressor, v)
    fk = np.asarray(forward_kinematics(root, local, m.offsets(betas))[0])
    np.testing.assert_allclose(regressed, fk, atol=1e-5)


def test_pose_blend_shapes(tmp_path):
    d, _ = _model_arrays(posedirs=True)
    path = tmp_path / "p.npz"
    np.savez(path, **d)
    m = SMPLModel.load(str(path))
    root = m.joints()[0][None]
    local = np.tile([1.0, 0, 0, 0], (1, 24, 1))
    knee = S.JOINT_INDEX["L_Knee"]
    local[0, knee] = np.asarray(R.quat_from_axis(1, 0.8))  # ours y = SMPL x
    on = np.asarray(m.vertices(local, root))[0]
    off = np.asarray(m.vertices(local, root, pose_blend=False))[0]
    # SMPL feature (R_model - I) of joint k at slots 9 (k-1) .. 9k; Rx(0.8) in model coordinates.
    Rm = np.asarray(R.quat_to_matrix(R.quat_from_axis(0, 0.8)))
    feat = np.zeros(207)
    feat[9 * (knee - 1): 9 * knee] = (Rm - np.eye(3)).ravel()
    pelvis_verts = slice(0, 8)  # weighted to the (unrotated) pelvis: offset shows directly
    want = np.einsum("vcp,p->vc", d["posedirs"][pelvis_verts], feat) @ C.T
    np.testing.assert_allclose(on[pelvis_verts] - off[pelvis_verts], want, atol=1e-5)
    ident = np.tile([1.0, 0, 0, 0], (1, 24, 1))
    np.testing.assert_allclose(np.asarray(m.vertices(ident, root)),
                               np.asarray(m.vertices(ident, root, pose_blend=False)), atol=1e-7)


def test_smplh_hands_fold_into_smpl_hand_joints(tmp_path):
    d, joints = _model_arrays(J=52)
    path = tmp_path / "h.pkl"
    with open(path, "wb") as f:
        pickle.dump(d, f)
    m = SMPLModel.load(str(path))
    assert m.J_regressor.shape[0] == 24 and m.num_source_joints == 52
    np.testing.assert_allclose(m.joints_model()[22], joints[25], atol=1e-12)
    np.testing.assert_allclose(m.joints_model()[23], joints[40], atol=1e-12)
    np.testing.assert_allclose(m.weights.sum(axis=1), 1.0)
    # Rotating L_Hand turns all left finger vertices rigidly about the L_Hand joint.
    local = np.tile([1.0, 0, 0, 0], (1, 24, 1))
    local[0, 22] = np.asarray(R.quat_from_axis(0, 0.5))
    root = m.joints()[0][None]
    v = np.asarray(m.vertices(local, root))[0]
    rest = np.asarray(m.vertices(np.tile([1.0, 0, 0, 0], (1, 24, 1)), root))[0]
    fingers = np.repeat(np.arange(52), 8)
    left = (fingers >= 22) & (fingers < 37)
    h = m.joints()[22]
    np.testing.assert_allclose(v[left] - h,
                               np.asarray(R.quat_rotate(local[0, 22], rest[left] - h)), atol=1e-5)
    np.testing.assert_allclose(v[~left], rest[~left], atol=1e-6)


def test_amass_uses_model_pelvis(tmp_path, model_file):
    path, _, _ = model_file
    m = SMPLModel.load(path)
    betas = np.array([1.0, 1.0, 0.0, 0.0])
    poses = np.zeros((2, 72))
    poses[:, 0] = np.pi / 2
    f = tmp_path / "a.npz"
    np.savez(f, poses=poses, trans=np.zeros((2, 3)), betas=betas, mocap_framerate=np.array(30.0))
    clip = F.load_amass(str(f), model=m)
    np.testing.assert_allclose(clip.root_pos[0], m.joints_model(betas)[0], atol=1e-6)


def test_bad_model_files(tmp_path):
    d, _ = _model_arrays()
    bad = dict(d)
    del bad["weights"]
    p = tmp_path / "missing.npz"
    np.savez(p, **bad)
    with pytest.raises(SMPLModelError, match=r"missing\.npz.*'weights'.*missing"):
        SMPLModel.load(str(p))
    bad = dict(d, shapedirs=d["shapedirs"][:-1])
    p = tmp_path / "shape.npz"
    np.savez(p, **bad)
    with pytest.raises(SMPLModelError, match=r"'shapedirs'.*expected \[192, 3, B\]"):
        SMPLModel.load(str(p))
    kt = d["kintree_table"].copy()
    kt[0, 4] = 2  # L_Knee hanging off R_Hip
    p = tmp_path / "tree.npz"
    np.savez(p, **dict(d, kintree_table=kt))
    with pytest.raises(SMPLModelError, match="kintree_table"):
        SMPLModel.load(str(p))


def test_chumpy_pickle_gives_conversion_advice(tmp_path):
    # An official SMPL pkl references chumpy classes; write one with a stand-in module.
    mod, sub = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")

    class Ch:  # noqa: D401 - stand-in for chumpy.ch.Ch
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    sub.Ch = Ch
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = mod, sub
    try:
        p = tmp_path / "SMPL_NEUTRAL.pkl"
        with open(p, "wb") as f:
            pickle.dump({"v_template": Ch()}, f, protocol=2)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    with pytest.raises(SMPLModelError, match=r"SMPL_NEUTRAL\.pkl.*chumpy.*np\.savez"):
        SMPLModel.load(str(p))
