"""The one process skeleton, its bus side (DESIGN.md §2; docs/RUNTIME.md).

Every bus process is a *core* (what it knows and decides, no I/O: ``agent.core``,
``coordinator.core``, the localizer's grouper and fusion, ...) driven by one skeleton:

* :class:`BusClient` (here) — the bus side every process shares, readers included (the
  recorder and the live view, which may send nothing): the session, its ``Inbox``
  (decode-and-validate), subscriptions undeclared on close, the liveliness token (declared
  last, by :meth:`BusClient.go_live`) and the lifecycle (``run``, ``release``, ``close``);
* :class:`BusProcess` — a BusClient that publishes: its ``Stamper`` (headers), one
  ``Publisher``, the Status with its reject counters (at least every ``status_period_s``)
  and the HOLD bookkeeping (:meth:`BusProcess.set_hold`: log, and a Status on every change);
* :class:`runtime.ticking.TickProcess` — a BusProcess that ticks (agent, coordinator):
  the tick clock (lockstep / realtime), the waits and the lifecycle;
* :func:`serve` — ``main``: signals request a stop, the session opens (retrying), the run
  (any BusClient) is built on it and runs, and everything closes in ``with`` blocks;
* :func:`serve_many` — the same for several runs on one session, one thread each (several
  agents in one process, ``shapeform agent --id 1-10``; issue 20).

A process kind writes its core, a subclass that subscribes its keys in ``__init__`` (then
:meth:`BusProcess.go_live`) and fills the hooks it needs (``run``, ``status_extra``, or the
tick hooks), and ``main`` as one :func:`serve` call. Bus callbacks run on zenoh's threads
and touch the core only under :attr:`BusProcess.cond`.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any, Protocol

import zenoh
from shapeform.protocols.codec import Inbox, Stamper
from shapeform.protocols.messages import Message, Status
from shapeform.protocols.vocabulary import clip_text
from shapeform.runtime.bus import Publisher, Received, Receiver, declare_liveliness, open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import SIGNAL_POLL_S, Clocks, StopFlag, stop_on_signals

from shapeform.errors import ShapeformError

__all__ = [
    "TICK_ZENOH_RUNTIME",
    "Build",
    "BusClient",
    "BusProcess",
    "ClientConfig",
    "ProcessConfig",
    "ScenarioLike",
    "StatusExtra",
    "run_threads",
    "serve",
    "serve_many",
]

#: Zenoh's runtime pools for a ticking process (agent, coordinator): one receive worker
#: (zenoh 1.10 starts two, rx-0 and rx-1; the app pool shows its two threads either way).
#: A process with one link to the router and a few messages per tick needs no more, and an
#: idle worker costs wake-ups: benchmarks/perf_floor.py's floor process used 4-6% less CPU
#: per tick with it, in the same run as the default (n = 10, lockstep, load 7-40: x0.944,
#: 0.956, 0.958). A malformed value makes zenoh panic at open, so it is a constant here.
#: Read by zenoh when the first session opens; an operator's ``ZENOH_RUNTIME`` wins.
TICK_ZENOH_RUNTIME = "(app: (worker_threads: 1), rx: (worker_threads: 1))"

#: ``Status.extra``: figures for the operator, by name.
StatusExtra = dict[str, float | int | str]


class _Undeclarable(Protocol):
    def undeclare(self) -> None: ...


class ScenarioLike(Protocol):
    """The scenario fields the skeleton reads (``scenario.Scenario`` has them)."""

    @property
    def hash(self) -> str: ...
    @property
    def n(self) -> int: ...


class ClientConfig(Protocol):
    """What the skeleton reads from any process config (``RecordConfig``, ``ViewConfig``, ...)."""

    @property
    def scenario(self) -> ScenarioLike: ...
    @property
    def bus(self) -> BusConfig: ...
    @property
    def fleet(self) -> str: ...
    @property
    def clocks(self) -> Clocks: ...
    @property
    def stop(self) -> StopFlag: ...
    @property
    def connect_retry_s(self) -> float: ...


class ProcessConfig(ClientConfig, Protocol):
    """What the skeleton reads from a publishing process's config (``AgentConfig``, ...)."""

    @property
    def status_period_s(self) -> float: ...


