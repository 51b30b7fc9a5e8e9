"""Does the simulation skate and sink, or does the metric say so? MuJoCo's own contacts of a
rollout against the physical metrics of the clip made from it.

For each clip, the controller's deterministic rollout from frame 0 (the eval protocol, no
adaptation) is stepped with MJX, and every control-step state is replayed in plain MuJoCo
(`mj_forward`), which gives the truth the metrics approximate:
  - depth: the deepest floor contact (-dist) of any geom, and of the foot/toe geoms alone (mm);
  - slip: where each foot-floor contact point of one control step (a material point of the
    foot) is at the next, horizontally, when it is still on the floor (within 1 mm; a heel that
    rolled up is not counted) (mm/frame): the foot's real sliding, whatever the metric's sole
    points and height test say;
  - lowest: the lowest point of the MJCF geometry (box corners, capsule/sphere bottoms), whose
    mean below-floor depth is GP's analogue on the simulated body.
Then `metrics.physical` on the restored clip (`adaptation.result.restored_clip` of the same qpos,
the capsule proxy), and the joint-position gap between our forward kinematics of that clip and
MuJoCo's body positions (should be ~0: the clip is the simulated motion).

  JAX_PLATFORMS=cpu python experiments/probe_contacts.py --clips deepmimic/humanoid3d_walk.txt \
      --out experiments/results/probe_contacts_cpu.json

`--degrade PRESET` simulates the degraded clip instead (bench_adapt's seeding and first frames,
lifted onto the floor as adaptation does) and scores the restored motion against the clean clip's
kinematic metrics too; `--smooth-frames S` smooths that reference first (`processing.smoothed`, sigma S frames):
does the reference's jitter, not the physics, make the simulated feet skate?
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile

import jax.numpy as jnp
import mujoco
import numpy as np

from mjxrestore.adaptation.result import restored_clip
from mjxrestore.adaptation.settings import DEFAULT_POLICY
from mjxrestore.bench.harness import degrade_key
from mjxrestore.config import load_config
from mjxrestore.degrade import degrade, preset
from mjxrestore.humanoid.mjcf import build_model
from mjxrestore.humanoid.skeleton import JOINT_NAMES
from mjxrestore.metrics.physical import clip_physical_metrics
from mjxrestore.motion.clip_set import SHIPPED_MOTIONS, load_training_clips
from mjxrestore.motion.io import load_clip
from mjxrestore.motion.kinematics import forward_kinematics, from_qpos
from mjxrestore.motion.processing import smoothed
from mjxrestore.motion.support import grounded
from mjxrestore.outputs import atomic_write_text
from mjxrestore.rl import evaluate as EV
from mjxrestore.rl.export import load_policy_export, trained_humanoid

FEET_NAMES = ("L_Ankle", "L_Foot", "R_Ankle", "R_Foot")
CONTACT_Z = 0.001  # m: a foot point this low is still on the floor (a heel rolled up is not)


def geom_lowest_z(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """Lowest world z of every geom [ngeom] (planes: +inf)."""
    out = np.full(m.ngeom, np.inf)
    for g in range(m.ngeom):
        t, size = m.geom_type[g], m.geom_size[g]
        c, R = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            out[g] = np.min((c + (signs * size) @ R.T)[:, 2])
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = R[:, 2] * size[1]
            out[g] = min(c[2] - axis[2], c[2] + axis[2]) - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            out[g] = c[2] - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            out[g] = c[2] - np.sqrt(np.sum((R[2] * size) ** 2))
    return out


def foot_contacts(m, d, feet) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(geom, point in the geom's frame, world point) of every touching foot-floor contact: the
    foot's material point at the contact (MuJoCo's contact point lies midway into the overlap,
    so half the depth up)."""
    out = []
    for i in range(d.ncon):
        c = d.contact[i]
        if 0 not in (c.geom1, c.geom2) or c.dist > 0.0:
            continue
        g = c.geom2 if c.geom1 == 0 else c.geom1
        if g not in feet:
            continue
        p = c.pos + np.array([0.0, 0.0, -0.5 * c.dist])
        R = d.geom_xmat[g].reshape(3, 3)
        out.append((g, R.T @ (p - d.geom_xpos[g]), p))
    return out


