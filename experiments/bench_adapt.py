"""Test-time adaptation (PTM) on degraded real clips: the paper's ablation, time to success and
throughput of `adapt_many`.

Every clip (the shipped DeepMimic and CMU motions by default) is loaded at the controller's control
rate, put on the floor and degraded by `mjxrestore.degrade` at a preset, seeded per clip exactly as
`mjxrestore benchmark` does (fold_in(key(seed), crc32(name))). Then, for each ablation row
(cumulative, the paper's form):

  none   the pretrained policy as is (strict early termination, no residual outputs)
  +ret   + relaxed (relative) early termination
  +rf    + residual force (root wrench)
  +tta   + test-time adaptation iterations (PPO on the clip, full reward)
  +rr    + relative reward: the full PTM, `adapt`'s defaults

and two leave-one-out rows, each the full PTM with one setting off (in the cumulative rows the
zero-iteration rows +ret and +rf track exactly as `none` does, so only these show what relaxed
termination and the residual force do for adaptation):

  ptm-ret   the full PTM with the strict (pre-training) early termination
  ptm-rf    the full PTM without residual force

Rows without TTA run zero adaptation iterations: the deterministic rollout from frame 0 of the
policy `adapt` would start from under that row's settings (residual outputs at their initial
values). Rows with TTA call `adapt`. Each row's resulting motion is scored against the degraded
input it tracks (success by the 0.5 m protocol, MPJPE_g / MPJPE / PA-MPJPE, whether the row's own
early termination would have fired: column "completed") and against the clean clip (world errors,
GP / Float / FS / SP physical metrics, via `mjxrestore.bench.evaluate`). Then `adapt_many` (full
PTM) runs over batches of the clips for clips per hour (`--many-slots K`: K clips at a time, the
others waiting for a slot that a finished clip leaves).

JSON (`bench_adapt.json`: meta, per-clip records, adapt_many batches, summary) and a markdown table
(`bench_adapt.md`) are rewritten after every row, so a cut-off run keeps what it measured.
`--minutes` stops starting new rows, clips or batches once the budget is spent; compile time is not
charged to it (a first compile of ~100 s on a GPU otherwise leaves the first variant one clip).

  python experiments/bench_adapt.py --policy runs/pt/policy.msgpack --minutes 9 env.impl=warp
  python experiments/bench_adapt.py --policy runs/pt/policy.msgpack --rows none,+tta,+rr \\
      --clips 'deepmimic/humanoid3d_walk.txt,deepmimic/humanoid3d_run.txt' --many-batch 2 \\
      --minutes 4 --many-minutes 1.5 env.impl=warp adapt.max_iters=100
  JAX_PLATFORMS=cpu python experiments/bench_adapt.py --policy /tmp/pt1/policy.msgpack -c cpu \\
      --clips deepmimic/humanoid3d_walk.txt adapt.max_iters=2 adapt.num_envs=8
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import glob
import json
import math
import os
import pathlib
import sys
import time
import types

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.adaptation import adapt, adapt_many
from mjxrestore.adaptation.result import restored_clip
from mjxrestore.adaptation.settings import (DEFAULT_POLICY, adaptation_humanoid,
                                            adaptation_settings, expand_to, validate_clip)
from mjxrestore.bench.harness import (MOTIONS_DIR, VIDEO_KEYS, degrade_key, json_ready,
                                      shipped_clips)
from mjxrestore.bench.harness import evaluate as score_against_clean
from mjxrestore.config import load_config, to_dict
from mjxrestore.degrade import degrade, preset
from mjxrestore.env import imitation as E
from mjxrestore.env.observation import BodyState
from mjxrestore.env.termination import termination_terms
from mjxrestore.humanoid.mjcf import SOLVER_FIELDS
from mjxrestore.metrics.imitation import imitation_metrics, tracked_share
from mjxrestore.motion.clip import ClipError
from mjxrestore.motion.io import detect_format, load_clip
from mjxrestore.motion.kinematics import forward_kinematics
from mjxrestore.motion.library import bucket_length, build_library
from mjxrestore.outputs import atomic_write_text
from mjxrestore.progress import setup_logging
from mjxrestore.rl import evaluate as EV
from mjxrestore.rl import normalization as N
from mjxrestore.rl.export import (Inference, PolicyParams, load_policy_export,
                                  trained_humanoid_section)
from mjxrestore.rl.networks import ppo_networks_from_config

REPO = pathlib.Path(__file__).resolve().parents[1]
MOTIONS = MOTIONS_DIR


@dataclasses.dataclass(frozen=True)
class Row:
    """One ablation row: the three `adapt` switches and whether adaptation iterations run."""

    name: str
    label: str
    relative_termination: bool
    residual_forces: bool
    relative_reward: bool
    tta: bool
    note: str


ROWS = (
    Row("none", "pretrained policy as is", False, False, False, False,
        "zero adaptation iterations; strict (pre-training) early termination, no residual outputs"),
    Row("+ret", "+ relaxed early termination", True, False, False, False,
        "zero iterations: the termination mode does not change a deterministic rollout (the "
        "evaluation never resets), only whether the env's own condition fires ('completed')"),
    Row("+rf", "+ residual force", True, True, False, False,
        "zero iterations: the residual-force outputs are adapt's initial (untrained) values"),
    Row("+tta", "+ TTA", True, True, False, True,
        "adaptation iterations on (adapt.max_iters), full (absolute-position) reward"),
    Row("+rr", "+ relative reward", True, True, True, True,
        "the full PTM: adapt's defaults (relative reward, relative termination, residual force)"),
    Row("ptm-ret", "full PTM without relaxed early termination", False, True, True, True,
        "leave-one-out: adaptation with the strict (pre-training) termination instead"),
    Row("ptm-rf", "full PTM without residual force", True, False, True, True,
        "leave-one-out: adaptation with no residual outputs (plain humanoid dynamics)"),
)
FULL_PTM = "+rr"
ROW_BY_NAME = {r.name: r for r in ROWS}
PHYSICAL = ("gp", "float", "fs", "sp")


# --- set-up -------------------------------------------------------------------------------------


def enable_compile_cache() -> str:
    """JAX's persistent compilation cache: programs of clips with the same bucketed length (and
    rows with the same settings) compile once across clips and runs. JAX_COMPILATION_CACHE_DIR
    wins (the device recipe sets it), else MJXRESTORE_JAX_CACHE, else the repo's .jax_cache."""
    path = os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.environ.get(
        "MJXRESTORE_JAX_CACHE", str(REPO / ".jax_cache"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def resolve_policy_path(arg: str | None, cfg) -> str:
    """--policy, else adapt.policy, else the shipped default; a clear error when it is missing."""
    path = arg or cfg.adapt.policy or str(DEFAULT_POLICY)
    if not os.path.exists(path) or not os.path.exists(path + ".json"):
        which = ("--policy" if arg else "adapt.policy" if cfg.adapt.policy else
                 "the shipped default controller (adapt with policy=None)")
        raise SystemExit(f"bench_adapt: policy export {path} not found ({which}; expected {path} "
                         f"and {path}.json). Pass --policy PATH to a policy.msgpack written by "
                         f"experiments/pretrain_gpu.py or `mjxrestore pretrain`.")
    return path


def select_clips(patterns: list[str] | None) -> list[str]:
    """Motion files matching comma-separated glob patterns (relative to the working directory or
    to mjxrestore/data/motions); files a glob matches that are not motions (licences, READMEs)
    are skipped, an explicit path that is not one is an error."""
    if not patterns:
        return shipped_clips()
    out = []
    for item in patterns:
        for pat in (p.strip() for p in item.split(",")):
            if not pat:
                continue
            is_glob = any(ch in pat for ch in "*?[")
            hits = sorted(glob.glob(pat)) or sorted(glob.glob(str(MOTIONS / pat)))
            if not hits:
                raise SystemExit(f"bench_adapt: --clips {pat!r} matches no file (looked in "
                                 f"{os.getcwd()} and {MOTIONS})")
            for h in hits:
                try:
                    detect_format(h)
                except ClipError:
                    if not is_glob:
                        raise
                    continue
                if h not in out:
                    out.append(h)
    if not out:
        raise SystemExit(f"bench_adapt: --clips {patterns} matches no motion file")
    return out


def row_config(cfg, row: Row):
    return dataclasses.replace(cfg, adapt=dataclasses.replace(
        cfg.adapt, relative_termination=row.relative_termination,
        residual_forces=row.residual_forces, relative_reward=row.relative_reward))


def humanoid_mismatch(cfg, header) -> list[str]:
    """Humanoid settings on which the simulated body differs from the one the policy was trained
    on (empty unless adapt.humanoid_from_policy=false and the config differs); with
    adapt.solver_from_policy=false the solver's (`SOLVER_FIELDS`) are the config's as asked, not
    listed, and the meta records both."""
    mine = to_dict(adaptation_humanoid(cfg, cfg.adapt, header))
    theirs = trained_humanoid_section(header)
    asked = () if cfg.adapt.solver_from_policy else SOLVER_FIELDS
    return sorted(k for k in set(mine) | set(theirs)
                  if k not in asked and mine.get(k) != theirs.get(k))


# --- scoring ------------------------------------------------------------------------------------


def _pad(x, n: int) -> np.ndarray:
    x = np.asarray(x)
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)], 0) if n > len(x) else x


