"""experiments/bench_correct.py: its counting and scoring by hand, the training-log reader, its
errors, and one small end-to-end run (one CMU clip, an untrained in-betweener) whose JSON obeys
invariants that a misaligned segment or frame would break."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from experiment_scripts import load_script

from mjxrestore.correction.config import InbetweenConfig
from mjxrestore.correction.detect import Detection
from mjxrestore.correction.features import feature_dim
from mjxrestore.correction.keypoints2d import FEATURE_DIM
from mjxrestore.correction.inbetween import InbetweenModel
from mjxrestore.correction.model import Denoiser


@pytest.fixture(scope="module")
def bc():
    return load_script("bench_correct")


def test_buckets_and_segment_scores_by_hand(bc):
    assert bc.length_buckets([10]) == [("1-10", 1, 10), ("11+", 11, 1 << 30)]
    assert [b[0] for b in bc.length_buckets([5, 10])] == ["1-5", "6-10", "11+"]
    T = 20
    m = dict(mpjpe=np.arange(T, dtype=float), mpjpe_g=2.0 * np.arange(T), mps=np.full(T, 0.5),
             oks=np.full(T, 0.8), has_kp=np.arange(T) % 2 == 0)
    s = bc.segment_scores(m, [(0, 3), (5, 17)], T, bc.length_buckets([10]))
    # 1-10: frames 0, 1, 2 (mpjpe sum 3; even frames 0, 2 have keypoints).
    assert (s["1-10"]["segments"], s["1-10"]["frames"], s["1-10"]["mpjpe"]) == (1, 3, 3.0)
    assert (s["1-10"]["oks_frames"], s["1-10"]["oks"]) == (2, pytest.approx(1.6))
    # 11+: frames 5..16, sum 5 + ... + 16 = 126; the clip-end group holds (0, 3) only.
    assert (s["11+"]["frames"], s["11+"]["mpjpe"], s["11+"]["mpjpe_g"]) == (12, 126.0, 252.0)
    assert s["clip_end"]["frames"] == 3 and s["all"]["frames"] == 15
    assert s["whole_clip"]["mpjpe"] == 190.0 and s["whole_clip"]["mps"] == 10.0
    summ = bc.score_summary(s["all"])
    assert summ["mpjpe"] == pytest.approx(129.0 / 15) and summ["oks"] == pytest.approx(0.8)


def test_detection_counts_by_hand(bc):
    T = 12
    flawed = np.zeros(T, bool)
    flawed[2:6] = True  # one burst of kind 3 (collapse)
    kinds = np.where(flawed, 3, -1)
    flags = np.zeros(T, bool)
    flags[3:8] = True  # one detected segment: frames 3, 4, 5 right, 6, 7 wrong
    flags[10:12] = True  # a false segment
    raw = np.zeros(T, bool)
    raw[4] = raw[10] = True
    det = Detection(flags, [(3, 8), (10, 12)], np.ones(T), np.ones(T), raw, np.zeros(T, bool))
    visible = flawed & (np.arange(T) >= 4)
    c = bc.detection_counts(det, flawed, kinds, visible)
    assert (c["flagged"], c["tp"], c["flawed"], c["raw_flagged"], c["raw_tp"]) == (7, 3, 4, 2, 1)
    assert (c["visible"], c["visible_tp"], c["bursts_hit"], c["false_segments"]) == (2, 2, 1, 1)
    assert (c["kind_collapse"], c["kind_collapse_tp"], c["kind_swap"]) == (4, 3, 0)
    c["burst_free_flagged"] = 6
    d = bc.detection_summary(c)
    assert d["precision"] == pytest.approx(3 / 7) and d["recall"] == pytest.approx(3 / 4)
    assert d["f1"] == pytest.approx(2 * (3 / 7) * (3 / 4) / (3 / 7 + 3 / 4))
    assert d["recall_by_kind"]["collapse"] == pytest.approx(0.75)
    assert d["recall_by_kind"]["swap"] is None and d["burst_free_false_alarm"] == 0.5


def test_train_log_with_a_resume(bc, tmp_path):
    log = tmp_path / "train.log"
    log.write_text(
        "train-inbetween: 34 clips, 9000 frames at 30 fps, 30 steps of 32 windows x 96 frames on "
        "NVIDIA H200\nstep 1: total=2.0 seconds=30.0\nstep 10: total=1.0 seconds=31.0\n"
        "step 20: total=0.8 seconds=32.0\nstep 21: total=0.7 seconds=25.0\n"
        "step 30: total=0.5 seconds=26.0\ntrain-inbetween: done in 26 s\n")
    t = bc.parse_train_log(str(log))
    # Two parts (the clock restarts at the resume): 32 + 26 s; steady (19 + 9) steps in (2 + 1) s.
    assert (t["parts"], t["steps"], t["wall_s"]) == (2, 30, 58.0)
    assert t["steps_per_s"] == pytest.approx(28 / 3) and t["windows_per_s"] == pytest.approx(
        32 * 28 / 3)
    assert (t["loss_first"], t["loss_last"], t["device"]) == (2.0, 0.5, "NVIDIA H200")
    (tmp_path / "empty.log").write_text("nothing here\n")
    with pytest.raises(ValueError, match="no training step lines"):
        bc.parse_train_log(str(tmp_path / "empty.log"))


def test_overrides_and_missing_model(bc, tmp_path):
    ccfg, sampling, deg = bc.parse_overrides(["correct.oks_threshold=0.4",
                                              "inbetween.guidance_scale=2.0",
                                              "degrade.image_width=64", "degrade.w_swap=0.5"])
    assert ccfg.oks_threshold == 0.4 and sampling == {"guidance_scale": 2.0}
    dcfg = bc.degrade_config("hard", deg)
    assert (dcfg.strength, dcfg.image_width, dcfg.w_swap) == (2.0, 64, 0.5)
    with pytest.raises(ValueError, match="no field 'widht'"):
        bc.degrade_config("hard", {"widht": "3"})
    with pytest.raises(ValueError, match="expected int"):
        bc.degrade_config("hard", {"image_width": "6.5"})
    with pytest.raises(ValueError, match="fixed"):
        bc.parse_overrides(["inbetween.window=8"])
    with pytest.raises(ValueError, match="expected correct"):
        bc.parse_overrides(["ppo.learning_rate=1"])
    with pytest.raises(FileNotFoundError, match="--model none"):
        bc.load_model(str(tmp_path / "nowhere"), ccfg)
    assert bc.load_model("none", ccfg) is None


def test_held_out_evaluation_refuses_a_model_that_trained_on_the_clips(bc):
    """--held-out scores only clips the model's saved config lists as held out of its training."""
    import types

    paths = ["data/cmu/01_01.bvh", "data/deepmimic/humanoid3d_run.txt"]
    net = types.SimpleNamespace(config=InbetweenConfig(holdout=("01_01",)))
    with pytest.raises(ValueError, match=r"trained on \['humanoid3d_run'\]"):
        bc.check_held_out(net, paths)
    net = types.SimpleNamespace(config=InbetweenConfig(holdout=("humanoid3d_run", "01_01")))
    assert bc.check_held_out(net, paths) is None
    with pytest.raises(SystemExit):  # the shipped model trained on every shipped clip
        bc.main(["--held-out", "--out", "/nonexistent/never-written"])


