"""The benchmark harness on two short real clips, the stage registry and the table."""

import csv
import json
import math

import jax
import numpy as np
import pytest

from mjxrestore.bench import harness, stages, table
from mjxrestore.bench.stages import StageError

FRAMES = 24


def _lift(clip, info):
    """A test stage that floats the motion 0.2 m."""
    return clip.replace(root_pos=np.asarray(clip.root_pos) + np.array([0.0, 0.0, 0.2]))


def _fall(clip, info):
    """A test stage that reports a failed rollout (as a simulation stage would)."""
    return clip.replace(meta={"success": 0})


@pytest.fixture(scope="module")
def bench(motions_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    clips = [str(motions_dir / "deepmimic" / "humanoid3d_walk.txt"),
             str(motions_dir / "deepmimic" / "humanoid3d_spinkick.txt")]
    saved = dict(stages.STAGES)
    stages.register_stage("lift", _lift)
    stages.register_stage("fall", _fall)
    lines = []
    try:
        summary = harness.run_benchmark(clips, degrade="default", stages=["none", "lift", "fall"],
                                        out=str(out), seed=3, max_frames=FRAMES, bucket=32,
                                        save_clips=True,
                                        progress=lambda i, n, r: lines.append((i, n, r["clip"])))
    finally:
        stages.STAGES.clear()
        stages.STAGES.update(saved)
    return out, summary, lines, clips


def test_writes_table_and_per_clip_json(bench):
    out, summary, lines, _ = bench
    assert lines == [(1, 2, "humanoid3d_walk"), (2, 2, "humanoid3d_spinkick")]
    rows = ["clean", "input", "lift", "fall"]
    assert list(summary["rows"]) == rows
    md = (out / "table.md").read_text()
    for r in rows:
        assert f"| {r} | 2 |" in md
    for c in table.COLUMNS:
        assert c[1] in md
    with open(out / "table.csv") as f:
        got = list(csv.DictReader(f))
    assert [r["row"] for r in got] == rows
    for r in got:
        for key in table.COLUMN_KEYS:  # both clips move: every value, RTE included, is defined
            assert math.isfinite(float(r[key])), (r["row"], key)
    for name in summary["clips"]:
        rec = json.loads((out / "clips" / f"{name}.json").read_text())
        assert rec["frames"] == FRAMES and rec["fps"] == 30.0 and list(rec["rows"]) == rows
        for r in rows:
            assert all(math.isfinite(v) for v in rec["rows"][r].values())
        for f in ("clean.npz", "input.npz", "lift.npz", "fall.npz", "signals.npz"):
            assert (out / "clips" / name / f).exists()


def test_clean_row_is_zero_and_input_is_not(bench):
    _, summary, _, _ = bench
    clean, bad = summary["rows"]["clean"], summary["rows"]["input"]
    for key in ("wa_mpjpe", "w_mpjpe", "mpjpe", "pa_mpjpe", "accel"):
        assert clean[key] < 0.01, key  # mm: the clean clip against itself
        assert bad[key] > 3.0, key  # the degradation moves joints by centimetres
    assert clean["rte"] < 1e-3 and bad["rte"] > 0.1
    assert clean["mps"] > 0.99 and bad["mps"] < clean["mps"] - 0.05
    assert 0.8 < clean["oks"] < 1.0 and bad["oks"] < clean["oks"] - 0.05  # noisy detections
    assert bad["fs"] > clean["fs"] + 5.0  # the degradation makes the feet skate
    assert clean["success"] == 100.0 and summary["rows"]["fall"]["success"] == 0.0


def test_rows_match_the_metrics_computed_directly(bench):
    # Per-clip physical metrics of the clean row equal metrics.physical_metrics on the unpadded
    # clip; the "lift" stage floats the input 0.2 m, so its lowest point rises by exactly that.
    from mjxrestore.metrics import physical_metrics
    from mjxrestore.motion.clip import Clip
    from mjxrestore.motion.kinematics import forward_kinematics

    out, summary, _, _ = bench
    for name in summary["clips"]:
        rec = json.loads((out / "clips" / f"{name}.json").read_text())
        clean = Clip.load(str(out / "clips" / name / "clean.npz"))
        pos, rot = forward_kinematics(clean.root_pos, clean.local_rot)
        direct = jax.device_get(physical_metrics(pos, rot))
        for k, v in direct.items():
            assert rec["rows"]["clean"][k] == pytest.approx(float(v), rel=1e-4, abs=1e-4), k
        lifted = Clip.load(str(out / "clips" / name / "lift.npz"))
        bad = Clip.load(str(out / "clips" / name / "input.npz"))
        np.testing.assert_allclose(np.asarray(lifted.root_pos) - np.asarray(bad.root_pos),
                                   np.broadcast_to([0.0, 0.0, 0.2], (FRAMES, 3)), atol=1e-6)
        # Lifting changes no root-relative error.
        for k in ("mpjpe", "pa_mpjpe", "pve", "accel"):
            assert rec["rows"]["lift"][k] == pytest.approx(rec["rows"]["input"][k], abs=1e-3)
        # PVE by hand: the mean distance of the pelvis-aligned body-surface points of the input
        # and the clean clip (alignment and distances are rotation-invariant: world frame here).
        from mjxrestore.metrics.body import surface_points

        bp, br = forward_kinematics(bad.root_pos, bad.local_rot)
        gr = forward_kinematics(clean.root_pos, clean.local_rot)[1]
        sp, sg = np.asarray(surface_points(bp, br)), np.asarray(surface_points(pos, gr))
        d = (sp - np.asarray(bp)[:, :1]) - (sg - np.asarray(pos)[:, :1])
        by_hand = 1000.0 * np.linalg.norm(d, axis=-1).mean()
        assert rec["rows"]["input"]["pve"] == pytest.approx(by_hand, rel=1e-4) and by_hand > 1.0
        assert rec["rows"]["clean"]["pve"] == pytest.approx(0.0, abs=1e-3)
    # Table cells are the means of the per-clip values.
    recs = [json.loads((out / "clips" / f"{n}.json").read_text()) for n in summary["clips"]]
    assert summary["rows"]["input"]["wa_mpjpe"] == pytest.approx(
        np.mean([r["rows"]["input"]["wa_mpjpe"] for r in recs]), rel=1e-9)


def test_padding_does_not_change_metrics(bench):
    from mjxrestore.motion.clip import Clip

    out, summary, _, _ = bench
    folder = out / "clips" / summary["clips"][0]
    clean = Clip.load(str(folder / "clean.npz"))
    bad = Clip.load(str(folder / "input.npz"))
    with np.load(folder / "signals.npz") as z:
        video = {k: z[k] for k in harness.VIDEO_KEYS}
    a = harness.evaluate(bad, clean, video, bucket=32)  # 24 frames padded to 32 (compiled)
    b = harness.evaluate(bad, clean, video, bucket=8)  # 24 frames, no padding
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-4, abs=1e-4), k
    with pytest.raises(ValueError, match="frames"):
        harness.evaluate(bad.slice(0, 10), clean, video)