@functools.partial(jax.jit, static_argnames=("strict", "use_height", "use_contact"))
def _tracking(sim_root, sim_local, ref_root, ref_local, mask, threshold, term_hp, strict,
              use_height, use_contact):
    sim, _ = forward_kinematics(sim_root, sim_local)
    ref, _ = forward_kinematics(ref_root, ref_local)
    out = imitation_metrics(sim, ref, mask, threshold)
    hp = types.SimpleNamespace(**term_hp)

    def fired(s, r):  # the env checks after every step: frame t of the rollout vs frame t
        terms = termination_terms(hp, BodyState(s, None, None, None),
                                  BodyState(r, None, None, None), strict, use_height, use_contact)
        return jnp.any(jnp.stack(list(terms.values())))

    hits = jax.vmap(fired)(sim[1:], ref[1:]) & (mask[1:] > 0)
    out["completed"] = 1.0 - jnp.any(hits).astype(jnp.float32)
    out["term_frame"] = jnp.where(jnp.any(hits), jnp.argmax(hits) + 1, sim.shape[0])
    return out


def tracking(out_clip, ref_clip, cfg, bucket: int) -> dict:
    """The motion against the degraded clip it tracks: success (0.5 m protocol, the criterion of
    adapt), mpjpe_g / mpjpe / pa_mpjpe (mm), fail_frame, tracked (share of the clip before the
    first failing frame), completed (the row's own early-termination condition never fired)."""
    T = ref_clip.num_frames
    n = bucket_length(T, bucket)
    term = adaptation_settings(cfg, cfg.adapt, None)[0].termination
    hp = {k: jnp.float32(getattr(term, k)) for k in
          ("max_body_dist", "min_root_height", "d_term", "fall_height", "contact_height", "margin")}
    m = _tracking(_pad(out_clip.root_pos, n), _pad(out_clip.local_rot, n),
                  _pad(ref_clip.root_pos, n), _pad(ref_clip.local_rot, n),
                  (np.arange(n) < T).astype(np.float32),
                  jnp.float32(cfg.adapt.success_threshold), hp, strict=term.mode == "strict",
                  use_height=term.use_height, use_contact=term.use_contact)
    m = {k: float(v) for k, v in jax.device_get(m).items()}
    m["fail_frame"] = min(m["fail_frame"], T)
    m["term_frame"] = min(m["term_frame"], T)
    m["tracked"] = tracked_share(int(m["fail_frame"]), T)
    return m


