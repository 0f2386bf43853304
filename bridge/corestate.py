"""The core's records: vehicle reports, events, counters and per-vehicle state."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields

from bridge.config import BridgeConfig
from bridge.geodetic import GeoPoint, geodetic_to_ned
from bridge.modes import ArduPilotSequence, FlightSequence, Px4Sequence, result_name, statustext
from bridge.packets import MAVLinkMessage, PacketParser, mavlink

__all__ = ["VehicleReport", "BridgeEvent", "BridgeCounters", "VehicleState", "INITIAL_HOLD"]

#: ``VehicleState.hold`` before the first setpoint (so that the first hold is reported).
INITIAL_HOLD = "initial"
_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
_STREAMED = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


@dataclass(frozen=True)
class VehicleReport:
    """A vehicle's position in the common formation frame, from GLOBAL_POSITION_INT."""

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
    heartbeat-ok, unknown-sysid, ack, statustext, arm-and-fly-progress,
    arm-and-fly-done, arm-and-fly-warning, arm-and-fly-error.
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
    autopilot: int | None = None
    base_mode: int | None = None
    custom_mode: int | None = None
    local_ned: tuple[float, float, float] | None = None
    hold: str | None = INITIAL_HOLD
    sequence: FlightSequence | None = None
    last_report: VehicleReport | None = None

    def on_heartbeat(self, msg: MAVLinkMessage, now: float) -> None:
        if self.heartbeat_ok is False:
            self.lost_before = True
        self.last_heartbeat = now
        self.heartbeat_ok = True
        self.heartbeat_count += 1
        self.autopilot = int(msg.autopilot)
        self.base_mode = int(msg.base_mode)
        self.custom_mode = int(msg.custom_mode)

    def stream_requests(self) -> tuple[int, ...]:
        """Message ids to ask the vehicle to stream (on each heartbeat (re)acquisition)."""
        return _STREAMED

    def make_sequence(self, autopilot: str, config: BridgeConfig) -> FlightSequence | None:
        if autopilot == "auto":
            autopilot = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot",
                         mavlink.MAV_AUTOPILOT_PX4: "px4"}.get(self.autopilot or -1, "")
        kwargs = {"agent": self.agent, "altitude": config.altitude,
                  "arm_timeout": config.arm_timeout}
        if autopilot == "ardupilot":
            return ArduPilotSequence(**kwargs)  # type: ignore[arg-type]
        if autopilot == "px4":
            return Px4Sequence(**kwargs)  # type: ignore[arg-type]
        return None

    def report_from(self, msg: MAVLinkMessage, now: float, *, origin: GeoPoint,
                    heartbeat_ok: bool) -> VehicleReport | None:
        if msg.lat == 0 and msg.lon == 0:
            return None  # no position fix yet
        try:
            point = GeoPoint(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)
        except ValueError:
            return None
        x, y, z = geodetic_to_ned(point, origin=origin)
        armed = None if self.base_mode is None else bool(self.base_mode & _ARMED)
        report = VehicleReport(
            t=now, agent=self.agent, sysid=self.sysid, x=x, y=y, z=z,
            vx=msg.vx / 100.0, vy=msg.vy / 100.0, vz=msg.vz / 100.0,
            lat_deg=point.lat_deg, lon_deg=point.lon_deg, alt_m=point.alt_m,
            relative_alt_m=msg.relative_alt / 1000.0, time_boot_ms=int(msg.time_boot_ms),
            heartbeat_ok=heartbeat_ok, armed=armed, custom_mode=self.custom_mode,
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