def test_same_seed_same_numbers_and_seed_per_clip(bench, tmp_path):
    # Re-running one of the clips alone gives that clip's numbers again (its noise depends only on
    # the seed and its name, not on the other clips).
    out, summary, _, clips = bench
    s = harness.run_benchmark(clips[1:], stages=["none"], out=str(tmp_path), seed=3,
                              max_frames=FRAMES, bucket=32, progress=None)
    rec = json.loads((out / "clips" / "humanoid3d_spinkick.json").read_text())
    for k in table.COLUMN_KEYS:
        assert s["rows"]["input"][k] == pytest.approx(
            100 * rec["rows"]["input"][k] if k == "success" else rec["rows"]["input"][k],
            rel=1e-5), k


def test_stage_registry(monkeypatch):
    from mjxrestore.motion.clip import Clip

    clip = Clip(30.0, np.ones((3, 3)), np.tile([1.0, 0, 0, 0], (3, 24, 1)))
    monkeypatch.setitem(stages.STAGES, "shift", lambda c, i: c.replace(
        root_pos=np.asarray(c.root_pos) + 1.0))
    monkeypatch.setitem(stages.STAGES, "double", lambda c, i: c.replace(
        root_pos=2.0 * np.asarray(c.root_pos)))
    # Chains run left to right: (1 + 1) * 2 = 4 and 1 * 2 + 1 = 3.
    np.testing.assert_allclose(stages.resolve_stage("shift+double")(clip, {}).root_pos, 4.0)
    np.testing.assert_allclose(stages.resolve_stage("double+shift")(clip, {}).root_pos, 3.0)
    assert stages.resolve_stage("none")(clip, {}) is clip
    with pytest.raises(StageError, match=r"unknown stage 'bogus'.*known stages: none"):
        stages.resolve_stage("none+bogus")
    # PTM and MCM are registered by module path and load on first use (not run here).
    for name in ("ptm", "mcm+ptm"):
        assert callable(stages.resolve_stage(name))
    available = stages.available_stages()
    assert {"none", "shift", "ptm", "mcm"} <= set(available)
    monkeypatch.setitem(stages.STAGES, "cut", lambda c, i: c.slice(0, 2))
    with pytest.raises(StageError, match="keep the clip's length"):
        stages.resolve_stage("cut")(clip, {})
    monkeypatch.setitem(stages.STAGES, "nothing", lambda c, i: None)
    with pytest.raises(StageError, match="expected a Clip"):
        stages.resolve_stage("nothing")(clip, {})
    with pytest.raises(StageError, match="without"):
        stages.register_stage("a+b", lambda c, i: c)


