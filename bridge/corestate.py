"""The core's records: vehicle reports, events, counters and per-vehicle state."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, fields

from shapeform.bridge.config import BridgeConfig
from shapeform.bridge.flight import Flight
from shapeform.bridge.geodetic import (
    GeoPoint,
    ecef_to_geodetic,
    ecef_to_ned,
    geodetic_to_ned,
    ned_to_ecef,
)
from shapeform.bridge.modes import FlightSequence, make_sequence, result_name, statustext
from shapeform.bridge.packets import MAVLinkMessage, PacketParser, mavlink
from shapeform.bridge.vehicle_events import VehicleEvents

__all__ = ["VehicleReport", "BridgeEvent", "BridgeCounters", "VehicleState", "INITIAL_HOLD"]

#: ``VehicleState.hold`` before the first setpoint (so that the first hold is reported).
INITIAL_HOLD = "initial"
#: Messages the bridge asks every vehicle to stream (at telemetry_hz; the status ones at 2 Hz).
_STREAMED = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
_STATUS_STREAMED = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)


@dataclass(frozen=True)
class VehicleReport:
    """A vehicle's position in the common formation frame.

    From LOCAL_POSITION_NED about the vehicle's EKF origin (GPS_GLOBAL_ORIGIN) once that
    origin is known: float metres, a constant origin bias of at most ~0.6 cm. Before, from
    GLOBAL_POSITION_INT, whose 1e-7 degree integers move in ~1.1 cm steps.
    """

    t: float  # s, core clock, when the message was received
    agent: int
    sysid: int
    x: float  # m north of the scenario origin
    y: float  # m east of the origin
    z: float  # m down from the origin (negative above it)
    vx: float  # m/s north (ground speed)
    vy: float  # m/s east
    vz: float  # m/s down
    lat_deg: float  # WGS-84
    lon_deg: float
    alt_m: float  # m AMSL, as the autopilot reports it
    relative_alt_m: float  # m above the vehicle's home
    time_boot_ms: int  # the vehicle's clock, ms since its boot
    heartbeat_ok: bool  # a heartbeat arrived within heartbeat_timeout
    armed: bool | None  # from the last heartbeat; None before one
    custom_mode: int | None  # autopilot-specific flight mode from the last heartbeat
    local_ned: tuple[float, float, float] | None  # LOCAL_POSITION_NED, about the EKF origin


@dataclass(frozen=True)
class BridgeEvent:
    """Something to report: ``kind`` is a stable string, ``message`` says it in words.

    Kinds: no-command, stale-command, command-fresh, rejected-command, heartbeat-lost,
    heartbeat-ok, unknown-sysid, ack, statustext, px4-event, px4-metadata, ekf-origin,
    position-source,
    link-open, link-down, mode, mode-change, armed, disarmed, not-flying, flying,
    arm-and-fly-progress, arm-and-fly-done, arm-and-fly-warning, arm-and-fly-error,
    loop-stall (the runner's, ``bridge.loopwatch``).
    """

    t: float  # s, core clock
    kind: str
    agent: int | None
    sysid: int | None
    message: str


@dataclass
class BridgeCounters:
    setpoints_sent: int = 0
    hold_setpoints: int = 0  # setpoints that sent zero velocity (or a climb) instead
    saturated_setpoints: int = 0
    heartbeats_sent: int = 0
    commands_sent: int = 0  # COMMAND_LONGs (arm-and-fly, message intervals)
    commands_accepted: int = 0  # set_command calls held
    commands_rejected: int = 0
    messages_received: int = 0  # well-formed, any sysid
    unknown_sysid: int = 0
    other_component: int = 0  # known sysid, not the autopilot component
    no_position: int = 0  # GLOBAL_POSITION_INT without a fix (0, 0) or out of range
    heartbeats_lost: int = 0
    px4_events: int = 0  # PX4 EVENT messages decoded (in words)
    events_dropped: int = 0
    unknown_sysids: set[int] = field(default_factory=set)

    def snapshot(self, parsers: Iterable[PacketParser]) -> dict[str, int]:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "unknown_sysids"}
        for parser in parsers:
            for key, value in parser.counts.as_dict().items():
                out[key] = out.get(key, 0) + value
        return out


@dataclass
class VehicleState:
    agent: int
    sysid: int
    endpoint: str
    last_heartbeat: float | None = None
    heartbeat_ok: bool | None = None  # None: never heard
    heartbeat_count: int = 0
    lost_before: bool = False
    flight: Flight = field(init=False)
    local_ned: tuple[float, float, float] | None = None
    ekf_origin: GeoPoint | None = None  # GPS_GLOBAL_ORIGIN: what LOCAL_POSITION_NED is about
    local_used: bool = False  # positions come from LOCAL_POSITION_NED (origin and a message)
    next_origin_request: float = 0.0  # s, core clock
    hold: str | None = INITIAL_HOLD
    sequence: FlightSequence | None = None
    events: VehicleEvents | None = None  # PX4: its EVENTs in words (created at its first HEARTBEAT)
    last_report: VehicleReport | None = None
    not_flying: str | None = None  # the reason last reported (None: flying, or not yet said)
    next_not_flying: float = 0.0  # s, core clock: when to say it again

    def __post_init__(self) -> None:
        self.flight = Flight(self.agent, self.sysid)

    def on_heartbeat(self, msg: MAVLinkMessage, now: float) -> list[tuple[str, str]]:
        """Take a HEARTBEAT; returns the Flight's events (mode and arming changes)."""
        if self.heartbeat_ok is False:
            self.lost_before = True
        self.last_heartbeat = now
        self.heartbeat_ok = True
        self.heartbeat_count += 1
        return self.flight.on_heartbeat(msg)

    def stream_requests(self) -> tuple[tuple[int, float | None], ...]:
        """(message id, Hz or None for telemetry_hz) to ask the vehicle to stream, on each
        heartbeat (re)acquisition."""
        return tuple((m, None) for m in _STREAMED) + tuple((m, 2.0) for m in _STATUS_STREAMED)

    def make_sequence(self, autopilot: str, config: BridgeConfig) -> FlightSequence | None:
        """The arm-and-fly sequence of ``autopilot`` ("auto": from the HEARTBEAT)."""
        kind = self.flight.kind if autopilot == "auto" else autopilot
        return make_sequence(
            kind,
            self.flight,
            altitude=config.altitude_of(self.agent),
            arm_timeout=config.arm_timeout,
        )

    def report_from(
        self, msg: MAVLinkMessage, now: float, *, origin: GeoPoint, heartbeat_ok: bool
    ) -> VehicleReport | None:
        """From GLOBAL_POSITION_INT; None without a fix, or once LOCAL_POSITION_NED is used."""
        if self.local_used or (msg.lat == 0 and msg.lon == 0):
            return None  # positions come from LOCAL_POSITION_NED / no position fix yet
        try:
            point = GeoPoint(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)
        except ValueError:
            return None
        x, y, z = geodetic_to_ned(point, origin=origin)
        return self._report(
            now,
            (x, y, z),
            (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
            point,
            time_boot_ms=int(msg.time_boot_ms),
            heartbeat_ok=heartbeat_ok,
        )

    def set_ekf_origin(self, msg: MAVLinkMessage) -> GeoPoint | None:
        """Keep a GPS_GLOBAL_ORIGIN; the origin when it is new or moved (0, 0 means unset)."""
        if msg.latitude == 0 and msg.longitude == 0:
            return None
        try:
            point = GeoPoint(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        except ValueError:
            return None
        changed, self.ekf_origin = point != self.ekf_origin, point
        return point if changed else None

    def report_from_local(
        self, msg: MAVLinkMessage, now: float, *, origin: GeoPoint, heartbeat_ok: bool
    ) -> VehicleReport | None:
        """From LOCAL_POSITION_NED about the EKF origin, through ECEF; None without one."""
        local = (float(msg.x), float(msg.y), float(msg.z))
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        if not all(math.isfinite(c) and abs(c) < 1e7 for c in local + vel):
            return None
        self.local_ned = local
        if self.ekf_origin is None:
            return None
        self.local_used = True
        ecef = ned_to_ecef(*local, origin=self.ekf_origin)
        ahead = ned_to_ecef(
            *(p + v for p, v in zip(local, vel, strict=True)), origin=self.ekf_origin
        )
        here, there = ecef_to_ned(*ecef, origin=origin), ecef_to_ned(*ahead, origin=origin)
        velocity = (there[0] - here[0], there[1] - here[1], there[2] - here[2])
        return self._report(
            now,
            here,
            velocity,
            ecef_to_geodetic(*ecef),
            time_boot_ms=int(msg.time_boot_ms),
            heartbeat_ok=heartbeat_ok,
        )

    def _report(
        self,
        now: float,
        ned: tuple[float, float, float],
        vel: tuple[float, float, float],
        point: GeoPoint,
        *,
        time_boot_ms: int,
        heartbeat_ok: bool,
    ) -> VehicleReport:
        armed = self.flight.armed
        report = VehicleReport(
            t=now,
            agent=self.agent,
            sysid=self.sysid,
            x=ned[0],
            y=ned[1],
            z=ned[2],
            vx=vel[0],
            vy=vel[1],
            vz=vel[2],
            lat_deg=point.lat_deg,
            lon_deg=point.lon_deg,
            alt_m=point.alt_m,
            time_boot_ms=time_boot_ms,
            relative_alt_m=(
                self.flight.relative_alt if self.flight.relative_alt is not None else -ned[2]
            ),
            heartbeat_ok=heartbeat_ok,
            armed=armed,
            custom_mode=self.flight.custom_mode,
            local_ned=self.local_ned,
        )
        self.last_report = report
        return report

    def describe_ack(self, msg: MAVLinkMessage, *, own_sysid: int) -> str | None:
        """Words for a COMMAND_ACK meant for the bridge; None when meant for someone else."""
        target = int(getattr(msg, "target_system", 0) or 0)
        if target not in (0, own_sysid):
            return None
        entry = mavlink.enums["MAV_CMD"].get(int(msg.command))
        name = entry.name if entry is not None else f"command {msg.command}"
        return f"agent {self.agent} (sysid {self.sysid}): {name} -> {result_name(msg.result)}"

    def describe_statustext(self, msg: MAVLinkMessage) -> str:
        entry = mavlink.enums["MAV_SEVERITY"].get(int(msg.severity))
        severity = entry.name.removeprefix("MAV_SEVERITY_") if entry is not None else "?"
        return f"agent {self.agent} (sysid {self.sysid}) {severity}: {statustext(msg)}"