def probe_clip(m, clip, qpos, success: bool, fail: int) -> dict:
    """One clip's rollout (qpos [T, 76] at the control rate) replayed in MuJoCo, against the
    metrics of its restored clip."""
    floor = 0
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FEET_NAMES]
    d = mujoco.MjData(m)
    n_sim = int(np.clip(fail if not success else qpos.shape[0], 2, qpos.shape[0]))  # simulated
    touching = []
    depth_any, depth_feet, lowest, body_gap = [], [], [], []
    slips, prev = [], []
    root, local = from_qpos(jnp.asarray(qpos, jnp.float32))
    fk_pos, _ = forward_kinematics(root, local)
    fk_pos = np.asarray(fk_pos)
    body_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in JOINT_NAMES]
    for t in range(qpos.shape[0]):
        d.qpos[:] = qpos[t]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        da, dfeet, touch = 0.0, 0.0, np.zeros(len(feet), bool)
        for i in range(d.ncon):
            c = d.contact[i]
            if floor not in (c.geom1, c.geom2):
                continue
            other = c.geom2 if c.geom1 == floor else c.geom1
            pen = max(-c.dist, 0.0)
            da = max(da, pen)
            if other in feet:
                dfeet = max(dfeet, pen)
                if c.dist <= 0.0:
                    touch[feet.index(other)] = True
        low = geom_lowest_z(m, d)
        low[floor] = np.inf
        lowest.append(float(low.min()))
        depth_any.append(da)
        depth_feet.append(dfeet)
        touching.append(touch)
        # slip: where a contact point of the last frame is now, if its geom still touches
        cur = foot_contacts(m, d, feet)
        still = {g for g, _, _ in cur}
        if t < n_sim:
            for g, local_p, world_p in prev:
                now = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3) @ local_p
                if g in still and now[2] < CONTACT_Z:  # still on the floor (not rolled off)
                    slips.append(float(np.linalg.norm(now[:2] - world_p[:2])))
        prev = cur
        body_gap.append(float(np.max(np.linalg.norm(d.xpos[body_ids] - fk_pos[t], axis=-1))))
    touching = np.array(touching)
    n = n_sim
    low = np.array(lowest[:n])
    restored = restored_clip(qpos, qpos.shape[0], clip, success, clip.fps, fail)
    phys = clip_physical_metrics(restored)
    phys_sim = clip_physical_metrics(restored.slice(0, n)) if n < qpos.shape[0] else phys
    return {
        "clip": clip.name, "frames": int(qpos.shape[0]), "success": success,
        "simulated_frames": n,
        "mujoco": {
            "depth_any_mm_mean": float(1000 * np.mean(depth_any[:n])),
            "depth_any_mm_max": float(1000 * np.max(depth_any[:n])),
            "depth_feet_mm_mean_when_touching": float(
                1000 * np.mean([x for x, f in zip(depth_feet[:n], touching[:n].any(1)) if f]
                               or [0.0])),
            "lowest_geom_below_floor_mm": float(1000 * np.mean(np.maximum(-low, 0)[low < 0]))
            if (low < 0).any() else 0.0,
            "lowest_geom_below_rate": float(np.mean(low < 0)),
            "foot_slip_mm_per_frame": float(1000 * np.mean(slips)) if slips else 0.0,
            "foot_slip_mm_per_frame_median": float(1000 * np.median(slips)) if slips else 0.0,
            "foot_touch_share": float(touching[:n].any(1).mean()),
        },
        "metric_restored": {k: phys[k] for k in ("gp", "gp_rate", "float", "fs", "fs_contact",
                                                 "sp")},
        "metric_simulated_frames": {k: phys_sim[k] for k in ("gp", "gp_rate", "fs",
                                                             "fs_contact")},
        "metric_input": {k: v for k, v in clip_physical_metrics(clip).items()
                         if k in ("gp", "gp_rate", "float", "fs", "fs_contact", "sp")},
        "fk_vs_mujoco_body_mm_max": float(1000 * max(body_gap)),
    }


def degrade_config(preset_name: str, changes: list[str]):
    """The preset with FIELD=VALUE changes (numbers)."""
    cfg = preset(preset_name)
    for c in changes:
        k, _, v = c.partition("=")
        if not hasattr(cfg, k) or not v:
            raise SystemExit(f"--degrade-set {c!r}: expected FIELD=NUMBER, FIELD one of "
                             f"DegradeConfig's fields")
        cfg = cfg.replace(**{k: type(getattr(cfg, k))(float(v))})
    return cfg


