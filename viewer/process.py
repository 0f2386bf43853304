"""``shapeform view SCENARIO``: the live Foxglove view of a running fleet, as its own OS
process (DESIGN.md §2: off the control path, like the recorder).

It joins any fleet: it subscribes to the keys it draws (States, Commands, Gains, the
Estimate and the bridge's FlightStatus) and never puts a sample, declares no token and
publishes no Status (the secure ACL's read-only role fits it: ``up --secure`` logs it in
as the launcher's reader). It runs on the process skeleton as a reader, like the recorder
(``runtime.process.BusClient``: no Stamper, Status or token, which a reader may not send).

Never slowing the control path:

* the Zenoh callback only stores the newest payload of its key in a dict (a lock held for
  a dict assignment) and sets an event: it never decodes, queues or blocks, so the router
  never waits on this session;
* the view thread takes that dict at most ``rate_hz`` times a second, decodes each newest
  payload once (``protocols.codec.Inbox``: foreign, forged, stale and malformed payloads
  are dropped and counted), updates the core (`viewer.model.FleetView`) and hands the
  changed channels to the SDK; older samples of a key are overwritten, never queued;
* while no client subscribes, nothing is decoded or built;
* the CLI lowers its CPU priority (``shapeform.cli.OFF_CONTROL_PATH``, nice +10).

Prints ``view of <fleet> on ws://HOST:PORT`` once serving and subscribed (launchers and
tests wait for it); SIGINT/SIGTERM stop it: the session closes, then the server.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import zenoh
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import (
    PREFIX,
    all_agents_wildcard,
    all_flights_wildcard,
    estimate_key,
    gains_key,
    validate_fleet,
)
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import BusClient, serve
from shapeform.viewer.endpoint import DEFAULT_RATE_HZ, MAX_RATE_HZ, Endpoint
from shapeform.viewer.errors import ViewConfigError
from shapeform.viewer.model import FleetView, scenario_view
from shapeform.viewer.server import ViewServer

__all__ = [
    "READY_LINE",
    "DEFAULT_RATE_HZ",
    "MAX_RATE_HZ",
    "ViewConfig",
    "Coalescer",
    "ViewStats",
    "ViewProcess",
    "subscriptions",
    "check",
    "main",
]

#: Printed once serving and subscribed: ``view of <fleet> on ws://HOST:PORT``.
READY_LINE = "view of {fleet} on {url}"

_log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ViewConfig:
    """Everything one view process needs (built by the CLI, or by tests directly)."""

    scenario: Any  # scenario.Scenario
    bus: BusConfig
    endpoint: Endpoint
    fleet: str  # validated on construction
    rate_hz: float = DEFAULT_RATE_HZ
    stop_after_s: float | None = None
    connect_retry_s: float = 10.0
    stream: TextIO = field(default_factory=lambda: sys.stdout)
    stop: StopFlag = field(default_factory=StopFlag)
    clock_ns: Callable[[], int] = time.time_ns

    def __post_init__(self) -> None:
        validate_fleet(self.fleet)

    @property
    def clocks(self) -> Clocks:
        """The skeleton's clocks (``clock_ns`` stamps the frames)."""
        return Clocks(wall_ns=self.clock_ns)


def check(config: ViewConfig) -> str:
    """Validates `config` without connecting; a one-line description (ViewConfigError)."""
    if not 0.0 < config.rate_hz <= MAX_RATE_HZ:
        raise ViewConfigError(
            f"--rate-hz must be in (0, {MAX_RATE_HZ:g}] frames/s, found {config.rate_hz}"
        )
    if config.stop_after_s is not None and not config.stop_after_s > 0:
        raise ViewConfigError(f"--stop-after must be > 0 s, found {config.stop_after_s}")
    fleet = config.fleet
    return (
        f"view {config.scenario.name} (hash {config.scenario.hash}): would subscribe to "
        f"{len(subscriptions(fleet))} key expressions of {PREFIX}/{fleet} on "
        f"{config.bus.describe()} and serve {config.endpoint.url()} at {config.rate_hz:g} Hz"
    )


