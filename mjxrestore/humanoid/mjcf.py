"""The simulated SMPL humanoid: its config, its MJCF generated from the skeleton, its index maps.

Body k of the model is SMPL joint `MJCF_ORDER[k]` (depth-first nesting by `PARENTS`), placed at its
rest offset from the parent with identity orientation, so every joint frame is world-aligned in the
rest pose exactly as in `motion.kinematics`. The pelvis has a free joint "root"; every other body
has three hinges f"{name}_x", f"{name}_y", f"{name}_z" about its local x, y, z axes in that order,
which MuJoCo composes as R = Rx Ry Rz (`rotations.hinge_xyz_to_quat`). That gives nq 76, nv 75,
and one position actuator per hinge (nu 69, actuator order == hinge order == qpos order):
tau = kp (ctrl - q) - kd qdot with kp, kd from the joint's gain group.

Angles in the config are degrees (readable YAML); the MJCF is written in radians.
"""

from __future__ import annotations

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping

import mujoco
import numpy as np

from mjxrestore.humanoid import contacts
from mjxrestore.humanoid.mjx_import import mjx as _mjx
from mjxrestore.humanoid.skeleton import (FEET, GAIN_GROUPS, JOINT_GROUP, JOINT_INDEX, JOINT_NAMES,
                                          MASSES, MJCF_ORDER, PARENTS, RADII, SOLE_BELOW_ANKLE,
                                          Skeleton, children)

AXES = ("x", "y", "z")
# The 69 hinge (and actuator) names in qpos order: body by body in MuJoCo order, then x, y, z.
HINGE_NAMES: tuple[str, ...] = tuple(f"{JOINT_NAMES[j]}_{a}" for j in MJCF_ORDER[1:] for a in AXES)
ROOT_JOINT = "root"
FLOOR_GEOM = "floor"

SOLVERS = {"newton": "Newton", "cg": "CG"}
JACOBIANS = ("auto", "dense", "sparse")
INTEGRATORS = {"euler": "Euler", "implicitfast": "implicitfast", "rk4": "RK4"}
CONES = ("pyramidal", "elliptic")

# Hinge limits in degrees, (lo, hi) for the x, y, z hinge of the left and midline joints; the right
# side is their mirror image. Signs follow the geometry (x forward, y left, z up, limb along its
# bone): +y flexes the knee (the foot moves backwards) and extends the hip (the knee moves
# backwards), +y at the ankle points the toes down, +x raises the left arm / abducts the left leg,
# -z swings the left arm forwards and -z flexes the left elbow (the forearm comes forwards from the
# T-pose).
# Generous on purpose: video capture of acrobatics must fit.
_LEFT_AND_MIDLINE_LIMITS: dict[str, tuple[tuple[float, float], ...]] = {
    "L_Hip": ((-50.0, 110.0), (-150.0, 60.0), (-75.0, 75.0)),
    "L_Knee": ((-20.0, 20.0), (-5.0, 160.0), (-45.0, 45.0)),
    "L_Ankle": ((-45.0, 45.0), (-50.0, 75.0), (-45.0, 45.0)),
    "L_Foot": ((-20.0, 20.0), (-70.0, 50.0), (-20.0, 20.0)),
    "Spine1": ((-45.0, 45.0), (-45.0, 70.0), (-45.0, 45.0)),
    "Spine2": ((-45.0, 45.0), (-45.0, 70.0), (-45.0, 45.0)),
    "Spine3": ((-45.0, 45.0), (-45.0, 70.0), (-45.0, 45.0)),
    "Neck": ((-50.0, 50.0), (-60.0, 75.0), (-75.0, 75.0)),
    "Head": ((-45.0, 45.0), (-50.0, 60.0), (-60.0, 60.0)),
    "L_Collar": ((-30.0, 45.0), (-30.0, 30.0), (-40.0, 40.0)),
    "L_Shoulder": ((-120.0, 170.0), (-90.0, 90.0), (-150.0, 70.0)),
    "L_Elbow": ((-30.0, 30.0), (-90.0, 90.0), (-160.0, 10.0)),
    "L_Wrist": ((-80.0, 80.0), (-60.0, 60.0), (-50.0, 50.0)),
    "L_Hand": ((-70.0, 40.0), (-20.0, 20.0), (-30.0, 30.0)),
}