@pytest.mark.slow  # ~30 s of CPU (degrade, detection and eager blending compile per shape)
def test_end_to_end_on_a_cmu_clip(bc, tmp_path, motions_dir):
    cfg = InbetweenConfig(window=32, base_channels=8, channel_mults=(1, 2), res_blocks=1,
                          groups=4, time_dim=8, mask_size=16, patch=8, vit_dim=8, vit_depth=1,
                          vit_heads=2, mask_dim=8, kp_hidden=8, kp_dim=8, num_timesteps=20,
                          ddim_steps=3, segment_max=12)
    dim, W, S = feature_dim(False), cfg.window, cfg.mask_size
    # An untrained network with random weights (shapes from eval_shape: no compile of the flax
    # initialiser): the benchmark's plumbing does not depend on the model's quality.
    shapes = jax.eval_shape(Denoiser(cfg).init, jax.random.key(0), jnp.zeros((1, W, dim)),
                            jnp.zeros((1, W), bool), jnp.zeros((1, W, dim)),
                            jnp.zeros((1,), jnp.int32), jnp.zeros((1, W, S, S)),
                            jnp.zeros((1, W, 3)), jnp.zeros((1, W), bool),
                            jnp.zeros((1, W, FEATURE_DIM)), jnp.zeros((1, W), bool))
    gen = np.random.default_rng(0)
    params = jax.tree_util.tree_map(
        lambda a: (0.1 * gen.standard_normal(a.shape)).astype(a.dtype), shapes)
    InbetweenModel(cfg, params, np.zeros(dim, np.float32), np.ones(dim, np.float32)).save(
        tmp_path / "run" / "model")
    out = tmp_path / "out"
    rc = bc.main(["--model", str(tmp_path / "run"), "--clips",
                  str(motions_dir / "cmu" / "01_01.bvh"), "--max-frames", "60", "--degrade",
                  "hard", "--ddim-steps", "3", "--out", str(out), "degrade.image_width=96",
                  "degrade.image_height=72"])
    assert rc == 0
    r = json.loads((out / "bench_correct.json").read_text())
    assert (out / "bench_correct.md").read_text().startswith("# MCM benchmark")
    u, s = r["units"][0], r["summary"]
    assert len(r["units"]) == 1 and u["frames"] == 60 and u["flawed_frames"] > 0
    assert r["model"]["parameters"] == sum(np.size(x) for x in jax.tree_util.tree_leaves(params))
    oracle = s["correction"]["oracle"]
    # Oracle segments are exactly the burst frames, and the DDIM sweep regenerated every one.
    assert oracle["none"]["all"]["frames"] == u["flawed_frames"]
    assert s["ddim"]["3"]["segments"] == oracle["none"]["all"]["segments"] > 0
    assert s["ddim"]["3"]["compile_s"] >= 0 and s["ddim"]["3"]["s_per_segment_median"] > 0
    # The sweep's own count is the diffusion row: the same MPJPE.
    assert s["ddim"]["3"]["mpjpe"] == pytest.approx(oracle["diffusion"]["all"]["mpjpe"])
    for src in ("oracle", "detected"):
        rows = u["correction"][src]
        # Interpolation changes only the segment frames: outside them its error sum equals the
        # degraded clip's.
        outside = [rows[m]["whole_clip"]["mpjpe"] - rows[m]["all"]["mpjpe"]
                   for m in ("none", "interpolate")]
        assert outside[0] == pytest.approx(outside[1], rel=1e-5)
    # The in-betweener did regenerate the oracle segments.
    assert oracle["diffusion"]["all"]["mpjpe"] != pytest.approx(oracle["none"]["all"]["mpjpe"])
    det = u["detection"]["both"]
    assert det["tp"] <= min(det["flagged"], det["flawed"]) and det["flawed"] == u["flawed_frames"]
    assert sum(det[f"kind_{k}"] for k in bc.BURST_KINDS) == u["flawed_frames"]
    assert np.isfinite(s["correction"]["oracle"]["burst_free"]["all"]["mpjpe"])
    # The condition ablation of a model taking masks and keypoints: all three rows, each a
    # different regeneration of the same segments (the random network reads both signals).
    abl = [oracle[m]["all"]["mpjpe"] for m in ("diffusion", "diffusion_masks",
                                               "diffusion_keypoints", "diffusion_nocond")]
    assert len({round(v, 3) for v in abl}) == 4, abl
    # The guarded rows: the slerp fill wherever the guard refused the regenerated segment, the
    # regenerated frames where it kept them (a residual model: no cross-fade border).
    assert "oracle" in u["guard"]  # (detected: only when detection left clean frames)
    for src, g in u["guard"].items():
        rows = u["correction"][src]
        assert 0 <= g["kept"] <= g["segments"] == rows["none"]["all"]["segments"]
        if g["kept"] == 0:
            assert rows["guarded"]["all"]["mpjpe"] == pytest.approx(
                rows["interpolate"]["all"]["mpjpe"], rel=1e-6)
        elif g["kept"] == g["segments"]:
            assert rows["guarded"]["all"]["mpjpe"] == pytest.approx(
                rows["diffusion"]["all"]["mpjpe"], rel=1e-6)