def subscriptions(fleet: str) -> tuple[str, ...]:
    """The key expressions the view draws from (not bearings, setpoints or Status)."""
    return (
        all_agents_wildcard(fleet, "state"),
        all_agents_wildcard(fleet, "cmd"),
        gains_key(fleet),
        estimate_key(fleet),
        all_flights_wildcard(fleet),
    )


class Coalescer:
    """The Zenoh callback: keeps the newest payload per key (older ones are overwritten)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, bytes] = {}
        self.event = threading.Event()
        self.samples = 0
        self.errors = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            with self._lock:
                self._latest[key] = payload
                self.samples += 1
            self.event.set()
        except Exception:  # a callback must never raise into zenoh
            self.errors += 1

    def take(self) -> dict[str, bytes]:
        """The newest payload of every key that got one since the last call."""
        with self._lock:
            out, self._latest = self._latest, {}
            self.event.clear()
        return out


@dataclass
class ViewStats:
    frames: int = 0
    decoded: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class ViewProcess(BusClient):
    """The live view on an open session: the coalescing subscriptions, the core and the
    WebSocket server (use :func:`main` to run it)."""

    log = _log

    def __init__(self, config: ViewConfig, session: zenoh.Session) -> None:
        super().__init__(config, session, sender="view")
        self.config = config
        self.coalescer = Coalescer()
        self.server = ViewServer(config.endpoint, name=f"shapeform {config.fleet}")
        self.stats = ViewStats()
        try:
            for key in subscriptions(config.fleet):
                self.subscribe_raw(key, self.coalescer)
        except BaseException:
            self.server.close()
            raise

    def run(self) -> int:
        cfg = self.config
        print(READY_LINE.format(fleet=cfg.fleet, url=self.server.url), file=cfg.stream, flush=True)
        self.stats = _serve(cfg, self.stop, self.coalescer, self.server, self.inbox)
        return 0

    def release(self) -> None:
        self.server.close()


def _serve(
    config: ViewConfig, stop: StopFlag, coalescer: Coalescer, server: ViewServer, inbox: Inbox
) -> ViewStats:
    view = FleetView(scenario_view(config.scenario))
    stats = ViewStats()
    period = 1.0 / config.rate_hz
    deadline = None if config.stop_after_s is None else time.monotonic() + config.stop_after_s
    next_frame = 0.0
    while not stop.is_set():
        if deadline is not None and time.monotonic() >= deadline:
            break
        if not coalescer.event.wait(0.2):
            continue
        wait = next_frame - time.monotonic()
        if wait > 0 and stop.wait(wait):
            break
        if not server.watched():  # nobody looks: keep only the newest, build nothing
            stop.wait(period)
            continue
        for key, payload in coalescer.take().items():
            msg = inbox.decode(key, payload)
            if msg is not None:
                stats.decoded += 1
                view.update(msg)
        next_frame = time.monotonic() + period
        if view.pending:
            frame = view.frame(config.clock_ns())
            server.publish(frame.messages, log_time_ns=frame.time_ns)
            stats.frames += 1
    stats.rejected = inbox.counts()
    return stats


def main(config: ViewConfig) -> int:
    """Serve the view until SIGINT/SIGTERM (or ``stop_after_s``); 0 on a clean stop."""
    check(config)
    runs: list[ViewProcess] = []

    def build(session: zenoh.Session) -> ViewProcess:
        runs.append(ViewProcess(config, session))
        return runs[-1]

    code = serve(config, build, second_interrupts=True)
    (run,) = runs
    stats, server, coalescer = run.stats, run.server, run.coalescer
    print(
        f"view of {config.fleet} stopped: {stats.frames} frames, {server.sent} messages sent, "
        f"{coalescer.samples} samples seen, {stats.decoded} decoded, rejected "
        f"{stats.rejected or 'none'}, {coalescer.errors} callback errors",
        file=config.stream,
        flush=True,
    )
    return code