# --- one row ------------------------------------------------------------------------------------


def pretrained_rollout(bad, start, cfg):
    """Zero adaptation iterations: the deterministic rollout from frame 0 of the policy `adapt`
    starts from (pretrained outputs; missing residual outputs at the values adapt pads them with)
    under the row's env settings. Returns (clip, record)."""
    a = cfg.adapt
    env_cfg, ppo, _ = adaptation_settings(cfg, a, start.header)
    clip = validate_clip(bad, env_cfg.control_hz, "bench_adapt")
    lib = build_library([clip], fps=env_cfg.control_hz, bucket=a.bucket)
    env_params = E.make_params(env_cfg, lib, adaptation_humanoid(cfg, a, start.header))
    st = env_params.static
    nets = ppo_networks_from_config(ppo, st.observation_size, st.action_size)
    # Trainer.init draws the network from the first of four keys of PRNGKey(seed): the same
    # initial residual outputs as adapt's iteration 0.
    fresh = nets.init(jax.random.split(jax.random.PRNGKey(cfg.seed), 4)[0])
    target = jax.tree_util.tree_map(np.asarray, PolicyParams(
        fresh.policy, fresh.value, N.init((st.observation_size,))))
    fitted = expand_to(start.params, target)
    t0 = time.perf_counter()
    res = EV.evaluate(env_params, Inference.of_config(nets, ppo), fitted,
                      threshold=a.success_threshold)
    qpos = np.asarray(res["rollout"]["qpos"][:, 0])
    force = np.asarray(res["rollout"]["residual_force"][: clip.num_frames - 1, 0])
    eval_s = time.perf_counter() - t0
    out = restored_clip(qpos, clip.num_frames, clip, bool(res["success"][0]), clip.fps)
    return out, {"iterations": 0, "eval_s": eval_s, "env_success": float(res["success"][0]),
                 "env_mpjpe_g": float(res["mpjpe_g"][0]),
                 "env_terminated": float(res["env_terminated"][0]),
                 "residual_force_mean_n": float(force.mean()) if force.size else 0.0}


def adapted(bad, start, cfg, verbose: bool):
    """`adapt` under the row's settings. Returns (clip, record)."""
    res = adapt(bad, policy=start, config=cfg, progress=verbose)
    h = res.history
    # Scored on the whole simulated rollout (res.clip takes the input's frames after a failure).
    # The PPO KL and learning rate show how far each update moves the pretrained controller.
    curve = {k: [float(x.get(k, float("nan"))) for x in h] for k in
             ("reward/task", "episode/length", "env/residual_force", "episode/terminated_rate",
              "ppo/approx_kl", "ppo/lr")}
    return res.simulated, {
        "iterations": res.iterations, "adapt_success": bool(res.success),
        "adapt_s": res.wall_time_s, "compile_s": res.compile_time_s,
        "s_per_iteration": res.wall_time_s / max(res.iterations, 1),
        "tracked_fraction": res.tracked_fraction, "evaluations": res.evaluations,
        "iteration0": res.evaluations[0] if res.evaluations else None,
        "curve": curve}


def run_row(row: Row, item: dict, start, cfg, bucket: int, verbose: bool) -> tuple[dict, object]:
    rcfg = row_config(cfg, row)
    t0 = time.perf_counter()
    if row.tta:
        out, rec = adapted(item["bad"], start, rcfg, verbose)
    elif rcfg.adapt.window_s > 0:  # a long clip's windows, each from its own first frame, as
        #                            the adapting rows see them: adapt with zero iterations
        zero = dataclasses.replace(rcfg, adapt=dataclasses.replace(rcfg.adapt, max_iters=0))
        out, rec = adapted(item["bad"], start, zero, verbose)
        rec["eval_s"] = rec["compile_s"] + rec["adapt_s"]
    else:
        out, rec = pretrained_rollout(item["bad"], start, rcfg)
    rec["seconds"] = time.perf_counter() - t0
    rec["tracking"] = tracking(out, item["bad"], rcfg, bucket)
    rec["restoration"] = score_against_clean(out, item["clean"], item["video"], bucket)
    return rec, out


# --- clips --------------------------------------------------------------------------------------


