"""How every bus process lives and stops: the process side of the contract (DESIGN.md §2).

A stop signal only sets a flag; the process leaves its loops and closes its sessions and
files in their ``with`` blocks, so its liveliness token vanishes and an MCAP file ends
with its summary (an unclosed zenoh session hangs the interpreter). One copy, used by the
agent, coordinator, localizer, bridge, router, recorder, replay and ``up``:

* :class:`StopFlag` — a stop request (``threading.Event``-like) with its first reason;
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
from typing import Any, TypeVar

import zenoh

from protocols.bus import watch_liveliness

__all__ = ["Clocks", "StopFlag", "sleep_until", "stop_on_signals", "Presence", "DEFAULT_SIGNALS"]

DEFAULT_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGINT)


@dataclass(frozen=True)
class Clocks:
    """``monotonic()`` s for timeouts and ``wall_ns()`` ns since the Unix epoch."""

    monotonic: Callable[[], float] = time.monotonic
    wall_ns: Callable[[], int] = time.time_ns


class StopFlag:
    """A stop request: a threading.Event with the first reason given (safe in signal
    handlers). ``signal`` is the stop signal, None when stopped otherwise."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason: str | None = None
        self.signal: signal.Signals | None = None

    def set(self, reason: str = "stop requested") -> None:
        if self.reason is None:
            self.reason = reason
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep up to ``timeout`` s (None: until set); True as soon as a stop was requested."""
        return self._event.wait(None if timeout is None else max(0.0, timeout))


def sleep_until(clocks: Clocks, stop: StopFlag, t_ns: int) -> bool:
    """Sleep until wall-clock ``t_ns`` (ns since the epoch); False when a stop came first."""
    while True:
        left = (t_ns - clocks.wall_ns()) / 1e9
        if left <= 0:
            return not stop.is_set()
        if stop.wait(min(left, 0.1)):
            return False


_Flag = TypeVar("_Flag", StopFlag, threading.Event)


@contextmanager
def stop_on_signals(stop: _Flag | None = None, *, signals: Sequence[signal.Signals] = DEFAULT_SIGNALS,
                    second_interrupts: bool = False) -> Iterator[_Flag | StopFlag]:
    """Within the block the ``signals`` set ``stop`` (a new StopFlag when None, yielded);
    the previous handlers come back on exit. Off the main thread (a process run inside a
    test) Python cannot take signals: then a no-op. With ``second_interrupts`` a second
    signal raises KeyboardInterrupt, so a stuck shutdown can still be interrupted (the
    recorder's file is then cut, as after a kill)."""
    flag: Any = StopFlag() if stop is None else stop
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, _frame: FrameType | None) -> None:
            sig = signal.Signals(signum)
            if second_interrupts and flag.is_set():
                raise KeyboardInterrupt(f"second stop signal ({sig.name})")
            if isinstance(flag, StopFlag):
                if flag.signal is None:
                    flag.signal = sig
                flag.set(sig.name)
            else:
                flag.set()

        for signum in signals:
            previous[signum] = signal.signal(signum, on_signal)
    try:
        yield flag
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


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

    def wait_for(self, senders: Iterable[str], *, stop: StopFlag, timeout: float | None = None) -> set[str]:
        """Block until every sender is alive (or stop / ``timeout``); returns those still missing."""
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
