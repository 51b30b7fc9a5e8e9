"""experiments/bench_adapt.py --merge: one table from several GPU calls' JSON (a call's time limit
splits the clip list and the rows), checked on the committed session-25/26 runs; and its errors on
a bad file and on runs of different degradations."""

import json
import pathlib

import pytest
from experiment_scripts import load_script

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
RUN_A = RESULTS / "bench_adapt_h100_2026-12-22_s25a.json"  # backflip: rows none, +tta only
RUN_B = RESULTS / "bench_adapt_h100_2026-12-22_s25b.json"  # backflip again with every row
RUN_PTM = RESULTS / "bench_adapt_h100_2026-12-22_s26_ptm2.json"  # spin, kick: ptm-ret, ptm-rf


@pytest.fixture(scope="module")
def ba():
    return load_script("bench_adapt")


def test_merge_takes_the_union_of_rows_and_recounts(ba, tmp_path):
    rows = ["none", "+tta", "+rr"]
    merged = ba.merge([str(RUN_A), str(RUN_B)], rows, str(tmp_path))
    runs = [json.loads(p.read_text()) for p in (RUN_A, RUN_B)]
    names = {r["clip"] for run in runs for r in run["clips"]}
    assert sorted(r["clip"] for r in merged["clips"]) == sorted(names)  # each clip once
    flip = next(r for r in merged["clips"] if r["clip"] == "humanoid3d_backflip")
    assert set(flip["rows"]) == set(rows)  # run A's two rows and run B's three
    b_flip = next(r for r in runs[1]["clips"] if r["clip"] == "humanoid3d_backflip")
    assert flip["rows"]["+rr"]["tracking"] == b_flip["rows"]["+rr"]["tracking"]
    # The summary is recomputed over the merged clips that have every row.
    full = [r for r in merged["clips"] if all(n in r["rows"] for n in rows)]
    s = merged["summary"]
    assert s["clips_complete"] == len(full) == 11
    want = sum(r["rows"]["+rr"]["tracking"]["success"] for r in full) / len(full)
    assert s["ablation"]["+rr"]["success_rate"] == pytest.approx(want)
    assert 0.0 < want < 1.0  # cartwheel and roll fail, the get-ups succeed
    assert set(s["time_to_success"]["failed_clips"]) == {"humanoid3d_cartwheel",
                                                         "humanoid3d_roll"}
    written = json.loads((tmp_path / "bench_adapt.json").read_text())
    assert [x["file"] for x in written["meta"]["merged_from"]] == [str(RUN_A), str(RUN_B)]
    assert "| humanoid3d_spinkick | 39 |" in (tmp_path / "bench_adapt.md").read_text()


def test_merge_joins_rows_of_one_clip_from_different_calls(ba, tmp_path):
    """Session 26 ran the leave-one-out rows of the spin and the kick in a call of their own."""
    rows = ["none", "+tta", "+rr", "ptm-ret", "ptm-rf"]
    merged = ba.merge([str(RUN_A), str(RUN_PTM)], rows, str(tmp_path))
    ptm = {r["clip"]: r for r in json.loads(RUN_PTM.read_text())["clips"]}
    a = {r["clip"]: r for r in json.loads(RUN_A.read_text())["clips"]}
    spin = next(r for r in merged["clips"] if r["clip"] == "humanoid3d_spin")
    assert set(spin["rows"]) == set(rows)
    assert spin["rows"]["ptm-rf"] == ptm["humanoid3d_spin"]["rows"]["ptm-rf"]
    assert spin["rows"]["+rr"] == a["humanoid3d_spin"]["rows"]["+rr"]
    assert merged["summary"]["clips_complete"] == 1  # the kick is not in run A
    kick = next(r for r in merged["clips"] if r["clip"] == "humanoid3d_kick")
    assert set(kick["rows"]) == {"ptm-ret", "ptm-rf"}


def test_merge_refuses_runs_of_different_degradations(ba, tmp_path):
    run = json.loads(RUN_PTM.read_text())
    for rec in run["clips"]:
        rec["flawed_share"] = 0.5
    other = tmp_path / "hard.json"
    other.write_text(json.dumps(run))
    with pytest.raises(SystemExit, match="humanoid3d_spin .133 frames. was degraded differently"):
        ba.merge([str(RUN_A), str(other)], ["none"], str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_merge_names_a_file_that_is_not_a_run(ba, tmp_path):
    bad = tmp_path / "bench_env.json"
    bad.write_text(json.dumps([{"impl": "jax"}]))
    with pytest.raises(SystemExit, match="bench_env.json: not a bench_adapt.json"):
        ba.merge([str(RUN_A), str(bad)], ["none"], str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()  # nothing written