def _default_joint_limits() -> dict[str, list[float]]:
    out = {}
    for name in JOINT_NAMES[1:]:
        if name.startswith("R_"):
            # Mirroring y -> -y keeps rotations about y and negates those about x and z.
            lx, ly, lz = _LEFT_AND_MIDLINE_LIMITS["L_" + name[2:]]
            lims = ((-lx[1], -lx[0]), ly, (-lz[1], -lz[0]))
        else:
            lims = _LEFT_AND_MIDLINE_LIMITS[name]
        for axis, (lo, hi) in zip(AXES, lims):
            out[f"{name}_{axis}"] = [float(lo), float(hi)]
    return out


def _default_kp() -> dict[str, float]:
    return {"legs": 800.0, "toes": 500.0, "torso": 1000.0, "neck_arms": 500.0, "hands": 300.0}


def _default_kd() -> dict[str, float]:
    return {"legs": 80.0, "toes": 50.0, "torso": 100.0, "neck_arms": 50.0, "hands": 30.0}


# The simulation's accuracy settings (step, solver, contact softness), as opposed to the body a
# controller learned to move (contact mode, gains, limits, friction): adaptation takes these from
# the config, so that a controller trained on a coarser simulation restores on the current one.
SOLVER_FIELDS = ("timestep", "integrator", "solver", "iterations", "ls_iterations", "jacobian",
                 "solref", "solimp", "cone", "impratio", "refsafe")


