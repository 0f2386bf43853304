"""Arm-and-fly sequences for ArduPilot and PX4 as small state machines (``--arm-and-fly``).

Each sequence is driven by what the vehicle says (HEARTBEAT mode and armed flag,
COMMAND_ACK, STATUSTEXT, relative altitude) and by the injected clock; ``step(now)``
returns the COMMAND_LONGs to send. Success is never assumed: every stage waits for the
vehicle's heartbeat (or altitude) to confirm it.

ArduPilot (Copter): set GUIDED, arm, take off to the altitude, then stream. Arming is
refused ("PreArm: Need Position Estimate") until the EKF uses GPS, ~40 s after boot, so
refusals are retried at 1 Hz with progress reports until ``arm_timeout``.

PX4: stream setpoints for more than 1 s (offboard needs > 2 Hz and > 1 s of proof of
life before the switch), switch to OFFBOARD, arm, climb to the altitude with a vertical
velocity, then stream the agents' commands.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from bridge.packets import mavlink

__all__ = [
    "Phase",
    "ModeCommand",
    "ModeEvent",
    "FlightSequence",
    "ArduPilotSequence",
    "Px4Sequence",
    "result_name",
    "ARDUCOPTER_GUIDED",
    "PX4_MAIN_MODE_OFFBOARD",
    "px4_main_mode",
    "feed_message",
    "statustext",
]

#: ArduCopter custom_mode number of GUIDED.
ARDUCOPTER_GUIDED = 4
#: PX4 main mode number of OFFBOARD (custom_mode bits 16-23).
PX4_MAIN_MODE_OFFBOARD = 6

_OK = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)
_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def px4_main_mode(custom_mode: int) -> int:
    """PX4 main mode from a HEARTBEAT custom_mode (bits 16-23)."""
    return (int(custom_mode) >> 16) & 0xFF


def result_name(result: int) -> str:
    """``MAV_RESULT_DENIED`` for 2, and so on."""
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name if entry is not None else f"MAV_RESULT {result}"


class Phase(enum.Enum):
    WAITING_HEARTBEAT = "waiting-heartbeat"
    PRESTREAM = "prestream"
    SET_MODE = "set-mode"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    FLYING = "flying"
    FAILED = "failed"


@dataclass(frozen=True)
class ModeCommand:
    """A COMMAND_LONG for the autopilot of this sequence's vehicle."""

    command: int
    params: tuple[float, ...]
    label: str


@dataclass(frozen=True)
class ModeEvent:
    """Progress of a sequence: ``kind`` is "progress", "done", "warning" or "error"."""

    agent: int
    phase: Phase
    kind: str
    message: str