class SharedReceive:
    """:func:`serve_many`'s one receive path (issue 20): ONE zenoh subscriber per key
    expression for every run in the process, each sample decoded once and handed to every
    run's handler on that key expression (K hosted agents on one neighbour's State or on
    the Gains: one delivery and one decode instead of K).

    Each key expression decodes with its own :class:`Inbox` (as a run's own subscriptions
    would: two overlapping expressions never see one sample as a replay of the other); a
    run's Status reports these counts with its own (:meth:`BusProcess.rejected`). A
    handler's exception is counted "handler-error" and the others still get the sample.

    What a hosted run publishes reaches the other hosted runs in-process
    (:meth:`deliver_local`, called by the run's Publisher on its own thread: the message
    object itself, no encode-decode, no zenoh loopback and no thread wake-up); the shared
    subscribers take REMOTE samples only, so nothing arrives twice."""

    def __init__(
        self,
        session: zenoh.Session,
        make_inbox: Callable[[], Inbox],
        *,
        clock_ns: Callable[[], int],
    ) -> None:
        self.session = session
        self._make_inbox = make_inbox
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self._fans: dict[str, _Fan] = {}
        self._inboxes: list[Inbox] = []  # every one made, also of fans since undeclared
        #: deliver_local's routes: the fans whose key expression matches a published key
        self._local_routes: dict[str, tuple[_Fan, ...]] = {}
        self._local_delivered = 0

    def subscribe(self, key_expr: str, handler: Callable[[Received], None]) -> _Undeclarable:
        """Add ``handler`` on ``key_expr`` (declaring the subscriber for the first one)."""
        with self._lock:
            fan = self._fans.get(key_expr)
            if fan is None:
                inbox = self._make_inbox()
                self._inboxes.append(inbox)
                fan = self._fans[key_expr] = _Fan(inbox)
                receiver = Receiver(inbox, fan.dispatch, clock_ns=self._clock_ns)
                fan.subscriber = self.session.declare_subscriber(
                    key_expr, receiver, allowed_origin=zenoh.Locality.REMOTE
                )
                self._local_routes = {}
            fan.handlers = (*fan.handlers, handler)  # a new tuple: dispatch reads it unlocked
        return _Handle(self, key_expr, handler)

    def deliver_local(self, key: str, msg: Message, payload: bytes) -> None:
        """A hosted run published ``msg`` (``payload``) on ``key``: hand it to every hosted
        handler whose key expression matches, on this thread (see the class)."""
        fans = self._local_routes.get(key)
        if fans is None:
            with self._lock:
                published = zenoh.KeyExpr(key)
                fans = tuple(
                    fan
                    for expr, fan in self._fans.items()
                    if zenoh.KeyExpr(expr).intersects(published)
                )
                self._local_routes[key] = fans
        if not fans:
            return
        item = Received(key, msg, payload, int(self._clock_ns()))
        for fan in fans:
            fan.dispatch(item)
        with self._lock:
            self._local_delivered += 1

    def _remove(self, key_expr: str, handler: Callable[[Received], None]) -> None:
        with self._lock:
            fan = self._fans[key_expr]
            left = list(fan.handlers)
            left.remove(handler)
            fan.handlers = tuple(left)
            if left:
                return
            del self._fans[key_expr]
            self._local_routes = {}
        if fan.subscriber is not None:
            fan.subscriber.undeclare()

    def counts(self) -> dict[str, int]:
        """Rejects of every key expression's decoding, by reason."""
        out: dict[str, int] = {}
        with self._lock:
            inboxes = list(self._inboxes)
        for inbox in inboxes:
            for reason, count in inbox.counts().items():
                out[reason] = out.get(reason, 0) + count
        return out

    @property
    def accepted(self) -> int:
        with self._lock:
            return sum(inbox.accepted for inbox in self._inboxes) + self._local_delivered


