"""experiments/bench_train.py's scale parts: the library of N hours built from the shipped clips,
its padded-layout size, and the timed library reads."""

import math

import numpy as np
import pytest
from experiment_scripts import load_script
from test_library import FRAME_BYTES, smooth_clip

from mjxrestore.motion.library import build_library


@pytest.fixture(scope="module")
def bt():
    return load_script("bench_train")


def test_scaled_clips_reach_the_hours_with_real_speeds(bt):
    base = [smooth_clip(61, 0), smooth_clip(91, 1)]  # 2 s and 3 s at 30 fps
    clips = bt.scaled_clips(base, 0.01)  # 36 s: about 7 rounds of the two
    total = sum(c.duration for c in clips)
    assert 36.0 <= total < 36.0 + 3.0 / 0.8
    assert len({c.name for c in clips}) == len(clips)
    for i, c in enumerate(clips):
        src = base[i % 2]
        assert src.duration / 1.25 - 0.1 <= c.duration <= src.duration / 0.8 + 0.1
        # A turn about z and a move on the floor: heights (and so contacts) stay the source's.
        np.testing.assert_allclose(np.sort(c.root_pos[:, 2])[[0, -1]],
                                   np.sort(src.root_pos[:, 2])[[0, -1]], atol=2e-3)
    again = bt.scaled_clips(base, 0.01)
    np.testing.assert_array_equal(again[5].root_pos, clips[5].root_pos)  # deterministic


def test_padded_layout_bytes_and_sampling_cost(bt):
    lib = build_library([smooth_clip(30, 0), smooth_clip(200, 1)], bucket=32)
    assert bt.padded_layout_bytes(lib) == 2 * 224 * FRAME_BYTES + 3 * 4 * 2
    assert lib.nbytes == 256 * FRAME_BYTES + 3 * 4 * 2
    s = bt.sampling_cost(lib, num_envs=8, reads=3, dt=1 / 30, steps=2, repeats=1)
    assert math.isfinite(s) and s > 0
