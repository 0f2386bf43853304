"""The bridge's bus side: Commands in; Setpoints, Vehicles and Status out (DESIGN.md §2).

``BridgeBus`` is the bridge's :class:`runtime.process.BusProcess` (its session, Inbox,
Stamper, Status and token come from the skeleton) and glues a running ``BridgeCore`` to
Zenoh:

* ``agent/*/cmd`` -> ``core.set_command`` (receive time on the bridge's clock). Every
  payload goes through ``protocols.codec.Inbox``: malformed, non-finite, foreign, forged
  and out-of-order commands are dropped and counted, never raised.
* every setpoint sent -> ``bridge/<i>/setpoint`` (the decoded SET_POSITION_TARGET_LOCAL_NED
  fields; ``stale`` when zero velocity replaced a missing or stale command);
* every GLOBAL_POSITION_INT -> ``agent/<i>/vehicle`` (local NED about the scenario origin:
  x north, y east, z down); when a vehicle's heartbeat is lost its last position is sent
  again with ``heartbeat_ok = false``, so that its agent holds;
* every bridge event -> a ``Status`` on ``bridge/status`` (``extra.event`` names its kind),
  and a periodic ``Status`` with the counters;
* each vehicle's flight state -> ``bridge/<i>/flight`` (``FlightStatus``: armed, mode,
  whether it flies the setpoints and why not, lost) on every change and every status period;
  its agent HOLDs while the vehicle does not fly the setpoints.

Header ticks: the newest command tick of the agent (0 before one), so that they never go
down on a key. Publishing goes through ``bridge.outbox.Outbox``: it never blocks and never
raises into the runner (the MAVLink stream must not stall on the bus); what it could not
publish is counted in the Status (``publish_dropped``, ``publish_errors``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, Protocol

import zenoh
from shapeform.bridge.config import BridgeConfig
from shapeform.bridge.core import (
    STOPPING,
    BridgeCore,
    BridgeEvent,
    FlightReport,
    SentSetpoint,
    VehicleReport,
)
from shapeform.bridge.failsafe import HoldReason
from shapeform.bridge.outbox import Outbox, PublisherLike
from shapeform.bridge.packets import FRAME_LOCAL_NED, TYPE_MASK_VELOCITY
from shapeform.bridge.runner import RunnerHooks
from shapeform.protocols.errors import MessageError
from shapeform.protocols.keys import (
    all_agents_wildcard,
    bridge_status_key,
    flight_key,
    setpoint_key,
    vehicle_key,
)
from shapeform.protocols.messages import Command, FlightStatus, Setpoint, Vehicle
from shapeform.protocols.vocabulary import clip_text
from shapeform.runtime.bus import Received
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import BusProcess, ScenarioLike, StatusExtra

__all__ = [
    "SENDER",
    "STALE_HOLDS",
    "BridgeBus",
    "BridgeBusConfig",
    "setpoint_fields",
    "vehicle_fields",
    "flight_fields",
]

SENDER = "bridge"
#: Hold reasons published as ``Setpoint.stale`` (zero velocity instead of a command).
STALE_HOLDS = (HoldReason.NO_COMMAND, HoldReason.STALE, HoldReason.NOT_FLYING, STOPPING)
#: How often the loop looks for changed flight states to publish (s).
FLIGHT_CHECK_S = 0.1
_WARN_EVENTS = (
    "loop-stall",
    "stale-command",
    "no-command",
    "heartbeat-lost",
    "rejected-command",
    "unknown-sysid",
    "arm-and-fly-warning",
    "arm-and-fly-error",
    "link-down",
    "not-flying",
    "mode-change",
    "disarmed",
)
_log = logging.getLogger(__name__)


def setpoint_fields(sent: SentSetpoint) -> dict[str, Any]:
    """The body of the ``Setpoint`` message describing one sent setpoint."""
    stale = sent.hold in STALE_HOLDS
    return {
        "agent": sent.agent,
        "sysid": sent.sysid,
        "vx": sent.vx,
        "vy": sent.vy,
        "vz": sent.vz,
        "type_mask": TYPE_MASK_VELOCITY,
        "frame": FRAME_LOCAL_NED,
        "stale": stale,
        "reason": clip_text(sent.detail) if stale else None,
    }


def vehicle_fields(report: VehicleReport, *, heartbeat_ok: bool | None = None) -> dict[str, Any]:
    """The body of the ``Vehicle`` message of one report (``heartbeat_ok`` overrides it)."""
    return {
        "agent": report.agent,
        "sysid": report.sysid,
        "x": report.x,
        "y": report.y,
        "z": report.z,
        "vx": report.vx,
        "vy": report.vy,
        "vz": report.vz,
        "lat_deg": report.lat_deg,
        "lon_deg": report.lon_deg,
        "alt_m": report.alt_m,
        "heartbeat_ok": report.heartbeat_ok if heartbeat_ok is None else heartbeat_ok,
    }


def flight_fields(report: FlightReport, *, lost_t_ns: int | None) -> dict[str, Any]:
    """The body of the ``FlightStatus`` message of one vehicle (``lost_t_ns``: wall clock)."""

    return {
        "agent": report.agent,
        "sysid": report.sysid,
        "link_open": report.link_open,
        "heartbeat": report.heartbeat,
        "autopilot": report.autopilot,
        "armed": report.armed,
        "mode": clip_text(report.mode),
        "custom_mode": report.custom_mode,
        "airborne": report.airborne,
        "relative_alt_m": report.relative_alt_m,
        "accepts_setpoints": report.accepts_setpoints,
        "reason": clip_text(report.reason),
        "flew": report.flew,
        "lost": report.lost,
        "lost_t_ns": lost_t_ns,
        "mode_changes": report.mode_changes,
        "arm_and_fly": clip_text(report.arm_and_fly),
        "error": clip_text(report.error),
        "last_text": clip_text(report.last_text),
    }


class BridgeBusConfig(Protocol):
    """What the bridge's bus side reads from its config (``BridgeProcessConfig``)."""

    @property
    def scenario(self) -> ScenarioLike: ...
    @property
    def bus(self) -> Any: ...
    @property
    def fleet(self) -> str: ...
    @property
    def clocks(self) -> Clocks: ...
    @property
    def stop(self) -> StopFlag: ...
    @property
    def status_period_s(self) -> float: ...
    @property
    def connect_retry_s(self) -> float: ...
    @property
    def bridge(self) -> BridgeConfig: ...