class _Fan:
    """One shared subscriber: its Inbox, and the handlers it hands each sample to."""

    def __init__(self, inbox: Inbox) -> None:
        self.inbox = inbox
        self.handlers: tuple[Callable[[Received], None], ...] = ()
        self.subscriber: _Undeclarable | None = None

    def dispatch(self, item: Received) -> None:
        for handler in self.handlers:
            try:
                handler(item)
            except Exception as exc:  # one run's fault never starves the others
                self.inbox.note("handler-error", key=item.key, detail=repr(exc))


class _Handle:
    """What :meth:`SharedReceive.subscribe` returns: undeclare removes that one handler."""

    def __init__(
        self, shared: SharedReceive, key_expr: str, handler: Callable[[Received], None]
    ) -> None:
        self._shared, self._key_expr, self._handler = shared, key_expr, handler

    def undeclare(self) -> None:
        self._shared._remove(self._key_expr, self._handler)


#: serve_many's shared receive path, by ``id`` of the session it serves (set while that
#: session is open): a BusProcess built on that session subscribes through it.
_shared_receive: dict[int, SharedReceive] = {}


class BusClient:
    """The bus side of one process that may only read (see the module). A ``with`` block."""

    #: The process's logger (a subclass sets its own).
    log = logging.getLogger(__name__)

    def __init__(self, config: ClientConfig, session: zenoh.Session, *, sender: str) -> None:
        sc, clocks = config.scenario, config.clocks
        self.session = session
        self.fleet = config.fleet
        self.sender = sender
        self.clocks = clocks
        self.stop = config.stop
        #: Guards the core: bus callbacks add under it, the tick thread reads under it.
        self.cond = threading.Condition()
        self.inbox = Inbox(
            self.fleet, sc.hash, n_agents=sc.n, clock=clocks.monotonic, logger=self.log
        )
        #: hosted by serve_many: subscriptions share the process's receive path
        self.shared: SharedReceive | None = _shared_receive.get(id(session))
        self._declared: list[_Undeclarable] = []
        self._token: zenoh.LivelinessToken | None = None

    # -- wiring --------------------------------------------------------------------------
    def subscribe(self, key_expr: str, handler: Callable[[Received], None] | Receiver) -> None:
        """Feed ``key_expr`` to ``handler`` through this process's Inbox (or to a Receiver);
        hosted by :func:`serve_many`, a handler goes on the process's :class:`SharedReceive`."""
        if self.shared is not None and not isinstance(handler, Receiver):
            self._declared.append(self.shared.subscribe(key_expr, handler))
            return
        receiver = (
            handler
            if isinstance(handler, Receiver)
            else Receiver(self.inbox, handler, clock_ns=self.clocks.wall_ns)
        )
        self._declared.append(self.session.declare_subscriber(key_expr, receiver))

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """Hand every sample of ``key_expr`` undecoded to ``callback`` (in zenoh's thread:
        it must never raise or block): the recorder keeps each payload as it came."""
        self._declared.append(self.session.declare_subscriber(key_expr, callback))

    def keep(self, entity: _Undeclarable) -> None:
        """Undeclare ``entity`` (a queryable, ...) on close."""
        self._declared.append(entity)

    def go_live(self) -> None:
        """Declare the presence token ``alive/<sender>`` (after the subscriptions)."""
        self._token = declare_liveliness(self.session, self.fleet, self.sender)

    def rejected(self) -> dict[str, int]:
        """What was dropped, by reason (hosted: with the shared receive path's, which are
        every hosted run's)."""
        counts = self.inbox.counts()
        if self.shared is not None:
            for reason, count in self.shared.counts().items():
                counts[reason] = counts.get(reason, 0) + count
        return counts

    @property
    def accepted(self) -> int:
        """Messages accepted so far (hosted: with the shared receive path's)."""
        shared = 0 if self.shared is None else self.shared.accepted
        return self.inbox.accepted + shared

    # -- lifecycle -----------------------------------------------------------------------
    def run(self) -> int:
        """Until the end or a stop; the exit code."""
        raise NotImplementedError

    def release(self) -> None:
        """Close what the subclass opened (after the token and subscriptions went)."""

    def close(self) -> None:
        if self._token is not None:
            self._token.undeclare()
        for entity in self._declared:
            entity.undeclare()
        self.release()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class BusProcess(BusClient):
    """The bus side of one process that publishes (see the module). A ``with`` block.

    ``express`` publishes each message at once instead of batching (the control path).
    """

    def __init__(
        self,
        config: ProcessConfig,
        session: zenoh.Session,
        *,
        sender: str,
        status_key: str,
        express: bool = False,
    ) -> None:
        super().__init__(config, session, sender=sender)
        self.status_key = status_key
        self.status_period_s = config.status_period_s
        self.stamper = Stamper(sender, config.scenario.hash, clock_ns=self.clocks.wall_ns)
        # hosted: what this run publishes reaches the other hosted runs in-process
        local = None if self.shared is None else self.shared.deliver_local
        self.pub = Publisher(session, express=express, local=local)
        self.tick = 0
        self.hold_reason: str | None = None
        self._last_status = -math.inf

    # -- Status and HOLD -----------------------------------------------------------------
    def status_extra(self) -> StatusExtra:
        """``Status.extra`` of this process (figures for the operator)."""
        return {}

    def status_message(
        self,
        state: str,
        reason: str | None,
        *,
        numbered_on: str = "",
        extra: StatusExtra | None = None,
    ) -> Status:
        """A Status now (``status_extra()`` with ``extra`` over it); ``numbered_on`` takes its
        seq from another key's counter (an answer that is not published on ``status_key``
        must not skip the published sequence)."""
        return self.stamper.make(
            Status,
            key=numbered_on or self.status_key,
            tick=self.tick,
            state=state,
            reason=clip_text(reason),
            rejected=self.rejected(),
            extra={**self.status_extra(), **(extra or {})},
        )

    def publish_status(self, state: str, *, reason: str | None = None) -> None:
        self._last_status = self.clocks.monotonic()
        self.pub.put(self.status_key, self.status_message(state, reason))

    def maybe_status(self) -> None:
        """The periodic Status (reject counters), at most every ``status_period_s``."""
        if self.clocks.monotonic() - self._last_status >= self.status_period_s:
            self.publish_status("hold" if self.hold_reason else "running", reason=self.hold_reason)

    def set_hold(self, reason: str | None) -> bool:
        """Enter, change or leave HOLD; logs and publishes a Status on change. True if changed."""
        if reason == self.hold_reason:
            return False
        was, self.hold_reason = self.hold_reason, reason
        if reason is not None:
            self.log.warning("%s: HOLD at tick %d: %s", self.sender, self.tick, reason)
            self.publish_status("hold", reason=reason)
        else:
            self.log.info("%s: resumed at tick %d (was holding: %s)", self.sender, self.tick, was)
            self.publish_status("running")
        return True

    def close(self) -> None:
        super().close()
        self.pub.close()