def test_table5_stages_correct_from_one_signal_each(monkeypatch):
    """mcm_masks / mcm_keypoints hand correction the masks alone / the keypoints alone; mcm
    both (the paper's Table 5 detection rows beside the full MCM)."""
    import mjxrestore.correction as C

    seen = []
    monkeypatch.setattr(C, "correct", lambda clip, masks=None, keypoints=None, config=None:
                        seen.append((masks, keypoints)) or clip)
    info = {"masks": "M", "keypoints": "K"}
    for name in ("mcm", "mcm_masks", "mcm_keypoints"):
        stages._load(name)(None, info)
    assert seen == [("M", "K"), ("M", None), (None, "K")]


def test_bad_benchmark_requests_fail_before_any_work(tmp_path, motions_dir):
    clip = str(motions_dir / "deepmimic" / "humanoid3d_walk.txt")
    # A registered stage whose module cannot be loaded fails before any clip is touched.
    from mjxrestore.bench import stages as stage_registry

    stage_registry.register_stage("broken", "mjxrestore.no_such_module:stage")
    try:
        with pytest.raises(StageError, match="not available"):
            harness.run_benchmark([clip], stages=["none", "broken"], out=str(tmp_path / "a"))
    finally:
        stage_registry.STAGES.pop("broken", None)
    with pytest.raises(ValueError, match="preset"):
        harness.run_benchmark([clip], degrade="extreme", out=str(tmp_path / "b"))
    with pytest.raises(FileNotFoundError, match="nope.bvh"):
        harness.run_benchmark([str(tmp_path / "nope.bvh")], out=str(tmp_path / "c"))
    assert not any(tmp_path.iterdir())
    from mjxrestore.cli import main

    assert main(["benchmark", "--clips", clip, "--stages", "none,xyz",
                 "--out", str(tmp_path / "d")]) == 2


def test_shipped_clips_are_the_motion_files(motions_dir):
    paths = harness.shipped_clips()
    names = sorted(p.split("/")[-1] for p in paths)
    assert len(paths) == 17 and "01_01.bvh" in names and "humanoid3d_walk.txt" in names
    assert not any(n.startswith(("LICENSE", "README")) for n in names)


def test_aggregate_and_formats():
    per_clip = [dict(wa_mpjpe=10.0, rte=float("nan"), success=1.0),
                dict(wa_mpjpe=20.0, rte=4.0, success=0.0)]
    row = table.aggregate(per_clip)
    assert row["wa_mpjpe"] == 15.0 and row["rte"] == 4.0 and row["success"] == 50.0
    assert row["clips"] == 2 and math.isnan(row["oks"])  # no clip has it
    md = table.to_markdown({"input": row})
    assert "| input | 2 | 15.0 |" in md and "n/a" in md
    lines = table.to_csv({"input": row}).splitlines()
    assert lines[0].split(",")[:4] == ["row", "clips", "wa_mpjpe", "w_mpjpe"]
    cells = lines[1].split(",")
    assert cells[:3] == ["input", "2", "15.0"] and cells[3] == ""  # w_mpjpe undefined
