"""A test's own Zenoh client: records the fleet's messages with their arrival time."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from shapeform.protocols.codec import Inbox
from shapeform.protocols.messages import Message
from shapeform.runtime.bus import Received, Receiver, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario

__all__ = ["Tapped", "BusTap", "bus_tap"]


@dataclass(frozen=True)
class Tapped:
    t: float  # s, time.monotonic() on arrival
    key: str
    msg: Message


class BusTap:
    """Every accepted message on the subscribed keys (Inbox without order checks)."""

    def __init__(self, scenario: Scenario, *, fleet: str) -> None:
        self.inbox = Inbox(fleet, scenario.hash, n_agents=scenario.n, check_order=False)
        self.fleet = fleet
        self._lock = threading.Lock()
        self.seen: list[Tapped] = []

    def __call__(self, rx: Received) -> None:
        with self._lock:
            self.seen.append(Tapped(time.monotonic(), rx.key, rx.msg))

    def of(self, msg_type: type[Message], *, key_part: str = "") -> list[Tapped]:
        with self._lock:
            return [s for s in self.seen if isinstance(s.msg, msg_type) and key_part in s.key]


@contextmanager
def bus_tap(
    endpoint: str, scenario: Scenario, *, fleet: str, keys: tuple[str, ...]
) -> Iterator[tuple[BusTap, object]]:
    """Open a client session on ``endpoint`` (retrying while the router starts) and
    subscribe ``keys`` (suffixes under ``shapeform/<fleet>/``); yields (tap, session)."""
    tap = BusTap(scenario, fleet=fleet)
    with open_session(BusConfig(mode="client", connect=(endpoint,)), retry_s=30.0) as session:
        subs = [
            session.declare_subscriber(f"shapeform/{fleet}/{k}", Receiver(tap.inbox, tap))
            for k in keys
        ]
        try:
            yield tap, session
        finally:
            for sub in subs:
                sub.undeclare()