def degraded_paths(paths, degrade_cfg, seed: int, max_frames: int, smooth_frames: float,
                   folder: str) -> tuple[list[str], dict]:
    """Each clip degraded as bench_adapt degrades it (30 fps, on the floor, the first frames,
    seeded by name), lifted as adaptation lifts it, optionally smoothed, saved under `folder`;
    with the clean clips' kinematic metrics by name."""
    out, clean_metrics = [], {}
    for path in paths:
        clean = load_clip(path, fps=30.0, ground_align=True)
        if max_frames and clean.num_frames > max_frames:
            clean = clean.slice(0, max_frames)
        rng = degrade_key(seed, clean.name)
        bad, _ = degrade(clean, degrade_cfg, rng)
        bad = grounded(bad)
        if smooth_frames > 0:
            bad = smoothed(bad, smooth_frames / bad.fps)
        clean_metrics[clean.name] = {k: v for k, v in clip_physical_metrics(clean).items()
                                     if k in ("gp", "gp_rate", "float", "fs", "fs_contact", "sp")}
        out.append(bad.replace(meta={**bad.meta, "name": clean.name}).save(
            os.path.join(folder, clean.name + ".npz")))
    return out, clean_metrics


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default=str(DEFAULT_POLICY))
    ap.add_argument("--clips", default="deepmimic/humanoid3d_walk.txt",
                    help="comma-separated, relative to the shipped motions folder or paths")
    ap.add_argument("--out", default="")
    ap.add_argument("--degrade", default="", help="simulate the clips degraded at this preset")
    ap.add_argument("--seed", type=int, default=0, help="--degrade's seed (bench_adapt's)")
    ap.add_argument("--max-frames", type=int, default=150, help="--degrade: the first frames")
    ap.add_argument("--degrade-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="--degrade: change one DegradeConfig field of the preset (repeatable), "
                         "e.g. skate_speed=0: which flaw makes the feet skate")
    ap.add_argument("--smooth-frames", type=float, default=0.0,
                    help="--degrade: Gaussian-smooth the reference over this sigma (frames)")
    ap.add_argument("overrides", nargs="*", help="humanoid.* / env.* overrides")
    args = ap.parse_args()
    paths = [p if os.path.exists(p) else str(SHIPPED_MOTIONS / p) for p in args.clips.split(",")]
    if args.degrade:
        degrade_cfg = degrade_config(args.degrade, args.degrade_set)  # fails before compiling
    tmp = tempfile.TemporaryDirectory()
    clean_metrics = {}
    if args.degrade:
        paths, clean_metrics = degraded_paths(paths, degrade_cfg, args.seed, args.max_frames,
                                              args.smooth_frames, tmp.name)
    cfg = load_config(overrides=args.overrides)
    # The humanoid the policy was trained on, with the `humanoid.*` overrides on top.
    trained = trained_humanoid(load_policy_export(args.policy).header, cfg.humanoid)
    keys = {o.split("=", 1)[0].split(".")[1] for o in args.overrides if o.startswith("humanoid.")}
    humanoid = dataclasses.replace(trained, **{k: getattr(cfg.humanoid, k) for k in keys})
    setup = EV.export_eval_setup(args.policy, paths, dataclasses.replace(cfg, humanoid=humanoid),
                                 humanoid_from_policy=False)
    m = build_model(setup.humanoid)
    clips = load_training_clips(dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, clips=paths, mirror=False), env=dataclasses.replace(
        cfg.env, control_hz=1.0 / (setup.env_params.static.control_dt))))
    res = EV.evaluate(setup.env_params, setup.inference, setup.policy_params)
    all_qpos = np.asarray(res["rollout"]["qpos"], np.float64)  # [steps + 1, B, 76]
    lengths = np.asarray(setup.env_params.lib.lengths)
    rows = []
    for i, clip in enumerate(clips):
        r = probe_clip(m, clip, all_qpos[: lengths[i], i], bool(res["success"][i] > 0.5),
                       int(res["fail_frame"][i]))
        if clip.name in clean_metrics:
            r["metric_clean"] = clean_metrics[clip.name]
        rows.append(r)
        mj, me = r["mujoco"], r["metric_restored"]
        print(f"{r['clip']:<24} success {int(r['success'])} ({r['simulated_frames']}/"
              f"{r['frames']} frames) | MuJoCo: depth mean {mj['depth_any_mm_mean']:.1f} max "
              f"{mj['depth_any_mm_max']:.1f} mm, foot slip {mj['foot_slip_mm_per_frame']:.1f} "
              f"(median {mj['foot_slip_mm_per_frame_median']:.1f}) mm/frame | "
              f"metric: GP {me['gp']:.1f} mm ({me['gp_rate'] * 100:.0f}%), FS {me['fs']:.1f} "
              f"mm/frame ({me['fs_contact'] * 100:.0f}%) | input GP "
              f"{r['metric_input']['gp']:.1f} FS {r['metric_input']['fs']:.1f} | FK gap "
              f"{r['fk_vs_mujoco_body_mm_max']:.2f} mm"
              + (f" | clean GP {r['metric_clean']['gp']:.1f} FS {r['metric_clean']['fs']:.1f}"
                 if "metric_clean" in r else ""), flush=True)
    if args.out:
        atomic_write_text(args.out, json.dumps({"policy": args.policy,
                                                "overrides": args.overrides,
                                                "degrade": args.degrade,
                                                "degrade_set": args.degrade_set,
                                                "smooth_frames": args.smooth_frames,
                                                "clips": rows}, indent=2))


if __name__ == "__main__":
    main()
