"""A user's SMPL / SMPL-H body model file: exact joints and offsets for any betas, and the skinned
mesh of a clip (linear blend skinning in JAX), in the project's world frame.

SMPL model files cannot be shipped with the project (licence); users pass their own. Accepted:
.npz or .pkl with `v_template [V,3]`, `shapedirs [V,3,B]`, `J_regressor [J,V]` (dense or scipy
sparse), `kintree_table [2,J]`, `weights [V,J]`, `f [F,3]`, optional `posedirs [V,3,9(J-1)]`, with
J = 24 (SMPL) or 52 (SMPL-H). A SMPL-H model's finger joints are folded into the two SMPL hand
joints: L_Hand/R_Hand sit at the middle finger's base joint and carry all finger weights, so a
rigid (flat) hand turns with them, as SMPL's does.

Everything here is in our frame (z up, x forward, y left): model coordinates p map to C p with
C = SMPL_TO_WORLD; the skinned body's joints coincide with `kinematics.forward_kinematics` under
`offsets(betas)`.
"""

from __future__ import annotations

import os
import pickle

import jax.numpy as jnp
import numpy as np

from mjxrestore.humanoid.skeleton import PARENTS, SMPL_TO_WORLD, Skeleton
from mjxrestore.motion import rotations as R
from mjxrestore.motion.kinematics import forward_kinematics

_REQUIRED = ("v_template", "shapedirs", "J_regressor", "kintree_table", "weights", "f")
# SMPL-H joint of each hand's middle-finger base (MANO order index, middle, pinky, ring, thumb; three
# joints each, left hand from 22, right from 37).
_SMPLH_HAND_BASE = {22: 25, 23: 40}
_SMPLH_FINGERS = {22: range(22, 37), 23: range(37, 52)}


class SMPLModelError(ValueError):
    """An unreadable or malformed SMPL model file; the message names the file and key."""


