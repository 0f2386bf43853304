"""Zenoh session helpers (DESIGN.md §2), zenoh used plainly.

* :func:`open_session` — a ``with`` block that always closes the session (its
  :class:`~runtime.config.BusConfig`: mode, endpoints, auth, ACL, is in ``runtime.config``).
* :class:`Publisher` — one declared zenoh publisher per key, one encoder.
* :class:`Receiver` — a subscriber callback (``session.declare_subscriber(key, receiver)``)
  that decodes with an :class:`~protocols.codec.Inbox` and never raises or blocks.
* :func:`declare_liveliness`, :func:`watch_liveliness`, :func:`alive_senders` — presence.

Credentials and the ACL live in ``runtime.security``; ``BusConfig`` is imported from
``runtime.config`` only (this module re-exports nothing).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import NamedTuple

import zenoh
from shapeform.protocols.codec import Inbox, encode
from shapeform.protocols.keys import alive_key, alive_wildcard, parse_alive_key
from shapeform.protocols.messages import Message, schema_name
from shapeform.runtime.config import BusConfig
from shapeform.runtime.errors import BusOpenError

__all__ = [
    "DROP_REASONS",
    "open_session",
    "Publisher",
    "Received",
    "Receiver",
    "declare_liveliness",
    "watch_liveliness",
    "alive_senders",
]

#: Reasons a :class:`Receiver` counts in its inbox besides ``codec.REJECT_REASONS``.
DROP_REASONS = ("delete", "queue-full", "handler-error")
_log = logging.getLogger(__name__)
_PUT = zenoh.SampleKind.PUT


@contextmanager
def open_session(cfg: BusConfig, *, retry_s: float = 0.0) -> Iterator[zenoh.Session]:
    """``with open_session(cfg) as session:`` — retries ``zenoh.open`` for ``retry_s`` s.

    Raises BusOpenError when no session can be opened (router down, wrong or missing
    credentials: zenoh reports both the same way). The session is closed on exit.
    """
    zcfg = cfg.to_zenoh_config()
    deadline = time.monotonic() + max(0.0, retry_s)
    while True:
        try:
            session = zenoh.open(zcfg)
            break
        except zenoh.ZError as exc:
            if time.monotonic() >= deadline:
                raise BusOpenError(
                    f"cannot open a session ({cfg.describe()}): {exc}; check that the router "
                    "runs and that user/password are right"
                ) from None
            time.sleep(0.2)
            zcfg = cfg.to_zenoh_config()  # zenoh.open consumes the config
    try:
        yield session
    finally:
        session.close()


class Publisher:
    """Publishes messages: one declared zenoh publisher per key, JSON with schema name.

    ``block=True`` (default) uses congestion control BLOCK so lockstep never loses a
    message to a full queue. ``express=True`` sends each message at once instead of
    batching: on one machine a State -> Gains -> Command round trip through a router took
    ~75 us per hop pair instead of ~250 us (300-byte payloads). Use as a ``with`` block, or
    call :meth:`close`.
    """

    def __init__(
        self,
        session: zenoh.Session,
        *,
        block: bool = True,
        express: bool = False,
        local: Callable[[str, Message, bytes], None] | None = None,
    ) -> None:
        self._session = session
        self._congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._express = express
        self._local = local
        self._publishers: dict[str, zenoh.Publisher] = {}

    def put(self, key: str, msg: Message) -> None:
        """Encode (validated, see ``codec.encode``) and publish ``msg`` on ``key``; with
        ``local``, then also ``local(key, msg, payload)`` on this thread (hosted runs hand
        each other their messages in-process: ``runtime.process.SharedReceive``)."""
        payload = encode(msg)
        publisher = self._publishers.get(key)
        if publisher is None:
            encoding = zenoh.Encoding.APPLICATION_JSON.with_schema(schema_name(type(msg)))
            publisher = self._session.declare_publisher(
                key, encoding=encoding, congestion_control=self._congestion, express=self._express
            )
            self._publishers[key] = publisher
        publisher.put(payload)
        if self._local is not None:
            self._local(key, msg, payload)

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()

    def __enter__(self) -> Publisher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class Received(NamedTuple):
    """One accepted message: its key, the decoded message, the raw payload, receive time."""

    key: str
    msg: Message
    payload: bytes
    rx_ns: int  # receiver wall-clock time, ns since the Unix epoch


class Receiver:
    """A zenoh subscriber callback: decode with ``inbox``, then queue or hand over.

    Never raises and never blocks. Without ``handler`` accepted messages go to
    :attr:`queue` (bounded; when full the message is dropped and counted "queue-full").
    With ``handler`` it is called in zenoh's thread (keep it short); its exceptions are
    counted "handler-error". DELETE samples are counted "delete". All counts land in
    ``inbox.counts()``.
    """

    def __init__(
        self,
        inbox: Inbox,
        handler: Callable[[Received], None] | None = None,
        *,
        maxsize: int = 10_000,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.inbox = inbox
        self.handler = handler
        self.queue: queue.Queue[Received] = queue.Queue(maxsize=maxsize)
        self._clock_ns = clock_ns

    def __call__(self, sample: zenoh.Sample) -> None:
        key = "?"
        try:
            key = str(sample.key_expr)
            if sample.kind != _PUT:
                self.inbox.note("delete", key=key)
                return
            payload = sample.payload.to_bytes()
            msg = self.inbox.decode(key, payload)
            if msg is None:
                return
            item = Received(key, msg, payload, int(self._clock_ns()))
            if self.handler is None:
                self.queue.put_nowait(item)
            else:
                self.handler(item)
        except queue.Full:
            self.inbox.note("queue-full", key=key)
        except Exception as exc:  # a callback must never raise into zenoh
            self.inbox.note("handler-error", key=key, detail=repr(exc))

    def get(self, *, timeout: float | None = None) -> Received | None:
        """Next queued message, or None after ``timeout`` s."""
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


def declare_liveliness(session: zenoh.Session, fleet: str, sender: str) -> zenoh.LivelinessToken:
    """Declare the process's presence token ``shapeform/<fleet>/alive/<sender>``.

    Keep the returned token referenced (or use it as a ``with`` block) for as long as
    the process is present: zenoh withdraws a token as soon as it is garbage collected
    (checked with 1.10.2), and when its session closes.
    """
    return session.liveliness().declare_token(alive_key(fleet, sender))


def watch_liveliness(
    session: zenoh.Session,
    fleet: str,
    on_change: Callable[[str, bool], None],
    *,
    history: bool = True,
) -> zenoh.Subscriber[None]:
    """Call ``on_change(sender, alive)`` as tokens appear (True) and vanish (False).

    With ``history`` the tokens already present are reported first. Only transitions are
    reported: zenoh 1.10.2 may deliver a token twice when it is declared while the
    subscriber's history query runs (seen on a real router), and repeats are dropped here.
    ``on_change`` runs in zenoh's thread; its exceptions are logged, never raised.
    """
    alive: set[str] = set()
    lock = threading.RLock()

    def callback(sample: zenoh.Sample) -> None:
        try:
            _, sender = parse_alive_key(str(sample.key_expr))
            present = sample.kind == zenoh.SampleKind.PUT
            with lock:
                if (sender in alive) == present:
                    return
                (alive.add if present else alive.discard)(sender)
                on_change(sender, present)
        except Exception as exc:  # never raise into zenoh
            _log.warning("liveliness callback on %s failed: %r", sample.key_expr, exc)

    return session.liveliness().declare_subscriber(alive_wildcard(fleet), callback, history=history)


def alive_senders(session: zenoh.Session, fleet: str, *, timeout: float = 2.0) -> set[str]:
    """Senders whose liveliness token is present now (a liveliness query).

    A token a liveliness subscriber has just reported may take a moment to show here, and
    under heavy load a query was seen to come back empty (zenoh 1.10.2): for presence,
    prefer :func:`watch_liveliness`; treat an empty answer as "unknown", retry.
    """
    senders: set[str] = set()
    for reply in session.liveliness().get(alive_wildcard(fleet), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            senders.add(parse_alive_key(str(reply.ok.key_expr))[1])
        except ValueError:
            continue
    return senders
