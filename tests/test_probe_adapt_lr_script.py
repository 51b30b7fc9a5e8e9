"""experiments/probe_adapt_lr.py: its clip names and refusals (the adaptation itself is
test_adapt's)."""

import pytest
from experiment_scripts import load_script


@pytest.fixture(scope="module")
def probe():
    return load_script("probe_adapt_lr")


def test_short_names_are_the_shipped_clips_and_paths_pass_through(probe, tmp_path):
    assert probe.clip_path("kick").name == "humanoid3d_kick.txt"
    assert probe.clip_path("kick").exists()
    assert probe.clip_path("01_01").name == "01_01.bvh"
    own = tmp_path / "mine.npz"
    own.write_bytes(b"")
    assert probe.clip_path(str(own)) == own
    with pytest.raises(SystemExit, match="no motion file 'kickflip'"):
        probe.clip_path("kickflip")


def test_a_rate_that_is_not_a_positive_number_is_refused_before_anything_runs(probe, tmp_path):
    out = tmp_path / "probe.json"
    with pytest.raises(SystemExit, match="--lrs must be > 0"):
        probe.main(["--clips", "kick", "--lrs", "1e-5,0", "--out", str(out)])
    with pytest.raises(SystemExit, match="comma-separated numbers, got 1e-5;3e-5"):
        probe.main(["--clips", "kick", "--lrs", "1e-5;3e-5", "--out", str(out)])
    assert not out.exists()