def prepare(path: str, fps: float, preset_name: str, seed: int, max_frames: int | None,
            names: set, bucket: int) -> dict:
    """Clean clip on the floor at `fps`, its degraded version and the video signals."""
    clean = load_clip(path, fps=fps, ground_align=True)
    if max_frames and clean.num_frames > max_frames:
        clean = clean.slice(0, max_frames)
    name, k = clean.name, 2
    while name in names:
        name, k = f"{clean.name}-{k}", k + 1
    names.add(name)
    rng = degrade_key(seed, name)
    bad, info = degrade(clean, preset(preset_name), rng)
    video = {k: np.asarray(v) for k, v in jax.device_get({k: info[k] for k in VIDEO_KEYS}).items()}
    item = {"name": name, "source": path, "clean": clean, "bad": bad, "video": video,
            "frames": clean.num_frames, "flawed_share": float(np.mean(np.asarray(info["flawed"])))}
    item["reference"] = {"input": score_against_clean(bad, clean, video, bucket),
                         "clean": score_against_clean(clean, clean, video, bucket)}
    return item


# --- adapt_many -----------------------------------------------------------------------------------


def run_many(items: list[dict], start, cfg, batch: int, bucket: int, verbose: bool,
             over_budget, out: list, write, slots: int = 0) -> None:
    """adapt_many (full PTM) over batches of `batch` clips, shortest first (less padding), each
    batch `slots` clips at a time (0: all at once); one record per batch appended to `out`,
    `write()` after each."""
    full = row_config(cfg, ROW_BY_NAME[FULL_PTM])
    order = sorted(items, key=lambda it: it["frames"])
    batch = batch or len(order)
    for b in range(0, len(order), batch):
        chunk = order[b: b + batch]
        rec = {"clips": [it["name"] for it in chunk], "frames": [it["frames"] for it in chunk],
               "padded_to": bucket_length(max(it["frames"] for it in chunk), cfg.adapt.bucket),
               "num_envs_per_clip": cfg.adapt.num_envs,
               "slots": min(slots, len(chunk)) if slots else len(chunk),
               "slots_requested": slots}
        if over_budget():
            rec["skipped"] = "time budget reached"
            out.append(rec)
            print(f"adapt_many batch {len(out)}: skipped (time budget)", flush=True)
            continue
        t0 = time.perf_counter()
        try:
            results = adapt_many([it["bad"] for it in chunk], policy=start, config=full,
                                 progress=verbose, slots=slots or None)
        except Exception as e:  # noqa: BLE001 - record the failure, keep what was measured
            rec.update(error=repr(e)[:1000], seconds=time.perf_counter() - t0)
            print(f"adapt_many batch {len(out) + 1} ({len(chunk)} clips): FAILED {rec['error']}",
                  flush=True)
            out.append(rec)
            write()
            continue
        total = time.perf_counter() - t0
        compile_s, wall = results[0].compile_time_s, results[0].batch_wall_time_s
        succ = [bool(r.success) for r in results]
        rec.update(
            seconds=total, compile_s=compile_s, adapt_s=wall, success=succ,
            iterations=[int(r.iterations) for r in results],
            clip_adapt_s=[float(r.wall_time_s) for r in results],  # each clip's time in a slot
            # The whole simulated rollout, as for the rows: r.clip takes the input's frames after
            # a failure, and those would pass the 0.5 m test of a clip that was not tracked.
            tracking=[tracking(r.simulated, it["bad"], full, bucket)
                      for r, it in zip(results, chunk)],
            clips_per_hour=len(chunk) * 3600.0 / max(wall, 1e-9),
            clips_per_hour_with_compile=len(chunk) * 3600.0 / max(wall + compile_s, 1e-9),
            successes_per_hour=sum(succ) * 3600.0 / max(wall, 1e-9),
            note="adapt_s is adapt_many's wall time; it includes compiling its evaluation "
                 "program a second time (first called on states of another sharding than the "
                 "compiled step returns; a cache hit when the persistent cache is warm), so "
                 "clips/h is a lower bound")
        out.append(rec)
        print(f"adapt_many batch {len(out)}: {len(chunk)} clips padded to {rec['padded_to']} "
              f"frames, {rec['slots']} at a time, {sum(succ)}/{len(chunk)} succeeded, max "
              f"{max(rec['iterations'])} it, "
              f"compile {compile_s:.1f} s, adapt {wall:.1f} s -> {rec['clips_per_hour']:.0f} "
              f"clips/h ({rec['clips_per_hour_with_compile']:.0f} with compile)", flush=True)
        write()


# --- summary and tables -------------------------------------------------------------------------


def _mean(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.mean(xs)) if xs else float("nan")


def _stats(xs) -> dict:
    xs = [float(x) for x in xs]
    if not xs:
        return {"n": 0}
    return {"n": len(xs), "mean": float(np.mean(xs)), "median": float(np.median(xs)),
            "min": float(np.min(xs)), "max": float(np.max(xs))}