class FlightSequence:
    """The stages both autopilots share; subclasses set the order and the mode."""

    autopilot_name = "autopilot"
    mode_name = "mode"
    order: tuple[Phase, ...] = ()

    def __init__(self, *, agent: int, altitude: float, arm_timeout: float = 90.0,
                 heartbeat_timeout: float = 30.0, stage_timeout: float = 10.0,
                 climb_timeout: float = 60.0, retry_period: float = 1.0) -> None:
        self.agent = agent
        self.altitude = float(altitude)
        self.arm_timeout = arm_timeout
        self.heartbeat_timeout = heartbeat_timeout
        self.stage_timeout = stage_timeout
        self.climb_timeout = climb_timeout
        self.retry_period = retry_period
        self.phase = Phase.WAITING_HEARTBEAT
        self.error: str | None = None
        self._events: list[ModeEvent] = []
        self._started: float | None = None
        self._entered = 0.0
        self._next_send = 0.0
        self._attempts = 0
        self._acked = False
        self._heartbeat: tuple[int, int] | None = None  # (base_mode, custom_mode)
        self._rel_alt: float | None = None
        self._last_text = ""
        self._warned = False

    # ---- inputs -------------------------------------------------------------------
    def on_heartbeat(self, *, base_mode: int, custom_mode: int, now: float) -> None:
        self._heartbeat = (int(base_mode), int(custom_mode))
        if self.phase is Phase.FLYING and not self._warned and not self._in_control():
            self._warned = True
            self._emit("warning", f"vehicle left {self.mode_name} or disarmed "
                       f"(base_mode {base_mode}, custom_mode {custom_mode}): setpoints are ignored")

    def on_statustext(self, text: str, now: float) -> None:
        self._last_text = text

    def on_altitude(self, relative_alt_m: float, now: float) -> None:
        self._rel_alt = float(relative_alt_m)

    def on_ack(self, *, command: int, result: int, now: float) -> None:
        expected = self._stage_command()
        if expected is None or command != expected.command or self.phase is Phase.FAILED:
            return
        if result in _OK:
            self._acked = True
            return
        self._refused(expected, int(result), now)

    def note_setpoint_sent(self, now: float) -> None:
        """Called by the core for each setpoint it streams to this vehicle."""

    # ---- what the core streams ---------------------------------------------------
    @property
    def allows_setpoints(self) -> bool:
        return self.phase is Phase.FLYING

    @property
    def holds_horizontal(self) -> bool:
        """True while the sequence owns the vehicle: stream zero horizontal velocity."""
        return self.phase is not Phase.FLYING

    @property
    def vz(self) -> float:
        """Vertical velocity to stream, m/s down (0 except while climbing)."""
        return 0.0

    @property
    def done(self) -> bool:
        return self.phase in (Phase.FLYING, Phase.FAILED)

    def drain_events(self) -> list[ModeEvent]:
        events, self._events = self._events, []
        return events

    # ---- the clock -----------------------------------------------------------------
    def step(self, now: float) -> list[ModeCommand]:
        if self._started is None:
            self._started = self._entered = now
        if self.done:
            return []
        if self.phase is Phase.WAITING_HEARTBEAT:
            if self._heartbeat is not None:
                self._advance(now)
                return self.step(now)
            if now - self._started > self.heartbeat_timeout:
                self._fail(f"no heartbeat from the vehicle within {self.heartbeat_timeout:g} s")
            return []
        return self._step_stage(now)

    def _step_stage(self, now: float) -> list[ModeCommand]:
        if self._confirmed():
            self._advance(now)
            return [] if self.done else self._step_stage(now)
        if self._stage_expired(now):
            return []
        command = self._stage_command()
        if command is None or now < self._next_send:
            return []
        if self.phase is Phase.TAKEOFF and self._rel_alt is None:
            return []  # without an altitude the takeoff could never be confirmed
        self._next_send = now + self.retry_period
        self._attempts += 1
        return [command]

    def _stage_expired(self, now: float) -> bool:
        waited = now - self._entered
        if self.phase is Phase.ARMING:
            if waited > self.arm_timeout:
                self._fail(f"not armed after {self.arm_timeout:g} s of attempts"
                           f"{self._last_reason()}")
                return True
            return False
        if self.phase in (Phase.TAKEOFF, Phase.CLIMB) and self._acked_or_streamed():
            if self._heartbeat is not None and not self._heartbeat[0] & _ARMED:
                self._fail(f"vehicle disarmed during {self.phase.value}{self._last_reason()}")
                return True
            if waited > self.climb_timeout:
                self._fail(f"altitude {self.altitude:g} m not reached within "
                           f"{self.climb_timeout:g} s (at {self._rel_alt} m)")
                return True
            return False
        if waited > self.stage_timeout:
            ack = "acknowledged but not confirmed" if self._acked else "no COMMAND_ACK"
            self._fail(f"{self.phase.value}: {ack} after {self._attempts} attempts in "
                       f"{self.stage_timeout:g} s{self._last_reason()}")
            return True
        return False

    def _acked_or_streamed(self) -> bool:
        return self._acked or self.phase is Phase.CLIMB

    # ---- stages --------------------------------------------------------------------
    def _confirmed(self) -> bool:
        hb = self._heartbeat
        if self.phase is Phase.SET_MODE:
            return hb is not None and self._mode_ok(hb[1])
        if self.phase is Phase.ARMING:
            return hb is not None and bool(hb[0] & _ARMED)
        if self.phase in (Phase.TAKEOFF, Phase.CLIMB):
            return self._rel_alt is not None and self._rel_alt >= self._target_alt()
        return False

    def _stage_command(self) -> ModeCommand | None:
        if self.phase is Phase.SET_MODE:
            return self._mode_command()
        if self.phase is Phase.ARMING:
            return ModeCommand(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm")
        if self.phase is Phase.TAKEOFF and not self._acked:
            return ModeCommand(mavlink.MAV_CMD_NAV_TAKEOFF,
                               (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.altitude), "takeoff")
        return None

    def _refused(self, command: ModeCommand, result: int, now: float) -> None:
        why = f"{self.autopilot_name} refused {command.label}: {result_name(result)}"
        why += self._last_reason()
        retry = (self.phase is Phase.ARMING and result != mavlink.MAV_RESULT_UNSUPPORTED) or (
            self.phase is Phase.SET_MODE and result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        if not retry:
            self._fail(why)
            return
        left = (self.arm_timeout if self.phase is Phase.ARMING else self.stage_timeout)
        left -= now - self._entered
        self._emit("progress", f"{why}; retrying at {1 / self.retry_period:g} Hz "
                   f"(attempt {self._attempts}, {max(0.0, left):.0f} s left)")

    def _target_alt(self) -> float:
        return self.altitude - max(0.3, 0.05 * self.altitude)

    def _last_reason(self) -> str:
        return f" (last STATUSTEXT: {self._last_text!r})" if self._last_text else ""

    def _advance(self, now: float) -> None:
        i = self.order.index(self.phase) if self.phase in self.order else -1
        self.phase = self.order[i + 1]
        self._entered = now
        self._next_send = now
        self._attempts = 0
        self._acked = False
        if self.phase is Phase.FLYING:
            self._emit("done", f"{self.mode_name}, armed and at {self.altitude:g} m: streaming")
        else:
            self._emit("progress", f"entering {self.phase.value}")

    def _fail(self, message: str) -> None:
        self.error = f"agent {self.agent}: arm-and-fly failed in {self.phase.value}: {message}"
        failed_in = self.phase
        self.phase = Phase.FAILED
        self._events.append(ModeEvent(self.agent, failed_in, "error", self.error))

    def _emit(self, kind: str, message: str) -> None:
        self._events.append(ModeEvent(self.agent, self.phase, kind, message))

    # ---- per autopilot -------------------------------------------------------------
    def _mode_ok(self, custom_mode: int) -> bool:
        raise NotImplementedError

    def _mode_command(self) -> ModeCommand:
        raise NotImplementedError

    def _in_control(self) -> bool:
        hb = self._heartbeat
        return hb is not None and bool(hb[0] & _ARMED) and self._mode_ok(hb[1])


class ArduPilotSequence(FlightSequence):
    """ArduCopter: GUIDED, arm (retried while refused), NAV_TAKEOFF, wait for altitude."""

    autopilot_name = "ArduPilot"
    mode_name = "GUIDED"
    order = (Phase.WAITING_HEARTBEAT, Phase.SET_MODE, Phase.ARMING, Phase.TAKEOFF, Phase.FLYING)

    def _mode_ok(self, custom_mode: int) -> bool:
        return custom_mode == ARDUCOPTER_GUIDED

    def _mode_command(self) -> ModeCommand:
        return ModeCommand(mavlink.MAV_CMD_DO_SET_MODE,
                           (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), ARDUCOPTER_GUIDED),
                           "mode GUIDED")


class Px4Sequence(FlightSequence):
    """PX4: stream > 1 s, OFFBOARD, arm (retried while refused), climb with vz < 0."""

    autopilot_name = "PX4"
    mode_name = "OFFBOARD"
    order = (Phase.WAITING_HEARTBEAT, Phase.PRESTREAM, Phase.SET_MODE, Phase.ARMING,
             Phase.CLIMB, Phase.FLYING)

    def __init__(self, *, agent: int, altitude: float, prestream_s: float = 1.5,
                 climb_speed: float = 1.0, **kwargs: float) -> None:
        super().__init__(agent=agent, altitude=altitude, **kwargs)
        self.prestream_s = prestream_s
        self.climb_speed = climb_speed
        self._first_setpoint: float | None = None
        self._last_setpoint: float | None = None

    def note_setpoint_sent(self, now: float) -> None:
        if self._last_setpoint is None or now - self._last_setpoint > 0.5:
            self._first_setpoint = now  # the proof of life restarts after a gap
        self._last_setpoint = now

    @property
    def allows_setpoints(self) -> bool:
        return True  # offboard needs the stream before the switch; zero velocity is harmless

    @property
    def vz(self) -> float:
        return -self.climb_speed if self.phase is Phase.CLIMB else 0.0

    def step(self, now: float) -> list[ModeCommand]:
        if self.phase is Phase.PRESTREAM:
            first = self._first_setpoint
            if first is not None and now - first > self.prestream_s:
                self._advance(now)
            elif now - self._entered > self.stage_timeout:
                self._fail(f"setpoints not streamed for {self.prestream_s:g} s")
            return [] if self.phase is Phase.PRESTREAM else super().step(now)
        return super().step(now)

    def _mode_ok(self, custom_mode: int) -> bool:
        return px4_main_mode(custom_mode) == PX4_MAIN_MODE_OFFBOARD

    def _mode_command(self) -> ModeCommand:
        return ModeCommand(mavlink.MAV_CMD_DO_SET_MODE,
                           (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                            PX4_MAIN_MODE_OFFBOARD, 0.0),
                           "mode OFFBOARD")


def feed_message(sequence: FlightSequence, msg: mavlink.MAVLink_message, now: float) -> None:
    """Route a decoded message from the sequence's vehicle to its ``on_*`` inputs."""
    kind = msg.get_type()
    if kind == "HEARTBEAT":
        sequence.on_heartbeat(base_mode=msg.base_mode, custom_mode=msg.custom_mode, now=now)
    elif kind == "COMMAND_ACK":
        sequence.on_ack(command=msg.command, result=msg.result, now=now)
    elif kind == "STATUSTEXT":
        sequence.on_statustext(statustext(msg), now)
    elif kind == "GLOBAL_POSITION_INT":
        sequence.on_altitude(msg.relative_alt / 1000.0, now)


def statustext(msg: mavlink.MAVLink_message) -> str:
    """The text of a STATUSTEXT message as ``str``."""
    text = msg.text
    if isinstance(text, bytes | bytearray):
        text = bytes(text).rstrip(b"\x00").decode("utf-8", errors="replace")
    return str(text).rstrip("\x00")