def _load_dict(path):
    ext = os.path.splitext(path)[1].lower()
    if not os.path.exists(path):
        raise SMPLModelError(f"{path}: no such file")
    if ext == ".npz":
        try:
            with np.load(path, allow_pickle=True) as z:
                return {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001 - re-raised with the file named
            raise SMPLModelError(f"{path}: cannot read as npz: {e}") from None
    if ext in (".pkl", ".pickle"):
        try:
            with open(path, "rb") as f:
                return pickle.load(f, encoding="latin1")
        except ModuleNotFoundError as e:
            if "chumpy" in str(e):
                raise SMPLModelError(
                    f"{path}: this is an official SMPL .pkl that stores chumpy arrays, and chumpy "
                    f"is not installed. Convert it once to npz where chumpy is available: load it "
                    f"with pickle (encoding='latin1') and np.savez(out, **{{k: np.array(v) for k, v "
                    f"in d.items() if k != 'bs_style'}}) (J_regressor: .toarray()), or use the npz "
                    f"model files of the SMPL-X/SMPL-H releases") from None
            raise SMPLModelError(f"{path}: cannot unpickle: {e}") from None
        except Exception as e:  # noqa: BLE001
            raise SMPLModelError(f"{path}: cannot unpickle: {type(e).__name__}: {e}") from None
    raise SMPLModelError(f"{path}: unsupported extension '{ext}' (expected .npz or .pkl)")


def _dense(a):
    if hasattr(a, "toarray"):  # scipy sparse (SMPL's J_regressor)
        a = a.toarray()
    return np.asarray(a, dtype=np.float64)


class SMPLModel:
    """A SMPL body model with 24 joints (SMPL order). Construct with `SMPLModel.load(path)`.

    Attributes (model coordinates, metres): v_template [V,3], shapedirs [V,3,B], posedirs
    [V,3,207] or None, J_regressor [24,V], weights [V,24], faces [F,3].
    """

    def __init__(self, v_template, shapedirs, J_regressor, weights, faces, posedirs=None,
                 kintree_table=None, source="<smpl model>"):
        self.source = source
        v = np.asarray(v_template, np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            self._fail("v_template", f"expected [V, 3], got {list(v.shape)}")
        V = v.shape[0]
        sd = np.asarray(shapedirs, np.float64)
        if sd.ndim != 3 or sd.shape[:2] != (V, 3):
            self._fail("shapedirs", f"expected [{V}, 3, B], got {list(sd.shape)}")
        Jr = _dense(J_regressor)
        w = np.asarray(weights, np.float64)
        J = Jr.shape[0]
        if Jr.shape != (J, V) or J not in (24, 52):
            self._fail("J_regressor", f"expected [24, {V}] (SMPL) or [52, {V}] (SMPL-H), got "
                       f"{list(Jr.shape)}")
        if w.shape != (V, J):
            self._fail("weights", f"expected [{V}, {J}], got {list(w.shape)}")
        if kintree_table is not None:
            kt = np.asarray(kintree_table).astype(np.int64)
            if kt.shape != (2, J):
                self._fail("kintree_table", f"expected [2, {J}], got {list(kt.shape)}")
            parents = np.where(kt[0] >= J, -1, kt[0])  # the root's parent is stored as 2^32 - 1
            parents = parents[np.argsort(kt[1])]
            if tuple(int(p) for p in parents[:22]) != PARENTS[:22] or (
                    J == 24 and tuple(int(p) for p in parents) != PARENTS):
                self._fail("kintree_table", f"parents {parents.tolist()} are not SMPL's "
                           f"{list(PARENTS)}")
        f = np.asarray(faces).astype(np.int64)
        if f.ndim != 2 or f.shape[1] != 3 or f.min(initial=0) < 0 or f.max(initial=0) >= V:
            self._fail("f", f"expected [F, 3] vertex indices below {V}, got shape "
                       f"{list(f.shape)}")
        pd = None if posedirs is None else np.asarray(posedirs, np.float64)
        if pd is not None and (pd.ndim != 3 or pd.shape[:2] != (V, 3)
                               or pd.shape[2] != 9 * (J - 1)):
            self._fail("posedirs", f"expected [{V}, 3, {9 * (J - 1)}], got {list(pd.shape)}")
        for name, arr in (("v_template", v), ("shapedirs", sd), ("J_regressor", Jr),
                          ("weights", w)):
            if not np.all(np.isfinite(arr)):
                self._fail(name, "contains NaN/inf")
        self.num_source_joints = J
        if J == 52:  # SMPL-H: fold each hand's finger chain into the SMPL hand joint
            Jr24, w24 = Jr[:24].copy(), w[:, :24].copy()
            for j in (22, 23):
                Jr24[j] = Jr[_SMPLH_HAND_BASE[j]]
                w24[:, j] = w[:, list(_SMPLH_FINGERS[j])].sum(axis=1)
            Jr, w = Jr24, w24
            pd = None if pd is None else pd[..., : 9 * 21]  # finger features vanish (flat hand)
        self.v_template, self.shapedirs, self.posedirs = v, sd, pd
        self.J_regressor, self.weights, self.faces = Jr, w, f

    def _fail(self, key, msg):
        raise SMPLModelError(f"{self.source}: key '{key}': {msg}")

    @classmethod
    def load(cls, path) -> "SMPLModel":
        """Read a SMPL / SMPL-H model file (.npz or .pkl; see the module docstring)."""
        path = os.fspath(path)
        d = _load_dict(path)
        if not isinstance(d, dict):
            raise SMPLModelError(f"{path}: expected a dict of arrays, got {type(d).__name__}")
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise SMPLModelError(f"{path}: key '{missing[0]}': missing (a SMPL model needs "
                                 f"{', '.join(_REQUIRED)}; file has {sorted(d)})")
        return cls(d["v_template"], d["shapedirs"], d["J_regressor"], d["weights"], d["f"],
                   posedirs=d.get("posedirs"), kintree_table=d["kintree_table"], source=path)

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    def _betas(self, betas) -> np.ndarray:
        b = np.zeros(self.num_betas)
        if betas is None:
            return b
        betas = np.asarray(betas, np.float64).reshape(-1)
        if betas.shape[0] > self.num_betas:
            if np.any(betas[self.num_betas:] != 0.0):
                raise SMPLModelError(f"{self.source}: key 'shapedirs': the model has "
                                     f"{self.num_betas} shape components, got {betas.shape[0]} "
                                     f"betas")
            betas = betas[: self.num_betas]
        b[: betas.shape[0]] = betas
        return b

    def shaped_vertices_model(self, betas=None) -> np.ndarray:
        """Rest-pose vertices [V, 3] at `betas`, model coordinates."""
        return self.v_template + self.shapedirs @ self._betas(betas)

    def joints_model(self, betas=None) -> np.ndarray:
        """Rest-pose joints [24, 3] at `betas`, SMPL model coordinates."""
        return self.J_regressor @ self.shaped_vertices_model(betas)

    def joints(self, betas=None) -> np.ndarray:
        """Rest-pose joints [24, 3] at `betas` in our frame (relative to the model origin)."""
        return self.joints_model(betas) @ SMPL_TO_WORLD.T

    def offsets(self, betas=None) -> np.ndarray:
        """Rest offsets [24, 3] from each joint's parent, our frame (offsets[0] = 0, as in
        skeleton.REST_OFFSETS: the root position comes from the clip)."""
        J = self.joints(betas)
        off = np.zeros_like(J)
        for j, p in enumerate(PARENTS):
            if p >= 0:
                off[j] = J[j] - J[p]
        return off

    def skeleton(self, betas=None) -> Skeleton:
        return Skeleton(offsets=self.offsets(betas))

    def vertices(self, local_rot, root_pos, betas=None, pose_blend=True):
        """Skinned mesh [T, V, 3] (our world frame) of a motion.

        Args:
          local_rot: [T, 24, 4] our local rotations (a clip's), root_pos: [T, 3] pelvis position.
          betas: shape coefficients (None = mean shape).
          pose_blend: add SMPL's pose-dependent corrective offsets when the model has posedirs.
        Returns:
          vertices [T, V, 3]: sum_j w_vj (G_j (v - J_j) + P_j) with (P, G) the forward kinematics
          of the clip under `offsets(betas)`, so the mesh follows the clip's skeleton exactly.
        """
        local_rot = jnp.asarray(local_rot, jnp.float32)
        root_pos = jnp.asarray(root_pos, jnp.float32)
        C = jnp.asarray(SMPL_TO_WORLD, jnp.float32)
        v = jnp.asarray(self.shaped_vertices_model(betas), jnp.float32)
        if pose_blend and self.posedirs is not None:
            n = self.posedirs.shape[2] // 9
            mats = R.quat_to_matrix(local_rot[:, 1:1 + n])  # ours
            mats = jnp.einsum("ji,tnjk,kl->tnil", C, mats, C)  # C^T M C: model frame
            feat = (mats - jnp.eye(3)).reshape(mats.shape[0], -1)
            v = v + jnp.einsum("vcp,tp->tvc", jnp.asarray(self.posedirs, jnp.float32), feat)
        else:
            v = jnp.broadcast_to(v, (local_rot.shape[0],) + v.shape)
        v = v @ C.T
        Jr = jnp.asarray(self.joints(betas), jnp.float32)
        pos, rot = forward_kinematics(root_pos, local_rot, self.offsets(betas))
        G = R.quat_to_matrix(rot)  # [T, 24, 3, 3]
        trans = pos - jnp.einsum("tjab,jb->tja", G, Jr)  # x -> G x + trans for each joint
        w = jnp.asarray(self.weights, jnp.float32)
        A = jnp.einsum("vj,tjab->tvab", w, G)
        b = jnp.einsum("vj,tja->tva", w, trans)
        return jnp.einsum("tvab,tvb->tva", A, v) + b


def load_smpl_model(path) -> SMPLModel:
    return SMPLModel.load(path)

