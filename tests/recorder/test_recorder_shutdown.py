"""SIGINT/SIGTERM set the stop flag; the previous handlers come back afterwards."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from recorder import stop_on_signals

WAIT_S = 5.0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_sets_the_flag_and_handlers_are_restored(signum):
    before = signal.getsignal(signum)
    with stop_on_signals() as stop:
        assert not stop.is_set()
        os.kill(os.getpid(), signum)
        assert stop.wait(WAIT_S)
        assert stop.signal == signum
    assert signal.getsignal(signum) is before


def test_a_second_signal_interrupts():
    with pytest.raises(KeyboardInterrupt, match="second stop signal"), stop_on_signals() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(WAIT_S)
        os.kill(os.getpid(), signal.SIGTERM)
        stop.wait(WAIT_S)  # the handler raises here


def test_must_run_in_the_main_thread():
    errors = []

    def enter():
        try:
            with stop_on_signals():
                pass
        except RuntimeError as exc:
            errors.append(str(exc))

    t = threading.Thread(target=enter)
    t.start()
    t.join(WAIT_S)
    assert errors == ["stop_on_signals() must be entered in the main thread"]