@dataclasses.dataclass
class HumanoidConfig:
    """Everything that shapes the simulated humanoid and its physics options.

    A plain dataclass of Python scalars and dicts so that it doubles as an OmegaConf schema.
    `kp`/`kd` are per gain group (skeleton.GAIN_GROUPS), N m/rad and N m s/rad. `joint_limits` maps
    hinge names ("L_Knee_y") to [lo, hi] degrees; a hinge left out is unlimited (and so is its
    actuator's control). `torque_limits` optionally caps each group's actuator torque (N m).
    The integrator is "implicitfast" because it treats the actuators' kd damping implicitly: with
    "euler" only joint damping is implicit, and kd / inertia of light bodies (hands, toes) times a
    1/120 s step is far beyond explicit stability, so the default gains blow up.
    The step is 1/240 s so that contacts can be stiff: MuJoCo keeps a contact's time constant at
    least two steps, and at 1/120 s (0.02 s, its default) a walking controller's feet sank ~10 mm
    and slid 15-17 mm a control step; at 1/240 s with a 0.01 s time constant they sink ~3 mm
    (experiments/probe_contacts.py, BENCHMARKS.md "Physics of the restored motion").
    `SOLVER_FIELDS` are the simulation's accuracy settings, as opposed to the body.
    """

    contact_mode: str = "feet"
    timestep: float = 1.0 / 240.0
    integrator: str = "implicitfast"
    solver: str = "newton"
    iterations: int = 4
    ls_iterations: int = 8
    jacobian: str = "auto"
    kp: dict[str, float] = dataclasses.field(default_factory=_default_kp)
    kd: dict[str, float] = dataclasses.field(default_factory=_default_kd)
    armature: float = 0.02
    damping: float = 0.1
    friction: float = 1.0
    floor_friction: float = 1.0
    # Contact softness of every geom (MuJoCo's solref [timeconst s, dampratio] and solimp [dmin,
    # dmax, width m]) and the friction cone. The time constant is 2.4 steps (MuJoCo's default is
    # 0.02 s); the rest are MuJoCo's defaults. impratio > 1 makes friction harder than the
    # normal force's softness (less slip of a loaded foot).
    solref: list[float] = dataclasses.field(default_factory=lambda: [0.01, 1.0])
    solimp: list[float] = dataclasses.field(default_factory=lambda: [0.9, 0.95, 0.001])
    cone: str = "pyramidal"
    impratio: float = 1.0
    # MuJoCo's integrator safety: a contact's time constant is raised to >= 2 steps. False lets
    # a coarser step keep stiff contacts (MuJoCo's `refsafe` flag disabled), at the risk of a
    # stiffness the step cannot integrate.
    refsafe: bool = True
    joint_limits: dict[str, list[float]] = dataclasses.field(default_factory=_default_joint_limits)
    torque_limits: dict[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    def validate(self) -> "HumanoidConfig":
        """Raise ValueError naming the field for any value the model cannot be built from."""
        contacts.check_mode(self.contact_mode)
        _choice("integrator", self.integrator, INTEGRATORS)
        _choice("solver", self.solver, SOLVERS)
        _choice("jacobian", self.jacobian, JACOBIANS)
        _positive("timestep", self.timestep)
        for name in ("iterations", "ls_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"HumanoidConfig.{name}: expected an integer >= 1, got {value!r}")
        for name in ("armature", "damping"):
            _nonnegative(name, getattr(self, name))
        _positive("friction", self.friction)
        _positive("floor_friction", self.floor_friction)
        _choice("cone", self.cone, CONES)
        _positive("impratio", self.impratio)
        if not isinstance(self.refsafe, bool):
            raise ValueError(f"HumanoidConfig.refsafe: expected true or false, got {self.refsafe!r}")
        ref, imp = list(self.solref), list(self.solimp)
        if len(ref) != 2 or not all(_is_finite_number(v) for v in ref) or ref[0] == 0:
            raise ValueError(f"HumanoidConfig.solref: expected [timeconst, dampratio] (or "
                             f"[-stiffness, -damping]), got {ref!r}")
        if (len(imp) != 3 or not all(_is_finite_number(v) for v in imp)
                or not 0 < imp[0] <= imp[1] < 1 or imp[2] <= 0):
            raise ValueError(f"HumanoidConfig.solimp: expected [dmin, dmax, width] with 0 < dmin "
                             f"<= dmax < 1 and width > 0, got {imp!r}")
        for name in ("kp", "kd", "torque_limits", "joint_limits"):
            if not isinstance(getattr(self, name), Mapping):
                raise ValueError(f"HumanoidConfig.{name}: expected a mapping, "
                                 f"got {getattr(self, name)!r}")
        for name in ("kp", "kd"):
            gains = dict(getattr(self, name))
            if set(gains) != set(GAIN_GROUPS):
                raise ValueError(f"HumanoidConfig.{name}: expected exactly the gain groups "
                                 f"{sorted(GAIN_GROUPS)}, got {sorted(gains)}")
            for group, value in gains.items():
                _nonnegative(f"{name}.{group}", value)
        for group, value in dict(self.torque_limits).items():
            if group not in GAIN_GROUPS:
                raise ValueError(f"HumanoidConfig.torque_limits: unknown gain group {group!r}; "
                                 f"expected some of {sorted(GAIN_GROUPS)}")
            _positive(f"torque_limits.{group}", value)
        for hinge, rng in dict(self.joint_limits).items():
            if hinge not in HINGE_NAMES:
                raise ValueError(f"HumanoidConfig.joint_limits: unknown hinge {hinge!r}; expected "
                                 f"'<SMPL joint>_<x|y|z>' of a non-root joint, e.g. 'L_Knee_y'")
            rng = list(rng)
            if len(rng) != 2 or not all(_is_finite_number(v) for v in rng) or not rng[0] < rng[1]:
                raise ValueError(f"HumanoidConfig.joint_limits.{hinge}: expected [lo, hi] degrees "
                                 f"with lo < hi, got {rng!r}")
            if rng[0] < -360.0 or rng[1] > 360.0:
                raise ValueError(f"HumanoidConfig.joint_limits.{hinge}: expected degrees within "
                                 f"[-360, 360], got {rng!r}")
        return self


def _is_finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(name, value):
    if not _is_finite_number(value) or value <= 0:
        raise ValueError(f"HumanoidConfig.{name}: expected a finite number > 0, got {value!r}")


def _nonnegative(name, value):
    if not _is_finite_number(value) or value < 0:
        raise ValueError(f"HumanoidConfig.{name}: expected a finite number >= 0, got {value!r}")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"HumanoidConfig.{name}: expected one of {tuple(allowed)}, got {value!r}")


# --- geometry -------------------------------------------------------------------------------------

# Foot boxes (m): half width of foot and toe boxes, height of the foot box's top below the ankle
# joint, heel length behind the ankle and toe box length as fractions of the ankle-to-toe offset.
FOOT_HALF_WIDTH = 0.045
FOOT_TOP_BELOW_ANKLE = 0.01
HEEL_FRACTION = 0.5
TOE_FRACTION = 0.4
TOE_HALF_HEIGHT = 0.02

_LEFT_RGBA = "0.35 0.55 0.85 1"
_RIGHT_RGBA = "0.85 0.45 0.35 1"
_MID_RGBA = "0.75 0.75 0.72 1"


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def _capsule_between(a, b, radius):
    """A capsule whose round ends reach exactly a and b [3] (inset by the radius, at most 30% of
    the length so that short bones still get a segment)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = np.linalg.norm(b - a)
    u = (b - a) / max(length, 1e-9)
    inset = min(radius, 0.3 * length)
    return {"type": "capsule", "fromto": _fmt(np.concatenate([a + u * inset, b - u * inset])),
            "size": _fmt(radius)}


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return {"type": "box", "pos": _fmt((lo + hi) / 2), "size": _fmt((hi - lo) / 2)}


def body_geom(j: int, offsets: np.ndarray) -> dict[str, str]:
    """MJCF attributes of the one geom of SMPL joint j's body, in that body's frame; sized from the
    rest offsets [24, 3] and skeleton.RADII."""
    name = JOINT_NAMES[j]
    kids = children(PARENTS)[j]
    r = float(RADII[j])
    ji = JOINT_INDEX
    if name == "Pelvis":
        hips = offsets[[ji["L_Hip"], ji["R_Hip"]]]
        cx, cz, w = hips[:, 0].mean(), 0.5 * hips[:, 2].mean(), np.abs(hips[:, 1]).mean()
        return _capsule_between([cx, -w - r, cz], [cx, w + r, cz], r)
    if name == "Spine3":
        collars = offsets[[ji["L_Collar"], ji["R_Collar"]]]
        cx, cz = collars[:, 0].mean(), 0.5 * collars[:, 2].mean()
        w = 0.6 * np.abs(collars[:, 1]).mean()
        return _capsule_between([cx, -w - r, cz], [cx, w + r, cz], r)
    if name == "Head":
        return {"type": "sphere", "pos": _fmt([0.2 * r, 0.0, 0.9 * r]), "size": _fmt(r)}
    if name in ("L_Ankle", "R_Ankle"):
        toe = offsets[kids[0]]
        lo = [-HEEL_FRACTION * toe[0], 0.5 * toe[1] - FOOT_HALF_WIDTH, -SOLE_BELOW_ANKLE]
        hi = [toe[0], 0.5 * toe[1] + FOOT_HALF_WIDTH, -FOOT_TOP_BELOW_ANKLE]
        return _box(lo, hi)
    if name in ("L_Foot", "R_Foot"):
        # Bottom level with the foot box's sole: SOLE_BELOW_ANKLE below the parent ankle.
        toe = offsets[j]
        bottom = -SOLE_BELOW_ANKLE - toe[2]
        lo = [0.0, -FOOT_HALF_WIDTH, bottom]
        hi = [TOE_FRACTION * toe[0], FOOT_HALF_WIDTH, bottom + 2 * TOE_HALF_HEIGHT]
        return _box(lo, hi)
    if not kids:  # hands: continue the forearm direction by the wrist-to-hand length
        return _capsule_between(np.zeros(3), offsets[j], r)
    return _capsule_between(np.zeros(3), offsets[kids[0]], r)


def _rgba(name: str) -> str:
    if name.startswith("L_"):
        return _LEFT_RGBA
    return _RIGHT_RGBA if name.startswith("R_") else _MID_RGBA


# --- MJCF -----------------------------------------------------------------------------------------


def _check_skeleton(skeleton: Skeleton):
    if tuple(skeleton.names) != JOINT_NAMES or tuple(skeleton.parents) != PARENTS:
        raise ValueError("build_mjcf: the humanoid is the SMPL-24 tree; skeleton.names and "
                         "skeleton.parents must equal skeleton.JOINT_NAMES and skeleton.PARENTS "
                         "(only the offsets may differ)")


def _mjcf_root(cfg: HumanoidConfig, skeleton: Skeleton, excludes) -> ET.Element:
    offsets = skeleton.offsets
    root = ET.Element("mujoco", model="smpl_humanoid")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    option = ET.SubElement(root, "option", timestep=_fmt(cfg.timestep),
                           integrator=INTEGRATORS[cfg.integrator], solver=SOLVERS[cfg.solver],
                           iterations=str(cfg.iterations), ls_iterations=str(cfg.ls_iterations),
                           jacobian=cfg.jacobian, cone=cfg.cone, impratio=_fmt(cfg.impratio))
    if not cfg.refsafe:
        ET.SubElement(option, "flag", refsafe="disable")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1280", offheight="720")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="512",
                  height="512", rgb1="0.32 0.34 0.36", rgb2="0.42 0.44 0.46")
    ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="1 1",
                  texuniform="true", reflectance="0.1")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", type="hinge", armature=_fmt(cfg.armature),
                  damping=_fmt(cfg.damping))
    ET.SubElement(default, "geom", friction=_fmt([cfg.friction, 0.005, 0.0001]), condim="3",
                  solref=_fmt(cfg.solref), solimp=_fmt(cfg.solimp))

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="sun", directional="true", pos="0 0 6", dir="0 0.2 -1",
                  diffuse="0.8 0.8 0.8", castshadow="true")
    ET.SubElement(world, "light", name="fill", directional="true", pos="0 0 6", dir="0.3 -0.3 -1",
                  diffuse="0.3 0.3 0.3", castshadow="false")
    ftype, faff = contacts.floor_bits()
    ET.SubElement(world, "geom", name=FLOOR_GEOM, type="plane", size="0 0 0.1", material="grid",
                  friction=_fmt([cfg.floor_friction, 0.005, 0.0001]), contype=str(ftype),
                  conaffinity=str(faff))

    kids = children(PARENTS)
    limits = {k: list(v) for k, v in dict(cfg.joint_limits).items()}
    hinges = []  # in nesting (= depth-first) order

    def add_body(parent_el, j):
        name = JOINT_NAMES[j]
        pos = [0.0, 0.0, skeleton.rest_root_height()] if j == 0 else offsets[j]
        body = ET.SubElement(parent_el, "body", name=name, pos=_fmt(pos))
        if j == 0:
            ET.SubElement(body, "freejoint", name=ROOT_JOINT)
        else:
            for axis, vec in zip(AXES, ("1 0 0", "0 1 0", "0 0 1")):
                hinge = f"{name}_{axis}"
                attrs = {"name": hinge, "axis": vec}
                if hinge in limits:
                    attrs["range"] = _fmt(np.deg2rad(limits[hinge]))
                ET.SubElement(body, "joint", **attrs)
                hinges.append((j, hinge))
        geom = body_geom(j, offsets)
        contype, conaff = contacts.geom_bits(cfg.contact_mode, name in FEET)
        ET.SubElement(body, "geom", name=name, mass=_fmt(MASSES[j]), rgba=_rgba(name),
                      contype=str(contype), conaffinity=str(conaff), **geom)
        for c in kids[j]:
            add_body(body, c)

    add_body(world, 0)

    if excludes:
        contact = ET.SubElement(root, "contact")
        for b1, b2 in excludes:
            ET.SubElement(contact, "exclude", body1=b1, body2=b2)

    actuator = ET.SubElement(root, "actuator")
    torque = dict(cfg.torque_limits)
    for j, hinge in hinges:
        group = JOINT_GROUP[JOINT_NAMES[j]]
        attrs = {"name": hinge, "joint": hinge, "kp": _fmt(cfg.kp[group]),
                 "kv": _fmt(cfg.kd[group])}
        if hinge in limits:
            attrs["ctrlrange"] = _fmt(np.deg2rad(limits[hinge]))
        if group in torque:
            attrs["forcerange"] = _fmt([-torque[group], torque[group]])
        ET.SubElement(actuator, "position", **attrs)
    return root


def _to_text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def build_mjcf(cfg: HumanoidConfig | None = None, skeleton: Skeleton | None = None) -> str:
    """MJCF XML text of the humanoid (see the module docstring for the layout).

    In "full" contact mode the body pairs that touch in the rest pose are found by compiling the
    model once without exclusions and listed as <exclude> in the returned text.
    """
    cfg = (cfg or HumanoidConfig()).validate()
    skeleton = skeleton or Skeleton()
    _check_skeleton(skeleton)
    excludes = []
    if cfg.contact_mode == "full":
        probe = mujoco.MjModel.from_xml_string(_to_text(_mjcf_root(cfg, skeleton, [])))
        excludes = contacts.rest_touching_body_pairs(probe, probe.qpos0)
    return _to_text(_mjcf_root(cfg, skeleton, excludes))


def build_model(cfg: HumanoidConfig | None = None, skeleton: Skeleton | None = None
                ) -> mujoco.MjModel:
    """The compiled MuJoCo model of `build_mjcf(cfg, skeleton)`. Its qpos0 is the rest pose standing
    on the floor."""
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg, skeleton))


def put_model(mj_model: mujoco.MjModel, impl: str = "jax"):
    """The MJX model on the default device. impl "jax" (any backend) or "warp" (NVIDIA GPUs, needs
    the warp-lang and mujoco_warp packages)."""
    mjx = _mjx()

    if impl not in ("jax", "warp"):
        raise ValueError(f"put_model: impl must be 'jax' or 'warp', got {impl!r}")
    if impl == "warp":
        from mujoco.mjx import warp as mjx_warp  # optional: MuJoCo Warp (the `warp` extra)
        if not getattr(mjx_warp, "WARP_INSTALLED", False):
            raise ImportError("put_model: impl='warp' needs the warp-lang and mujoco_warp packages "
                              "(pip install warp-lang mujoco-warp), which are not installed; "
                              "use impl='jax'")
    model = mjx.put_model(mj_model, impl=impl)
    if impl == "warp":
        model = _quiet_solver_warnings(model)
        _quiet_kernel_loads()
    return model


def _quiet_kernel_loads() -> None:
    """Warp logs one line per kernel module it loads ("Module ... load on device ...": hundreds
    at the first step of an MJX-Warp program, a screen of noise before any progress line) at its
    default level, INFO. Raise Warp's level to WARNING, unless it was set to something else
    already or MJXRESTORE_WARP_LOG=info asks to keep those lines; warnings and errors still show."""
    import warp  # optional (the `warp` extra): only called after put_model(impl="warp")

    if os.environ.get("MJXRESTORE_WARP_LOG", "").strip().lower() == "info":
        return
    if warp.config.log_level == warp.LOG_INFO:
        warp.config.log_level = warp.LOG_WARNING


def _quiet_solver_warnings(model):
    """MuJoCo Warp prints a line per world and step when the solver or its line search stops at
    the iteration limit. Our humanoid runs few solver iterations on purpose (humanoid.iterations),
    so at thousands of worlds that would flood the output and slow the kernels; buffer overflows
    (contacts, constraint rows) still warn."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType  # optional: warp

    impl_opt = getattr(model.opt, "_impl", None)
    if impl_opt is None or not hasattr(impl_opt, "warn_overflow"):
        return model
    quiet = int(impl_opt.warn_overflow) & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return model.replace(opt=model.opt.replace(_impl=impl_opt.replace(warn_overflow=quiet)))


def rest_qpos(skeleton: Skeleton | None = None) -> np.ndarray:
    """qpos [76] of the rest pose standing on the floor (pelvis at rest height, no rotation)."""
    skeleton = skeleton or Skeleton()
    qpos = np.zeros(7 + len(HINGE_NAMES))
    qpos[2] = skeleton.rest_root_height()
    qpos[3] = 1.0
    return qpos


# --- index maps -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class HumanoidIndex:
    """Host-side index maps of a built humanoid model (numpy; computed once, closed over by envs).

    body_ids [24]: MuJoCo body id of each SMPL joint (SMPL order). hinge_* [69] are in qpos order
    (= HINGE_NAMES): joint ids, qpos and dof addresses, SMPL joint and axis (0, 1, 2) of each hinge.
    actuator_ids [69] is the actuator of each hinge (== arange(69)); kp, kd [69] its gains and
    ctrl_lower/ctrl_upper [69] its control range in radians (-inf/inf where unlimited).
    foot_geom_ids / foot_body_ids [4] follow skeleton.FEET.
    """

    body_ids: np.ndarray
    root_joint_id: int
    root_qpos_adr: int
    root_dof_adr: int
    hinge_joint_ids: np.ndarray
    hinge_qpos_adr: np.ndarray
    hinge_dof_adr: np.ndarray
    hinge_smpl_joint: np.ndarray
    hinge_axis: np.ndarray
    actuator_ids: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    ctrl_lower: np.ndarray
    ctrl_upper: np.ndarray
    foot_geom_ids: np.ndarray
    foot_body_ids: np.ndarray
    floor_geom_id: int
    total_mass: float


def _id(model, obj, name):
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        kind = obj.name.split("_")[1].lower()
        raise ValueError(f"humanoid_index: the model has no {kind} named {name!r}; "
                         "build it with mjxrestore.humanoid.mjcf.build_model")
    return int(i)


def humanoid_index(mj_model: mujoco.MjModel) -> HumanoidIndex:
    """Index maps of a model built by `build_model`; ValueError if its layout is not the
    humanoid's."""
    m = mj_model
    if (m.nq, m.nv, m.nu) != (7 + len(HINGE_NAMES), 6 + len(HINGE_NAMES), len(HINGE_NAMES)):
        raise ValueError(f"humanoid_index: expected nq 76, nv 75, nu 69, got {m.nq}, {m.nv}, "
                         f"{m.nu}")
    body_ids = np.array([_id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in JOINT_NAMES])
    if not np.array_equal(body_ids, 1 + np.argsort(MJCF_ORDER)):
        raise ValueError("humanoid_index: body order differs from skeleton.MJCF_ORDER")
    root = _id(m, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    hinge_ids = np.array([_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in HINGE_NAMES])
    act_ids = np.array([_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in HINGE_NAMES])
    if not np.array_equal(act_ids, np.arange(len(HINGE_NAMES))):
        raise ValueError("humanoid_index: actuators are not in hinge (qpos) order")
    if not np.array_equal(m.actuator_trnid[act_ids, 0], hinge_ids):
        raise ValueError("humanoid_index: an actuator does not drive the hinge of its name")
    qadr = m.jnt_qposadr[hinge_ids].astype(np.int64)
    if m.jnt_qposadr[root] != 0 or not np.array_equal(qadr, 7 + np.arange(len(HINGE_NAMES))):
        raise ValueError("humanoid_index: qpos layout differs from kinematics.to_qpos")
    limited = m.actuator_ctrllimited[act_ids].astype(bool)
    lo = np.where(limited, m.actuator_ctrlrange[act_ids, 0], -np.inf)
    hi = np.where(limited, m.actuator_ctrlrange[act_ids, 1], np.inf)
    return HumanoidIndex(
        body_ids=body_ids,
        root_joint_id=root,
        root_qpos_adr=int(m.jnt_qposadr[root]),
        root_dof_adr=int(m.jnt_dofadr[root]),
        hinge_joint_ids=hinge_ids,
        hinge_qpos_adr=qadr,
        hinge_dof_adr=m.jnt_dofadr[hinge_ids].astype(np.int64),
        hinge_smpl_joint=np.repeat(np.asarray(MJCF_ORDER[1:]), 3),
        hinge_axis=np.tile(np.arange(3), len(MJCF_ORDER) - 1),
        actuator_ids=act_ids,
        kp=m.actuator_gainprm[act_ids, 0].copy(),
        kd=-m.actuator_biasprm[act_ids, 2].copy(),
        ctrl_lower=lo,
        ctrl_upper=hi,
        foot_geom_ids=np.array([_id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FEET]),
        foot_body_ids=body_ids[[JOINT_INDEX[n] for n in FEET]],
        floor_geom_id=_id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM),
        total_mass=float(m.body_mass[body_ids].sum()),
    )
