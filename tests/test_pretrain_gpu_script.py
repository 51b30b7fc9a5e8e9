"""experiments/pretrain_gpu.py: the time kept for the final export and evaluation before a call's
deadline follows what this run's newest evaluation took (the final one reuses its program), with a
floor; the flag's value only holds until one has been timed."""

import pytest
from experiment_scripts import load_script


@pytest.fixture(scope="module")
def pg():
    return load_script("pretrain_gpu")


def test_final_reserve(pg):
    assert pg.final_reserve(90.0, []) == 90.0          # nothing timed yet: the flag's reserve
    assert pg.final_reserve(90.0, [28.1, 6.7]) == pytest.approx(23.4)  # 2 x newest + 10
    assert pg.final_reserve(90.0, [2.0]) == 20.0       # the floor
    assert pg.final_reserve(90.0, [200.0]) == 410.0    # slow ones (a CPU): over the flag