#: What builds one run on the process's session (``serve``, ``serve_many``).
Build = Callable[[zenoh.Session], BusClient]


@contextmanager
def _process_session(
    config: ClientConfig, zenoh_runtime: str | None, *, second_interrupts: bool = False
) -> Iterator[zenoh.Session]:
    """The process's side of :func:`serve` and :func:`serve_many`: ``ZENOH_RUNTIME``, the
    signals requesting ``config.stop``, the one session (opened with retries, closed last)."""
    if zenoh_runtime is not None:
        os.environ.setdefault("ZENOH_RUNTIME", zenoh_runtime)
    with (
        stop_on_signals(config.stop, second_interrupts=second_interrupts),
        open_session(config.bus, retry_s=config.connect_retry_s) as session,
    ):
        yield session


def _serve_one(build: Build, session: zenoh.Session) -> int:
    """Build one run on ``session``, run it, close it (its token, subscriptions, publishers)."""
    with build(session) as run:
        return int(run.run())


def serve(
    config: ClientConfig,
    build: Build,
    *,
    zenoh_runtime: str | None = None,
    second_interrupts: bool = False,
) -> int:
    """A process's ``main``: SIGTERM/SIGINT request ``config.stop``; open a session on
    ``config.bus`` (retrying ``connect_retry_s`` s), build the run on it and run it; close
    the run, then the session.

    ``zenoh_runtime`` (e.g. :data:`TICK_ZENOH_RUNTIME`) becomes ``ZENOH_RUNTIME`` before the
    session opens, unless the environment already sets it (the operator's value wins).
    ``second_interrupts``: a second signal raises KeyboardInterrupt (a stuck shutdown of a
    process that finishes a file can still be interrupted)."""
    with _process_session(config, zenoh_runtime, second_interrupts=second_interrupts) as session:
        return _serve_one(build, session)


