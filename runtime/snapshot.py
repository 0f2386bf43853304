"""The coordinator's snapshot: what a (re)starting process asks for (DESIGN.md §2, restart).

The coordinator declares a queryable on ``shapeform/<fleet>/coordinator/snapshot``
(:class:`SnapshotStore`). Each reply carries one message exactly as it travelled on the bus:
the payload is the message's JSON and the reply's attachment is the data key it was
published on (e.g. ``shapeform/<fleet>/agent/3/state``), so the receiver
(:func:`query_snapshot`) validates it with the same ``Inbox`` rules as live traffic. An
answer holds the last few States of each agent, the last few Gains and one coordinator
Status whose ``extra`` holds ``tick`` (the tick it works on) and, in realtime mode,
``epoch_ns`` (wall-clock start of tick 0, ns since the Unix epoch). That Status is numbered
on the snapshot key, not on ``coordinator/status``: an answer must not take a sequence
number from the published Status stream (a recorder would count it missing).
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh
from shapeform.protocols.codec import Inbox, encode
from shapeform.protocols.keys import snapshot_key
from shapeform.protocols.messages import Gains, Message, State, Status

__all__ = [
    "SNAPSHOT_ATTACHMENT_MAX",
    "Snapshot",
    "SnapshotStore",
    "query_snapshot",
    "query_messages",
    "reply_all",
]

#: Longest attachment (a data key) a snapshot reply may carry, bytes.
SNAPSHOT_ATTACHMENT_MAX = 512
_log = logging.getLogger(__name__)


@dataclass
class Snapshot:
    """What a snapshot query returned (only messages that passed the Inbox checks)."""

    states: list[State] = field(default_factory=list)
    gains: list[Gains] = field(default_factory=list)
    status: Status | None = None

    @property
    def tick(self) -> int | None:
        """The coordinator's current tick, if it said."""
        value = None if self.status is None else self.status.extra.get("tick")
        return value if isinstance(value, int) and value >= 0 else None

    @property
    def epoch_ns(self) -> int | None:
        """Realtime: wall-clock ns of tick 0, if the coordinator has fixed it."""
        value = None if self.status is None else self.status.extra.get("epoch_ns")
        return value if isinstance(value, int) and value > 0 else None

    def latest_state(self, agent: int) -> State | None:
        """Agent ``agent``'s State with the highest tick, or None."""
        own = [s for s in self.states if s.agent == agent]
        return max(own, key=lambda s: (s.tick, s.t_ns)) if own else None


def query_snapshot(
    session: zenoh.Session, inbox: Inbox, *, fleet: str, timeout: float
) -> Snapshot | None:
    """Ask the coordinator; None when nobody answered within ``timeout`` s.

    ``inbox`` should be built with ``check_order=False`` (replies repeat old ticks); what
    it refuses is counted there and skipped.
    """
    replies = query_messages(session, inbox, snapshot_key(fleet), timeout=timeout)
    if replies is None:
        return None
    snap = Snapshot()
    for _key, msg in replies:
        if isinstance(msg, State):
            snap.states.append(msg)
        elif isinstance(msg, Gains):
            snap.gains.append(msg)
        elif isinstance(msg, Status) and msg.sender == "coordinator":
            snap.status = msg
    return snap


def query_messages(
    session: zenoh.Session, inbox: Inbox, key_expr: str, *, timeout: float
) -> list[tuple[str, Message]] | None:
    """Ask every queryable on ``key_expr`` (e.g. ``agent/*/snapshot`` in consensus mode):
    ``(the answering queryable's key, message)`` of each reply that passed ``inbox``
    (``check_order=False``), or None when nobody answered."""
    answered = False
    out: list[tuple[str, Message]] = []
    # every reply shares the key: without NONE, zenoh would keep only the last one
    replies = session.get(key_expr, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        sample = reply.ok
        if sample is None:
            continue
        answered = True
        raw_key = sample.attachment.to_bytes() if sample.attachment is not None else b""
        key = raw_key[:SNAPSHOT_ATTACHMENT_MAX].decode("utf-8", errors="replace")
        msg = inbox.decode(key, sample.payload.to_bytes())
        if msg is not None:
            out.append((str(sample.key_expr), msg))
    return out if answered else None


def reply_all(query: zenoh.Query, reply_key: str, entries: list[tuple[str, bytes]]) -> None:
    """Answer ``query`` with ``entries`` (data key, payload) as the coordinator's snapshot
    does (payload = the message, attachment = its data key); never raises."""
    try:
        for key, payload in entries:
            query.reply(reply_key, payload, attachment=key.encode())
    except Exception as exc:  # a callback must never raise into zenoh
        _log.warning("snapshot answer failed: %r", exc)


class SnapshotStore:
    """Thread-safe store of the last ``keep`` States per agent and the last ``keep`` Gains,
    as received or sent, and the queryable callback that answers with them.

    ``status`` builds the (data key, payload) of the coordinator Status sent with each answer.
    """

    def __init__(
        self, fleet: str, status: Callable[[], tuple[str, bytes]], *, keep: int = 4
    ) -> None:
        self.key = snapshot_key(fleet)
        self.keep = keep
        self._status = status
        self._lock = threading.Lock()
        self._states: dict[int, dict[int, tuple[str, bytes]]] = {}
        self._gains: deque[tuple[str, Message]] = deque(maxlen=keep)

    def add_state(self, agent: int, tick: int, key: str, payload: bytes) -> None:
        with self._lock:
            by_tick = self._states.setdefault(agent, {})
            by_tick[tick] = (key, payload)
            for old in sorted(by_tick)[: -self.keep]:
                del by_tick[old]

    def add_gains(self, key: str, msg: Message) -> None:
        """Keep a sent Gains (encoded only when a snapshot is asked for)."""
        with self._lock:
            self._gains.append((key, msg))

    def entries(self) -> list[tuple[str, bytes]]:
        """Everything an answer carries: States (by agent, tick), Gains, then the Status."""
        with self._lock:
            out = [kp for a in sorted(self._states) for _, kp in sorted(self._states[a].items())]
            gains = list(self._gains)
        out.extend((key, encode(msg)) for key, msg in gains)
        out.append(self._status())
        return out

    def __call__(self, query: zenoh.Query) -> None:
        """The queryable callback (zenoh thread): never raises."""
        try:
            for key, payload in self.entries():
                query.reply(self.key, payload, attachment=key.encode())
        except Exception as exc:  # a callback must never raise into zenoh
            _log.warning("coordinator: snapshot answer failed: %r", exc)

    def declare(self, session: zenoh.Session) -> zenoh.Queryable[None]:
        """Declare the queryable ``shapeform/<fleet>/coordinator/snapshot`` on ``session``."""
        return session.declare_queryable(self.key, self)
