"""How every bus process lives and stops: the process side of the contract (DESIGN.md §2).

A stop signal only sets a flag; the process leaves its loops and closes its sessions and
files in their ``with`` blocks, so its liveliness token vanishes and an MCAP file ends
with its summary (an unclosed zenoh session hangs the interpreter). One copy, used by the
agent, coordinator, localizer, bridge, router, recorder, replay and ``up``:

* :class:`StopFlag` — a stop request (``threading.Event``-like) with its first reason, that
  a signal handler can set without taking a lock;
* :func:`stop_on_signals` — SIGTERM and SIGINT set a flag within a ``with`` block;
* :class:`Clocks` and :func:`sleep_until` — injected clocks (monotonic s for timeouts,
  wall-clock ns for headers and the realtime tick grid);
* :class:`Presence` — who is alive, from the liveliness tokens ``shapeform/<fleet>/alive/*``.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType
from typing import Any

import zenoh
from shapeform.runtime.bus import watch_liveliness

__all__ = [
    "DUMP_SIGNAL",
    "Clocks",
    "StopFlag",
    "sleep_until",
    "stop_on_signals",
    "Presence",
    "DEFAULT_SIGNALS",
    "SIGNAL_POLL_S",
]

DEFAULT_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGINT)


@dataclass(frozen=True)
class Clocks:
    """``monotonic()`` s for timeouts and ``wall_ns()`` ns since the Unix epoch."""

    monotonic: Callable[[], float] = time.monotonic
    wall_ns: Callable[[], int] = time.time_ns


#: Every shapeform process writes the Python stack of each of its threads to stderr on this
#: signal (faulthandler, armed by ``shapeform.cli``: works while the main thread is blocked
#: in C code) and goes on. ``up`` sends it to a child that ignored SIGTERM for the grace
#: period, before SIGKILL.
DUMP_SIGNAL = signal.SIGUSR1

#: Longest a waiter takes to see a stop requested by a signal (:meth:`StopFlag.request`).
SIGNAL_POLL_S = 0.05


class StopFlag:
    """A stop request with the first reason given; ``signal`` is the stop signal, None
    when stopped otherwise.

    A signal handler must take no lock: Python runs it in the main thread between two
    bytecodes, possibly inside ``threading.Event.wait`` while that holds the Event's own
    lock, and ``Event.set`` there deadlocks (seen: an agent that ignored SIGTERM until its
    SIGKILL, its stack in ``Event.set`` under ``Event.wait``; docs/RELIABILITY.md). So
    handlers call :meth:`request`, which only writes attributes; :meth:`wait` sleeps on the
    event in slices of SIGNAL_POLL_S and sees the request within one slice. Threads call
    :meth:`set`, which also wakes the waiters at once.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self._requested = False  # written by signal handlers, read by waiters
        self.reason: str | None = None
        self.signal: signal.Signals | None = None

    def request(self, reason: str, *, signum: signal.Signals | None = None) -> None:
        """Lock-free stop request (for signal handlers)."""
        if self.reason is None:
            self.reason = reason
        if self.signal is None and signum is not None:
            self.signal = signum
        self._requested = True

    def set(self, reason: str = "stop requested") -> None:
        """Stop request from a thread (not from a signal handler: see the class)."""
        self.request(reason)
        self._event.set()

    def is_set(self) -> bool:
        return self._requested or self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep up to ``timeout`` s (None: until set); True as soon as a stop was requested."""
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while not self.is_set():
            left = (
                SIGNAL_POLL_S
                if deadline is None
                else min(SIGNAL_POLL_S, deadline - time.monotonic())
            )
            if left <= 0:
                return False
            self._event.wait(left)
        return True


def sleep_until(clocks: Clocks, stop: StopFlag, t_ns: int) -> bool:
    """Sleep until wall-clock ``t_ns`` (ns since the epoch); False when a stop came first."""
    while True:
        left = (t_ns - clocks.wall_ns()) / 1e9
        if left <= 0:
            return not stop.is_set()
        if stop.wait(min(left, 0.1)):
            return False


@contextmanager
def stop_on_signals(
    stop: StopFlag | None = None,
    *,
    signals: Sequence[signal.Signals] = DEFAULT_SIGNALS,
    second_interrupts: bool = False,
) -> Iterator[StopFlag]:
    """Within the block the ``signals`` request a stop on ``stop`` (a new StopFlag when
    None, yielded), lock-free (:meth:`StopFlag.request`); the previous handlers come back
    on exit. Off the main thread (a process run inside a test) Python cannot take signals:
    then a no-op. With ``second_interrupts`` a second signal raises KeyboardInterrupt, so a
    stuck shutdown can still be interrupted (the recorder's file is then cut, as after a kill)."""
    flag = StopFlag() if stop is None else stop
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, _frame: FrameType | None) -> None:
            sig = signal.Signals(signum)
            if second_interrupts and flag.is_set():
                raise KeyboardInterrupt(f"second stop signal ({sig.name})")
            flag.request(sig.name, signum=sig)

        for signum in signals:
            previous[signum] = signal.signal(signum, on_signal)
    try:
        yield flag
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


class Presence:
    """The set of alive senders of a fleet, kept current by a liveliness subscriber.

    Use as a ``with`` block (it undeclares its subscriber on exit).
    """

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._sub = watch_liveliness(session, fleet, self._changed, history=True)

    def _changed(self, sender: str, alive: bool) -> None:
        with self._cond:
            if alive:
                self._alive.add(sender)
            else:
                self._alive.discard(sender)
            self._cond.notify_all()

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def is_alive(self, sender: str) -> bool:
        with self._cond:
            return sender in self._alive

    def wait_for(
        self, senders: Iterable[str], *, stop: StopFlag, timeout: float | None = None
    ) -> set[str]:
        """Block until every sender is alive (or stop / ``timeout``); returns those still
        missing."""
        wanted = set(senders)
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not stop.is_set():
                missing = wanted - self._alive
                if not missing:
                    return set()
                left = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
                if left <= 0:
                    return missing
                self._cond.wait(left)
            return wanted - self._alive

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> Presence:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