def serve_many(
    config: ProcessConfig,
    builds: Sequence[tuple[str, Build]],
    *,
    zenoh_runtime: str | None = None,
    together: Callable[[Sequence[BusProcess]], int] | None = None,
) -> int:
    """Several runs in one process (issue 20: many simulated agents on one machine): as
    :func:`serve`, but ONE session serves every ``(name, build)``, each run built, run and
    closed on its own thread named ``name`` (its own sender, Stamper, Inbox, publishers,
    HOLD state, Status and liveliness token: a BusProcess owns nothing of the session
    but what it declared, and undeclares that on close; the session closes last).

    Every build must use ``config.stop``: a signal stops them all. A run that ends, even
    with a non-zero code, leaves the others running (as separate processes would); a run
    that raises is a fault of the process: it is logged at once, the others are stopped, and
    the first exception is raised once every run has ended. Otherwise the worst exit code.

    With ``together`` (e.g. ``runtime.ticking.realtime_together``) every run is built on
    the calling thread and ``together(runs)`` runs them all there (its exit code), then
    they close; an exception in a build or a run closes those built and comes out.

    Every run's subscriptions share the process's :class:`SharedReceive`."""
    with _process_session(config, zenoh_runtime) as session:
        sc, clocks = config.scenario, config.clocks

        def make_inbox() -> Inbox:  # as BusProcess makes its own
            return Inbox(config.fleet, sc.hash, n_agents=sc.n, clock=clocks.monotonic)

        _shared_receive[id(session)] = SharedReceive(session, make_inbox, clock_ns=clocks.wall_ns)
        try:
            if together is None:
                return _host_all(config, builds, session)
            with ExitStack() as runs:
                return together([runs.enter_context(build(session)) for _, build in builds])
        finally:
            del _shared_receive[id(session)]


def run_threads(threads: Sequence[threading.Thread]) -> None:
    """Start ``threads`` and wait for all of them, joining in slices so that the main
    thread keeps taking signals."""
    for thread in threads:
        thread.start()
    for thread in threads:
        while thread.is_alive():
            thread.join(SIGNAL_POLL_S)


def _host_all(
    config: ProcessConfig, builds: Sequence[tuple[str, Build]], session: zenoh.Session
) -> int:
    """:func:`serve_many`'s threads on the open ``session``."""
    codes: list[int] = []
    errors: list[BaseException] = []

    def host(name: str, build: Build) -> None:
        try:
            codes.append(_serve_one(build, session))
        except BaseException as exc:  # re-raised below, in the main thread
            log = BusProcess.log
            if isinstance(exc, ShapeformError):
                log.error("%s: %s", name, exc)
            else:
                log.exception("%s: ended with %r", name, exc)
            errors.append(exc)
            config.stop.set(f"{name} failed")

    run_threads([threading.Thread(target=host, args=nb, name=nb[0]) for nb in builds])
    if errors:
        raise errors[0]
    return max(codes, default=0)
