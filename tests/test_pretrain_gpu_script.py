"""experiments/pretrain_gpu.py: the time kept for the final export and evaluation before a call's
deadline follows what this run's newest evaluation took (the final one reuses its program), with a
floor; the flag's value only holds until one has been timed."""

import importlib.util
import pathlib
import sys

import pytest

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "pretrain_gpu.py"


@pytest.fixture(scope="module")
def pg():
    spec = importlib.util.spec_from_file_location("pretrain_gpu", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_final_reserve(pg):
    assert pg.final_reserve(90.0, []) == 90.0          # nothing timed yet: the flag's reserve
    assert pg.final_reserve(90.0, [28.1, 6.7]) == pytest.approx(23.4)  # 2 x newest + 10
    assert pg.final_reserve(90.0, [2.0]) == 20.0       # the floor
    assert pg.final_reserve(90.0, [200.0]) == 410.0    # slow ones (a CPU): over the flag
