"""Process plumbing shared by every bus process (agent, coordinator, later the localizer).

* :class:`StopFlag` — set by SIGTERM/SIGINT so that the process leaves its loops and
  closes its sessions in their ``with`` blocks (DESIGN.md §2: an unclosed session hangs).
* :class:`Presence` — who is alive, from the liveliness tokens ``shapeform/<fleet>/alive/*``.
* :class:`Clocks` — the injected clocks: monotonic seconds for timeouts, wall-clock ns
  for headers and the realtime tick grid.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType
from typing import Any

import zenoh

from protocols.bus import watch_liveliness

__all__ = ["Clocks", "StopFlag", "sleep_until", "Presence", "stop_on_signals"]


@dataclass(frozen=True)
class Clocks:
    """``monotonic()`` s for timeouts and ``wall_ns()`` ns since the Unix epoch."""

    monotonic: Callable[[], float] = time.monotonic
    wall_ns: Callable[[], int] = time.time_ns


class StopFlag:
    """A stop request: a threading.Event with the first reason given (safe in signal handlers)."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason: str | None = None

    def set(self, reason: str = "stop requested") -> None:
        if self.reason is None:
            self.reason = reason
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s; True as soon as a stop was requested."""
        return self._event.wait(max(0.0, timeout))


def sleep_until(clocks: Clocks, stop: StopFlag, t_ns: int) -> bool:
    """Sleep until wall-clock ``t_ns`` (ns since the epoch); False when a stop came first."""
    while True:
        left = (t_ns - clocks.wall_ns()) / 1e9
        if left <= 0:
            return not stop.is_set()
        if stop.wait(min(left, 0.1)):
            return False


@contextmanager
def stop_on_signals(stop: StopFlag) -> Iterator[StopFlag]:
    """Within the block SIGTERM and SIGINT set ``stop`` (main thread only; else a no-op)."""
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, _frame: FrameType | None) -> None:
            stop.set(signal.Signals(signum).name)

        for signum in (signal.SIGTERM, signal.SIGINT):
            previous[signum] = signal.signal(signum, on_signal)
    try:
        yield stop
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