def summarize(records: list[dict], rows: list[str], many: list[dict]) -> dict:
    """Means over the clips that have every requested row (so rows compare the same clips)."""
    done = [r for r in records if all(n in r["rows"] for n in rows)]
    ablation = {}
    for n in rows:
        rs = [r["rows"][n] for r in done]
        ablation[n] = {
            "clips": len(rs),
            "iterations": _mean([x["iterations"] for x in rs]),
            "success_rate": _mean([x["tracking"]["success"] for x in rs]),
            "completed_rate": _mean([x["tracking"]["completed"] for x in rs]),
            "mpjpe_g": _mean([x["tracking"]["mpjpe_g"] for x in rs]),
            "mpjpe": _mean([x["tracking"]["mpjpe"] for x in rs]),
            "pa_mpjpe": _mean([x["tracking"]["pa_mpjpe"] for x in rs]),
            "clean_success_rate": _mean([x["restoration"]["success"] for x in rs]),
            "wa_mpjpe": _mean([x["restoration"]["wa_mpjpe"] for x in rs]),
            "w_mpjpe": _mean([x["restoration"]["w_mpjpe"] for x in rs]),
            **{k: _mean([x["restoration"][k] for x in rs]) for k in PHYSICAL},
        }
    reference = {k: {m: _mean([r["reference"][k][m] for r in done])
                     for m in ("wa_mpjpe", "w_mpjpe") + PHYSICAL} for k in ("input", "clean")}
    tta = [n for n in rows if ROW_BY_NAME[n].tta]
    final = FULL_PTM if FULL_PTM in rows else (tta[0] if tta else None)
    before_after = None
    timing = None
    if final:
        got = [r for r in records if final in r["rows"]]
        if "none" in rows:
            pre = [(r["rows"]["none"]["tracking"]["success"],
                    r["rows"]["none"]["tracking"]["mpjpe_g"]) for r in got if "none" in r["rows"]]
            pre_src = "row none"
        else:
            pre = [(float(r["rows"][final]["iteration0"]["success"]),
                    r["rows"][final]["iteration0"]["mpjpe_g"]) for r in got]
            pre_src = f"iteration-0 evaluation of row {final}"
        post = [r["rows"][final] for r in got]
        ok = [x for x in post if x["tracking"]["success"] > 0.5]
        before_after = {
            "clips": len(got), "pretrained_source": pre_src, "adapted_row": final,
            "pretrained_success_rate": _mean([p[0] for p in pre]),
            "pretrained_mpjpe_g": _mean([p[1] for p in pre]),
            "adapted_success_rate": _mean([x["tracking"]["success"] for x in post]),
            "adapted_mpjpe_g": _mean([x["tracking"]["mpjpe_g"] for x in post])}
        timing = {
            "row": final,
            "compile_s": _stats([x["compile_s"] for x in post]),
            "compile_s_first": post[0]["compile_s"] if post else None,
            "to_success_iterations": _stats([x["iterations"] for x in ok]),
            "to_success_adapt_s": _stats([x["adapt_s"] for x in ok]),
            "s_per_iteration": _stats([x["s_per_iteration"] for x in post if x["iterations"]]),
            "failed_clips": [r["clip"] for r in got
                             if r["rows"][final]["tracking"]["success"] < 0.5]}
    many_sum = []  # one summary per --many-slots setting
    for setting in dict.fromkeys(m.get("slots_requested", 0) for m in many):
        ran = [m for m in many if "success" in m and m.get("slots_requested", 0) == setting]
        if not ran:
            continue
        n = sum(len(m["clips"]) for m in ran)
        wall = sum(m["adapt_s"] for m in ran)
        comp = sum(m["compile_s"] for m in ran)
        many_sum.append({"slots_requested": setting, "batches": len(ran), "clips": n,
                         "successes": int(sum(sum(m["success"]) for m in ran)),
                         "compile_s": comp, "adapt_s": wall,
                         "clips_per_hour": n * 3600.0 / max(wall, 1e-9),
                         "clips_per_hour_with_compile": n * 3600.0 / max(wall + comp, 1e-9)})
    return {"clips_complete": len(done), "ablation": ablation, "reference": reference,
            "before_after": before_after, "time_to_success": timing, "adapt_many": many_sum}


