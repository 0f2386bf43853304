"""runtime.lifecycle: SIGTERM/SIGINT request a stop on a StopFlag (with its reason),
without taking a lock in the handler; the previous handlers come back afterwards; a second
signal interrupts only when asked; off the main thread it is a no-op. Real signals sent to
this process. No fixed wall-clock bound: a set flag is seen without waiting, and a signal
during a wait within one poll slice plus what a ``LatencyProbe`` saw this process delayed
meanwhile (tests/latency.py)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from shapeform.runtime.lifecycle import SIGNAL_POLL_S, StopFlag, stop_on_signals

from tests.latency import LatencyProbe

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


def test_a_given_flag_is_set_with_the_first_reason() -> None:
    flag = StopFlag()
    with stop_on_signals(flag) as got:
        assert got is flag
        os.kill(os.getpid(), signal.SIGTERM)
        assert flag.wait(WAIT_S) and flag.reason == "SIGTERM"
        os.kill(os.getpid(), signal.SIGINT)  # a second one only keeps the first reason
        assert flag.reason == "SIGTERM" and flag.signal == signal.SIGTERM


def test_a_signal_inside_event_wait_does_not_deadlock() -> None:
    """The hang the campaign caught (docs/RELIABILITY.md): Python ran the handler in the main
    thread inside ``Event.wait`` while that still held the Event's lock (threading.py,
    Condition.wait before it releases the lock), and ``Event.set`` in the handler blocked on
    that lock for good; the agent ignored SIGTERM until its SIGKILL. Deterministic here:
    hold that lock and run the installed handler."""
    with stop_on_signals() as stop:
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        returned = threading.Event()

        def inside_wait() -> None:
            with stop._event._cond:  # what Event.wait holds at that moment
                handler(signal.SIGTERM, None)
            returned.set()

        threading.Thread(target=inside_wait, daemon=True).start()
        assert returned.wait(WAIT_S), "the handler blocked on the lock of the wait it interrupted"
        assert stop.is_set() and stop.reason == "SIGTERM"
        assert stop.wait(0)  # a waiter sees it at once, without waiting


def test_a_signal_during_a_long_wait_is_seen_within_a_poll_slice() -> None:
    sent: list[float] = []

    def send() -> None:
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGTERM)

    with LatencyProbe() as probe, stop_on_signals() as stop:
        threading.Timer(0.2, send).start()
        assert stop.wait(WAIT_S)
        seen = time.monotonic()
        assert seen - sent[0] <= SIGNAL_POLL_S + 0.05 + probe.slack(), (
            seen - sent[0],
            probe.max_late(),
        )


def test_a_second_signal_interrupts_when_asked() -> None:
    with (
        pytest.raises(KeyboardInterrupt, match="second stop signal"),
        stop_on_signals(second_interrupts=True) as stop,
    ):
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