class BridgeBus(BusProcess):
    """The bridge's subscriptions and publications on an open session; a ``with`` block.

    Everything it publishes goes through :attr:`outbox` (its own thread), so that the
    MAVLink loop that calls it never waits for the bus; ``publisher`` replaces the
    skeleton's Publisher there (tests), ``threaded=False`` publishes at once.
    """

    log = _log

    def __init__(
        self,
        config: BridgeBusConfig,
        session: zenoh.Session,
        core: BridgeCore,
        *,
        threaded: bool = True,
        publisher: PublisherLike | None = None,
        link_figures: Callable[[], dict[str, float | int]] = dict,
    ) -> None:
        fleet = config.fleet
        super().__init__(config, session, sender=SENDER, status_key=bridge_status_key(fleet))
        self.core = core
        self.link_figures = link_figures  # links open / not open, drops; loop stalls
        self.clock = config.clocks.monotonic
        self._wall_ns = config.clocks.wall_ns
        self.publish_errors = 0  # messages that could not be built
        self.outbox = Outbox(publisher or self.pub, threaded=threaded)
        self._lock = threading.Lock()
        self._ticks: dict[int, int] = {}  # newest command tick per agent
        self._holds: dict[int, str] = {}  # agent -> why it streams zero velocity now
        self._lost: dict[int, str] = {}  # agent -> heartbeat-lost message
        self._flights: dict[int, FlightReport] = {}  # last published per agent
        self._next_status = self._next_flights = self.clock()
        self.subscribe(all_agents_wildcard(fleet, "cmd"), self._on_command)

    # ---- in ------------------------------------------------------------------------
    def _on_command(self, rx: Received) -> None:
        msg = rx.msg
        if not isinstance(msg, Command):
            return
        with self._lock:
            self._ticks[msg.agent] = max(msg.tick, self._ticks.get(msg.agent, 0))
        self.core.set_command(msg.agent, msg.vx, msg.vy, self.clock())

    # ---- out -----------------------------------------------------------------------
    def hooks(self) -> RunnerHooks:
        return RunnerHooks(
            on_setpoint=self.on_setpoint, on_report=self.on_report, on_event=self.on_event
        )

    def on_setpoint(self, sent: SentSetpoint) -> None:
        with self._lock:
            if sent.hold in STALE_HOLDS:
                self._holds[sent.agent] = sent.detail
            else:
                self._holds.pop(sent.agent, None)
        key = setpoint_key(self.fleet, sent.agent)
        self._put(key, Setpoint, self._tick(sent.agent), setpoint_fields(sent))

    def on_report(self, report: VehicleReport, *, heartbeat_ok: bool | None = None) -> None:
        key = vehicle_key(self.fleet, report.agent)
        self._put(
            key,
            Vehicle,
            self._tick(report.agent),
            vehicle_fields(report, heartbeat_ok=heartbeat_ok),
        )

    def on_event(self, event: BridgeEvent) -> None:
        level = logging.WARNING if event.kind in _WARN_EVENTS else logging.INFO
        _log.log(level, "%s: %s", event.kind, event.message)
        if event.agent is not None:
            with self._lock:
                if event.kind == "heartbeat-lost":
                    self._lost[event.agent] = event.message
                elif event.kind == "heartbeat-ok":
                    self._lost.pop(event.agent, None)
            if event.kind == "heartbeat-lost":
                last = self.core.reports().get(event.agent)
                if last is not None:  # tell the agent now, not only by silence
                    self.on_report(last, heartbeat_ok=False)
        extra: dict[str, float | int | str] = {
            "event": event.kind,
            "agent": event.agent or 0,
            "sysid": event.sysid or 0,
        }
        self.status(self.state()[0], reason=event.message, extra=extra)

    def state(self) -> tuple[str, str | None]:
        """("error" | "hold" | "running", reason): a vehicle lost beats one that does not fly
        the setpoints, which beats a command hold."""
        with self._lock:
            if self._lost:
                return "error", "; ".join(self._lost[a] for a in sorted(self._lost))
            holds = dict(self._holds)
        idle = {
            a: f"agent {a}: {r.reason}" for a, r in self._flights.items() if r.reason is not None
        }
        if idle:
            return "hold", "; ".join(idle[a] for a in sorted(idle))
        if holds:
            return "hold", "; ".join(holds[a] for a in sorted(holds))
        return "running", None

    def maybe_status(self) -> None:
        """Each changed FlightStatus (looked for every ``FLIGHT_CHECK_S``, not on every
        loop iteration: building every vehicle's report cost a fifth of the loop's CPU at
        200 vehicles, benchmarks/bridge_gaps.py); every ``status_period_s`` all of them and
        the Status (counters, rejects)."""
        now = self.clock()
        periodic = now >= self._next_status
        if periodic or now >= self._next_flights:
            self._next_flights = now + FLIGHT_CHECK_S
            self.publish_flights(every=periodic)
        if not periodic:
            return
        self._next_status = now + self.status_period_s
        state, reason = self.state()
        self.status(state, reason=reason)

    def publish_flights(self, *, every: bool = False) -> None:
        """Publish ``bridge/<i>/flight`` for each vehicle whose state changed (``every``: all)."""
        for agent, report in self.core.flight_reports().items():
            if not every and self._flights.get(agent) == report:
                continue
            self._flights[agent] = report
            lost_ns = None if report.lost_at is None else self._wall_of(report.lost_at)
            self._put(
                flight_key(self.fleet, agent),
                FlightStatus,
                self._tick(agent),
                flight_fields(report, lost_t_ns=lost_ns),
            )

    def _wall_of(self, t: float) -> int:
        """Wall-clock ns of a time ``t`` on the core's (monotonic) clock."""
        return max(0, self._wall_ns() - int(round((self.clock() - t) * 1e9)))

    def status_extra(self) -> StatusExtra:
        """The core's counters, what could not be published, the links and the loop."""
        figures: StatusExtra = dict(self.core.counters())
        figures["publish_errors"] = self.publish_errors + self.outbox.errors
        figures["publish_dropped"] = self.outbox.dropped
        figures.update(self.link_figures())
        return figures

    def status(
        self,
        state: str,
        *,
        reason: str | None = None,
        extra: dict[str, float | int | str] | None = None,
    ) -> None:
        """A Status on ``bridge/status`` (through the outbox), its tick the newest command's."""
        with self._lock:
            self.tick = max(self._ticks.values(), default=0)
        try:
            msg = self.status_message(state, reason, extra=extra)
        except MessageError as exc:  # never into the MAVLink loop
            self._not_published(self.status_key, exc)
            return
        self.outbox.put(self.status_key, msg)

    def publish_status(self, state: str, *, reason: str | None = None) -> None:
        """The skeleton's Status calls go through the outbox too."""
        self.status(state, reason=reason)

    def _tick(self, agent: int) -> int:
        with self._lock:
            return self._ticks.get(agent, 0)

    def _put(
        self,
        key: str,
        msg_type: type[Setpoint | Vehicle | FlightStatus],
        tick: int,
        body: dict[str, Any],
    ) -> None:
        try:
            self.outbox.put(key, self.stamper.make(msg_type, key=key, tick=tick, **body))
        except MessageError as exc:  # never into the MAVLink loop
            self._not_published(key, exc)

    def _not_published(self, key: str, exc: MessageError) -> None:
        self.publish_errors += 1
        if self.publish_errors <= 10:
            _log.warning("not published on %s: %s", key, exc)

    def release(self) -> None:
        """Publish what is queued (up to 1 s); the subscription went first (the skeleton)."""
        self.outbox.close()
