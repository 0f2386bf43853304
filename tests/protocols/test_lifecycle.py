"""protocols.lifecycle: SIGTERM/SIGINT set the stop flag (a StopFlag with its reason, or a
threading.Event); the previous handlers come back afterwards; a second signal interrupts
only when asked; off the main thread it is a no-op. Real signals sent to this process."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from protocols.lifecycle import StopFlag, stop_on_signals

WAIT_S = 5.0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_sets_the_flag_and_handlers_are_restored(signum: signal.Signals) -> None:
    before = signal.getsignal(signum)
    with stop_on_signals() as stop:
        assert isinstance(stop, StopFlag) and not stop.is_set()
        os.kill(os.getpid(), signum)
        assert stop.wait(WAIT_S)
        assert stop.signal == signum and stop.reason == signum.name
    assert signal.getsignal(signum) is before


def test_a_given_flag_or_event_is_set() -> None:
    flag = StopFlag()
    with stop_on_signals(flag) as got:
        assert got is flag
        os.kill(os.getpid(), signal.SIGTERM)
        assert flag.wait(WAIT_S) and flag.reason == "SIGTERM"
        os.kill(os.getpid(), signal.SIGTERM)  # a second one only keeps the first reason
        assert flag.reason == "SIGTERM"
    event = threading.Event()
    with stop_on_signals(event) as got:
        assert got is event
        os.kill(os.getpid(), signal.SIGINT)
        assert event.wait(WAIT_S)


def test_a_second_signal_interrupts_when_asked() -> None:
    with pytest.raises(KeyboardInterrupt, match="second stop signal"), \
            stop_on_signals(second_interrupts=True) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(WAIT_S)
        os.kill(os.getpid(), signal.SIGTERM)
        stop.wait(WAIT_S)  # the handler raises here


def test_off_the_main_thread_it_installs_nothing() -> None:
    before = signal.getsignal(signal.SIGTERM)
    seen = []

    def enter() -> None:
        with stop_on_signals() as stop:
            seen.append((signal.getsignal(signal.SIGTERM), stop.is_set()))

    t = threading.Thread(target=enter)
    t.start()
    t.join(WAIT_S)
    assert seen == [(before, False)]


def test_stop_flag_wait_times_out_and_keeps_the_first_reason() -> None:
    flag = StopFlag()
    assert flag.wait(0.01) is False and flag.wait(-1) is False
    flag.set("first")
    flag.set("second")
    assert flag.wait(None) and flag.reason == "first" and flag.signal is None