def _f(x, fmt="{:.1f}", scale=1.0):
    """A table cell: '–' for a missing value (None after JSON clean-up, NaN)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return fmt.format(x * scale)


def markdown(result: dict) -> str:
    meta, s = result["meta"], result["summary"]
    lines = [(f"# bench_adapt: {meta['device']} ({meta['backend']}, impl {meta['impl']}), "
             f"{meta['date']}"), "",
             (f"Policy `{meta['policy']}` (iteration {meta['policy_iteration']}); degrade preset "
             f"'{meta['degrade']}', seed {meta['seed']}; adapt: {meta['adapt']['num_envs']} envs, "
             f"max {meta['adapt']['max_iters']} iterations, eval every "
             f"{meta['adapt']['eval_every']}. Status: {result['status']}."), "",
             f"## Ablation (mean over {s['clips_complete']} clips with every row)", "",
             ("Success / MPJPE_g against the degraded input the controller tracks (0.5 m "
             "protocol); completed: the row's own early termination never fired; WA-MPJPE and "
             "physical metrics of the resulting motion against the clean clip."), "",
             ("| row | TTA iters | success % | completed % | MPJPE_g mm | WA-MPJPE mm | GP mm | "
             "Float mm | FS mm/f | SP mm |"), "|---|---|---|---|---|---|---|---|---|---|"]
    for n, a in s["ablation"].items():
        lines.append(f"| {n} ({ROW_BY_NAME[n].label}) | {_f(a['iterations'])} | "
                     f"{_f(a['success_rate'], scale=100)} | {_f(a['completed_rate'], scale=100)} | "
                     f"{_f(a['mpjpe_g'])} | {_f(a['wa_mpjpe'])} | {_f(a['gp'], '{:.2f}')} | "
                     f"{_f(a['float'])} | {_f(a['fs'], '{:.2f}')} | {_f(a['sp'], '{:.2f}')} |")
    for k, r in s["reference"].items():
        lines.append(f"| ({k} clip, reference) | | | | | {_f(r['wa_mpjpe'])} | "
                     f"{_f(r['gp'], '{:.2f}')} | {_f(r['float'])} | {_f(r['fs'], '{:.2f}')} | "
                     f"{_f(r['sp'], '{:.2f}')} |")
    notes = [f"- {n}: {ROW_BY_NAME[n].note}" for n in s["ablation"]]
    lines += ["", *notes, ""]
    ba, t = s["before_after"], s["time_to_success"]
    if ba:
        lines += ["## Pretrained vs adapted", "",
                  (f"{ba['clips']} clips; pretrained from {ba['pretrained_source']}, adapted = row "
                  f"{ba['adapted_row']}."), "",
                  "| | success % | MPJPE_g mm |", "|---|---|---|",
                  (f"| pretrained | {_f(ba['pretrained_success_rate'], scale=100)} | "
                  f"{_f(ba['pretrained_mpjpe_g'])} |"),
                  (f"| adapted | {_f(ba['adapted_success_rate'], scale=100)} | "
                  f"{_f(ba['adapted_mpjpe_g'])} |"),
                  ""]
        st = t["to_success_iterations"]
        lines += [(f"Time to success (row {t['row']}, {st['n']} successful clips): iterations "
                  f"median {_f(st.get('median'), '{:.0f}')}, adaptation median "
                  f"{_f(t['to_success_adapt_s'].get('median'))} s (max "
                  f"{_f(t['to_success_adapt_s'].get('max'))} s); compile median "
                  f"{_f(t['compile_s'].get('median'))} s, first clip {_f(t['compile_s_first'])} s "
                  f"(later clips of a seen bucket length and row reuse the programs "
                  f"compiled in this run); "
                  f"{_f(t['s_per_iteration'].get('median'), '{:.3f}')} s per iteration."), ""]
    lines += ["## Per clip", "",
              ("| clip | frames | flawed % | row | success | MPJPE_g mm | iters | compile s | "
               "adapt s |"),
              "|---|---|---|---|---|---|---|---|---|"]
    for r in result["clips"]:
        for n, x in r["rows"].items():
            lines.append(f"| {r['clip']} | {r['frames']} | {r['flawed_share'] * 100:.0f} | {n} | "
                         f"{_f(x['tracking']['success'], '{:.0f}')} | "
                         f"{_f(x['tracking']['mpjpe_g'], '{:.0f}')} | "
                         f"{x['iterations']} | {_f(x.get('compile_s'))} | {_f(x.get('adapt_s'))} |")
    if result["adapt_many"]:
        lines += ["", "## adapt_many (full PTM)", "",
                  ("| clips | slots | padded to | succeeded | max iters | compile s | adapt s | "
                   "clips/h | clips/h incl. compile |"), "|---|---|---|---|---|---|---|---|---|"]
        for m in result["adapt_many"]:
            if "success" not in m:
                lines.append(f"| {len(m['clips'])} | {m.get('slots', '')} | {m['padded_to']} | "
                             f"{m.get('skipped') or 'error: ' + m.get('error', '')[:80]} "
                             f"| | | | | |")
                continue
            lines.append(f"| {len(m['clips'])} | {m.get('slots', len(m['clips']))} | "
                         f"{m['padded_to']} | {sum(m['success'])} | "
                         f"{max(m['iterations'])} | {m['compile_s']:.1f} | {m['adapt_s']:.1f} | "
                         f"{m['clips_per_hour']:.0f} | {m['clips_per_hour_with_compile']:.0f} |")
        for a in s["adapt_many"]:
            at = (f"{a['slots_requested']} clips at a time" if a["slots_requested"]
                  else "all clips of a batch at once")
            lines += ["", (f"Overall ({at}): {a['clips']} clips in {a['batches']} batch(es), "
                      f"{a['successes']} succeeded, {a['clips_per_hour']:.0f} clips/h "
                      f"({a['clips_per_hour_with_compile']:.0f} including compilation).")]
    return "\n".join(lines) + "\n"


# --- main ---------------------------------------------------------------------------------------


def merge(paths: list[str], rows: list[str], out_dir: str) -> dict:
    """One table from several runs' bench_adapt.json (a GPU call's time limit splits the clip list
    and the rows over calls): per clip (name and length) the union of its rows, a later file's
    row winning; adapt_many batches of every file; meta of the last file plus the sources. The
    same clip must have been degraded alike in every file. Writes bench_adapt.json and .md to
    `out_dir`."""
    by_clip: dict[tuple, dict] = {}
    many, sources = [], []
    meta = None
    for path in paths:
        try:
            with open(path) as f:
                run = json.load(f)
            clips, meta_i = run["clips"], run["meta"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"bench_adapt --merge: {path}: not a bench_adapt.json ({e})") from e
        meta = meta_i
        sources.append({"file": path, "date": meta_i.get("date"), "device": meta_i.get("device"),
                        "status": run.get("status")})
        for rec in clips:
            key = (rec["clip"], rec.get("frames"))
            old = by_clip.get(key)
            if old is not None and old.get("flawed_share") != rec.get("flawed_share"):
                raise SystemExit(
                    f"bench_adapt --merge: {path}: clip {rec['clip']} ({rec.get('frames')} "
                    f"frames) was degraded differently than in an earlier file (flawed share "
                    f"{rec.get('flawed_share')} vs {old.get('flawed_share')}): other preset or "
                    f"seed; merge runs of one degradation")
            by_clip[key] = rec if old is None else \
                {**old, **rec, "rows": {**old.get("rows", {}), **rec.get("rows", {})}}
        many += run.get("adapt_many", [])
    result = {"meta": {**meta, "merged_from": sources}, "status": "merged",
              "clips": list(by_clip.values()), "adapt_many": many}
    result["summary"] = summarize(result["clips"], rows, many)
    os.makedirs(out_dir, exist_ok=True)
    atomic_write_text(os.path.join(out_dir, "bench_adapt.json"),
                      json.dumps(json_ready(result), indent=1, allow_nan=False))
    atomic_write_text(os.path.join(out_dir, "bench_adapt.md"), markdown(json_ready(result)))
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--policy", default=None, help="policy export (default: adapt.policy, else "
                    "the shipped default controller)")
    ap.add_argument("--clips", action="append", default=None,
                    help="comma-separated globs (cwd or mjxrestore/data/motions); default: every "
                    "shipped clip")
    ap.add_argument("--degrade", default="default", help="degradation preset: clean|mild|default|hard (clean: the clips unchanged)")
    ap.add_argument("--seed", type=int, default=0,
                    help="degradation seed (as `mjxrestore benchmark`)")
    ap.add_argument("--max-clips", type=int, default=0, help="0: all selected")
    ap.add_argument("--max-frames", type=int, default=0, help="keep only the first frames (0: all)")
    ap.add_argument("--rows", default=",".join(r.name for r in ROWS),
                    help=f"ablation rows, a subset of {','.join(r.name for r in ROWS)}")
    ap.add_argument("--many-batch", type=int, default=0,
                    help="clips per adapt_many call (0: all selected clips in one call)")
    ap.add_argument("--many-slots", default="0",
                    help="clips each adapt_many call adapts at once, the rest waiting for a "
                    "slot (0: all of its clips at once); a comma list runs each in turn, e.g. "
                    "0,3 for the same clips without and with a queue")
    ap.add_argument("--no-many", action="store_true", help="skip the adapt_many throughput part")
    ap.add_argument("--minutes", type=float, default=0.0,
                    help="overall budget, compile time not counted (the first row's compile can take "
                    "minutes while later rows reuse it): start no new row/clip/batch after it "
                    "(0: no limit)")
    ap.add_argument("--many-minutes", type=float, default=0.0,
                    help="of --minutes, reserved for adapt_many: the per-clip rows stop this "
                    "much earlier")
    ap.add_argument("-c", "--config", action="append", default=[],
                    help="config YAML (name under configs/ or path), repeatable")
    ap.add_argument("--out", default=os.environ.get("OUT", "."),
                    help="folder for bench_adapt.json and bench_adapt.md (default $OUT or .)")
    ap.add_argument("--save-clips", action="store_true",
                    help="also write each row's motion as clips/<clip>/<row>.npz")
    ap.add_argument("--verbose", action="store_true", help="adapt's own per-evaluation lines")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="run nothing: merge earlier runs' bench_adapt.json into one table in "
                    "--out (per clip and length the union of its rows, a later file winning)")
    ap.add_argument("overrides", nargs="*", help="root config overrides key=value")
    args = ap.parse_intermixed_args(argv)
    setup_logging()  # the library's lines (adapt's with --verbose) on stderr

    t_start = time.perf_counter()
    budget = args.minutes * 60.0
    compiled = [0.0]  # seconds spent compiling so far: not charged to the budget

    def over_budget(reserve: float = 0.0) -> bool:
        spent = time.perf_counter() - t_start - compiled[0]
        return budget > 0 and spent > budget - reserve

    reserve = 0.0 if args.no_many else args.many_minutes * 60.0

    rows = [r.strip() for r in args.rows.split(",") if r.strip()]
    bad_rows = [r for r in rows if r not in ROW_BY_NAME]
    if bad_rows or not rows:
        raise SystemExit(f"bench_adapt: unknown row(s) {bad_rows} in --rows; choose from "
                         f"{', '.join(ROW_BY_NAME)}")
    rows = [r.name for r in ROWS if r.name in rows]  # canonical (cumulative) order
    if args.merge:
        merged = merge(args.merge, rows, args.out)
        print(markdown(json_ready(merged)), flush=True)
        print(f"merged {len(args.merge)} runs into {args.out}/bench_adapt.json and .md")
        return
    preset(args.degrade)  # a bad preset name fails here, before anything compiles
    cache = enable_compile_cache()
    cfg = load_config(*args.config, overrides=args.overrides)
    policy_path = resolve_policy_path(args.policy, cfg)
    start = load_policy_export(policy_path)
    header = start.header
    paths = select_clips(args.clips)
    if args.max_clips:
        paths = paths[: args.max_clips]
    fps = adaptation_settings(cfg, cfg.adapt, header)[0].control_hz
    bucket = cfg.adapt.bucket
    mismatch = humanoid_mismatch(cfg, header)
    # One implementation for every row (resolved once), so one table never mixes backends.
    impl = E.resolve_impl(cfg.env.impl)
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, impl=impl))
    os.makedirs(args.out, exist_ok=True)
    json_path = os.path.join(args.out, "bench_adapt.json")
    md_path = os.path.join(args.out, "bench_adapt.md")
    device = jax.devices()[0]
    meta = {
        "argv": sys.argv if argv is None else ["bench_adapt.py", *argv],
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "device": str(device.device_kind), "backend": jax.default_backend(),
        "num_devices": jax.device_count(), "jax": jax.__version__, "impl": impl,
        "compilation_cache": cache, "policy": policy_path,
        "policy_iteration": header.iteration,
        "policy_action_size": header.action_size,
        "policy_sizes": header.network_settings()["policy_sizes"],
        "humanoid_differs_from_policy": mismatch,
        "simulation": {k: to_dict(adaptation_humanoid(cfg, cfg.adapt, header))[k]
                       for k in SOLVER_FIELDS},
        "simulation_trained": {k: trained_humanoid_section(header).get(k)
                               for k in SOLVER_FIELDS},
        "degrade": args.degrade, "seed": args.seed,
        "fps": fps, "clips": paths, "rows": [dataclasses.asdict(ROW_BY_NAME[n]) for n in rows],
        "adapt": dataclasses.asdict(cfg.adapt), "config": to_dict(cfg), "minutes": args.minutes,
        "max_frames": args.max_frames or None,
    }
    result = {"meta": meta, "status": "running", "clips": [], "adapt_many": [], "summary": {}}

    def write():
        result["summary"] = summarize(result["clips"], rows, result["adapt_many"])
        atomic_write_text(json_path, json.dumps(json_ready(result), indent=1, allow_nan=False))
        atomic_write_text(md_path, markdown(json_ready(result)))

    print(f"bench_adapt: {device.device_kind} ({jax.default_backend()}), impl {impl}, "
          f"{len(paths)} clips, rows {','.join(rows)}, policy {policy_path} (iteration "
          f"{header.iteration}), {cfg.adapt.num_envs} envs, max {cfg.adapt.max_iters} "
          f"iterations", flush=True)
    if mismatch:
        print(f"  WARNING: the simulated humanoid differs from the policy's on {mismatch} "
              f"(adapt.humanoid_from_policy=false)", flush=True)
    items, names = [], set()
    stopped = None
    for i, path in enumerate(paths, 1):
        if over_budget(reserve):
            stopped = f"time budget reached before clip {i}/{len(paths)}"
            break
        t0 = time.perf_counter()
        item = prepare(path, fps, args.degrade, args.seed, args.max_frames or None, names, bucket)
        items.append(item)
        rec = {"clip": item["name"], "source": path, "frames": item["frames"], "fps": fps,
               "flawed_share": item["flawed_share"], "reference": item["reference"], "rows": {}}
        result["clips"].append(rec)
        print(f"[{i}/{len(paths)}] {item['name']}: {item['frames']} frames, "
              f"{item['flawed_share'] * 100:.0f}% flawed, input WA-MPJPE "
              f"{item['reference']['input']['wa_mpjpe']:.0f} mm", flush=True)
        for n in rows:
            if over_budget(reserve):
                stopped = f"time budget reached in clip {i}/{len(paths)} before row {n}"
                break
            row = ROW_BY_NAME[n]
            try:
                x, out = run_row(row, item, start, cfg, bucket, args.verbose)
            except Exception as e:  # noqa: BLE001 - record, keep going with the next row
                rec.setdefault("errors", {})[n] = repr(e)[:1000]
                print(f"    {n:7}: FAILED {rec['errors'][n]}", flush=True)
                write()
                continue
            rec["rows"][n] = x
            compiled[0] += x.get("compile_s") or 0.0
            tr, rs = x["tracking"], x["restoration"]
            timing = (f"{x['iterations']} it, compile {x['compile_s']:.1f} s, adapt "
                      f"{x['adapt_s']:.1f} s" if row.tta else f"eval {x['eval_s']:.1f} s")
            print(f"    {n:7}: success {int(tr['success'])} (tracked {tr['tracked'] * 100:.0f}%, "
                  f"completed {int(tr['completed'])}), MPJPE_g {tr['mpjpe_g']:.0f} mm, WA-MPJPE "
                  f"{rs['wa_mpjpe']:.0f} mm, GP {rs['gp']:.1f} Float {rs['float']:.0f} FS "
                  f"{rs['fs']:.1f} SP {rs['sp']:.1f}; {timing}", flush=True)
            if args.save_clips:
                out.save(os.path.join(args.out, "clips", item["name"], f"{n.lstrip('+')}.npz"))
            write()
        rec["seconds"] = time.perf_counter() - t0
        if "+rf" in rec["rows"] and (rec["rows"].get("+tta") or {}).get("iteration0"):
            # same policy, same env: same rollout (not with windows: no iteration 0 of the clip)
            it0 = rec["rows"]["+tta"]["iteration0"]["mpjpe_g"]
            rec["check_rf_equals_tta_iteration0_mm"] = abs(
                rec["rows"]["+rf"]["tracking"]["mpjpe_g"] - it0)
        stats = device.memory_stats() or {}
        if "peak_bytes_in_use" in stats:
            rec["peak_bytes_in_use"] = int(stats["peak_bytes_in_use"])
        write()
        if stopped:
            break
    if not args.no_many and items:
        if over_budget():
            result["adapt_many"].append({"skipped": "time budget reached",
                                         "clips": [it["name"] for it in items],
                                         "padded_to": 0})
        else:
            for slots in [int(x) for x in str(args.many_slots).split(",") if x.strip()]:
                run_many(items, start, cfg, args.many_batch, bucket, args.verbose, over_budget,
                         result["adapt_many"], write, slots=slots)
    result["status"] = stopped or "complete"
    result["seconds"] = time.perf_counter() - t_start
    write()
    print("\n" + markdown(json_ready(result)), flush=True)
    print(f"wrote {json_path} and {md_path}", flush=True)


if __name__ == "__main__":
    main()
