"""GracefulStop: the first SIGINT/SIGTERM only sets the flag, a second Ctrl-C aborts, and the
previous handlers come back afterwards."""

import os
import signal

import pytest

from mjxrestore.stopping import GracefulStop


def test_first_signal_sets_the_flag_and_handlers_are_restored(capsys):
    before = {s: signal.getsignal(s) for s in GracefulStop.SIGNALS}
    with GracefulStop("test run") as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested
    assert "SIGTERM: stopping test run" in capsys.readouterr().err
    assert {s: signal.getsignal(s) for s in GracefulStop.SIGNALS} == before


def test_second_ctrl_c_aborts_at_once():
    with pytest.raises(KeyboardInterrupt):
        with GracefulStop() as stop:
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.requested
            os.kill(os.getpid(), signal.SIGINT)
            pytest.fail("the second SIGINT did not interrupt")
