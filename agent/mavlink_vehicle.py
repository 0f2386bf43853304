"""The agent's MAVLink vehicle: its position is the autopilot's, as the bridge reports it.

``[vehicle] model = "mavlink"`` (DESIGN.md §2): agent ``i`` reads its position from
``agent/<i>/vehicle`` (published by ``shapeform bridge`` from the autopilot's telemetry,
local NED about the scenario origin: x north, y east) instead of integrating a model; the
bridge streams its ``agent/<i>/cmd`` to the autopilot, so ``apply`` only remembers the
velocity. The agent HOLDs (zero velocity, a stated reason) while the feedback is older
than ``[mavlink] stale_after``, the bridge says the autopilot's heartbeat is lost, or its
``bridge/<i>/flight`` says the vehicle does not fly the setpoints (disarmed, not in
GUIDED/OFFBOARD, on the ground), with the bridge's reason.

Realtime only: lockstep waits for every message before the next tick, but an autopilot
flies on its own clock and cannot be stepped, so lockstep with mavlink vehicles is
refused (:func:`check_tick_mode`). An agent waits for its first feedback, and until its
vehicle flies the setpoints (``ready_timeout``, saying why every 5 s), before it announces
itself (its liveliness token): the fleet starts ticking from real positions, in the air.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import zenoh
from shapeform.agent.errors import AgentConfigError, VehicleError
from shapeform.agent.vehicle import Vehicle, make_vehicle
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import flight_key, vehicle_key
from shapeform.protocols.messages import FlightStatus
from shapeform.protocols.messages import Vehicle as VehicleMessage
from shapeform.protocols.vocabulary import PositionSource
from shapeform.runtime.bus import Received, Receiver
from shapeform.runtime.lifecycle import StopFlag

if TYPE_CHECKING:
    from shapeform.agent.process import AgentConfig

__all__ = ["LOCKSTEP_REFUSAL", "Feedback", "MavlinkVehicle", "check_tick_mode", "open_vehicle"]

_log = logging.getLogger(__name__)
_SAY_EVERY_S = 5.0  # while waiting for the vehicle to fly

#: Why a fleet of autopilots cannot run in lockstep.
LOCKSTEP_REFUSAL = (
    '[vehicle] model = "mavlink" needs --mode realtime: lockstep waits for every message '
    "before the next tick, but a real vehicle flies on its own clock and cannot be stepped"
)


def check_tick_mode(model: str, mode: str) -> None:
    """Refuse lockstep with mavlink vehicles (AgentConfigError with the reason)."""
    if model == "mavlink" and mode == "lockstep":
        raise AgentConfigError(LOCKSTEP_REFUSAL)


@dataclass(frozen=True)
class Feedback:
    """The newest vehicle feedback: position (m, north/east), when it arrived, heartbeat."""

    x: float
    y: float
    received: float  # s, the agent's monotonic clock
    heartbeat_ok: bool
    sysid: int


class MavlinkVehicle:
    """Position from ``agent/<i>/vehicle``; the command goes out on ``agent/<i>/cmd``."""

    source: PositionSource = "vehicle"

    def __init__(
        self,
        agent: int,
        *,
        stale_after: float,
        placeholder: tuple[float, float],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(stale_after) and stale_after > 0):
            raise VehicleError(f"stale_after must be a positive number of s, found {stale_after!r}")
        self.agent = agent
        self.placeholder = (float(placeholder[0]), float(placeholder[1]))
        self.stale_after = float(stale_after)
        self.clock = clock
        self.received = 0
        self._cond = threading.Condition()
        self._last: Feedback | None = None
        self._flight: FlightStatus | None = None
        self._v = (0.0, 0.0)
        self._subs: list[zenoh.Subscriber[None]] = []

    def subscribe(self, session: zenoh.Session, inbox: Inbox, *, fleet: str) -> None:
        """Listen on ``agent/<i>/vehicle`` and ``bridge/<i>/flight`` (through ``inbox``:
        foreign or forged messages are dropped)."""
        for key in (vehicle_key(fleet, self.agent), flight_key(fleet, self.agent)):
            self._subs.append(session.declare_subscriber(key, Receiver(inbox, self.on_message)))

    def on_message(self, rx: Received) -> None:
        """A validated message (zenoh's thread)."""
        msg = rx.msg
        if isinstance(msg, VehicleMessage) and msg.agent == self.agent:
            self.update(msg.x, msg.y, heartbeat_ok=msg.heartbeat_ok, sysid=msg.sysid)
        elif isinstance(msg, FlightStatus) and msg.agent == self.agent:
            self.update_flight(msg)

    def update_flight(self, msg: FlightStatus) -> None:
        """The bridge's newest word on whether the vehicle flies the setpoints."""
        with self._cond:
            self._flight = msg
            self._cond.notify_all()

    def update(self, x: float, y: float, *, heartbeat_ok: bool, sysid: int) -> None:
        with self._cond:
            self._last = Feedback(float(x), float(y), self.clock(), bool(heartbeat_ok), sysid)
            self.received += 1
            self._cond.notify_all()

    def wait_first(self, *, timeout: float, stop: StopFlag) -> bool:
        """Block until the first feedback (True), or ``timeout`` s or a stop (False)."""
        deadline = self.clock() + timeout
        with self._cond:
            while self._last is None and not stop.is_set():
                left = deadline - self.clock()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
            return self._last is not None

    def wait_flying(self, *, timeout: float, stop: StopFlag) -> str | None:
        """Block until the bridge says the vehicle flies the setpoints (None), or return why
        it does not after ``timeout`` s (a stop request: None). Says why every 5 s."""
        start = self.clock()
        say = start + _SAY_EVERY_S
        while not stop.is_set():
            why = self.hold_reason()
            if why is None:
                return None
            with self._cond:
                failed = None if self._flight is None else self._flight.error
            if failed is not None:  # arm-and-fly gave up: it will not fly
                return failed
            now = self.clock()
            if now - start >= timeout:
                return why
            if now >= say:
                say = now + _SAY_EVERY_S
                _log.info(
                    "agent-%d: waiting for its vehicle to fly the setpoints (%.0f s of %.0f): %s",
                    self.agent,
                    now - start,
                    timeout,
                    why,
                )
            with self._cond:
                self._cond.wait(0.1)
        return None

    def position(self) -> tuple[float, float]:
        """The newest reported position; ``placeholder`` before any (the agent holds then)."""
        with self._cond:
            if self._last is None:
                return self.placeholder
            return self._last.x, self._last.y

    def velocity(self) -> tuple[float, float]:
        """The velocity last commanded (the autopilot's own is in agent/<i>/vehicle)."""
        return self._v

    def apply(self, vx: float, vy: float, *, dt: float) -> None:
        """Remember the command: the bridge streams it from ``agent/<i>/cmd``."""
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise VehicleError(f"velocity must be finite, found ({vx!r}, {vy!r})")
        self._v = (float(vx), float(vy))

    def hold_reason(self) -> str | None:
        """Why the agent must hold: no, stale, or heartbeat-lost feedback, or a vehicle that
        does not fly the setpoints; None when it flies them on fresh feedback."""
        with self._cond:
            last, flight = self._last, self._flight
        if last is None:
            return f"no vehicle feedback on agent/{self.agent}/vehicle yet"
        age = self.clock() - last.received
        if age > self.stale_after:
            return f"vehicle feedback is {age:.2f} s old (stale after {self.stale_after:g} s)"
        if not last.heartbeat_ok:
            return f"autopilot heartbeat lost (sysid {last.sysid}), says the bridge"
        if flight is None:
            return f"no flight status on bridge/{self.agent}/flight yet"
        if not flight.accepts_setpoints:
            return f"vehicle (sysid {flight.sysid}) does not fly the setpoints: {flight.reason}"
        return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []


def open_vehicle(config: AgentConfig, session: zenoh.Session, inbox: Inbox) -> Vehicle:
    """The agent's vehicle: the kinematic model at (0, 0) (placed later by ``resume_from``),
    or a MavlinkVehicle once its first feedback arrived (VehicleError after
    ``startup_timeout_s`` without one; a stop request ends the wait early)."""
    sc = config.scenario
    if sc.vehicle.model != "mavlink":
        return make_vehicle(sc.vehicle.model, 0.0, 0.0, max_speed=sc.control.law.max_speed)
    check_tick_mode(sc.vehicle.model, config.tick_mode)
    start = sc.initial[config.agent - 1]
    vehicle = MavlinkVehicle(
        config.agent,
        stale_after=sc.mavlink.stale_after,
        placeholder=(float(start[0]), float(start[1])),
        clock=config.clocks.monotonic,
    )
    vehicle.subscribe(session, inbox, fleet=config.fleet)
    if (
        not vehicle.wait_first(timeout=config.startup_timeout_s, stop=config.stop)
        and not config.stop.is_set()
    ):
        vehicle.close()
        raise VehicleError(
            f"agent-{config.agent}: no feedback on {vehicle_key(config.fleet, config.agent)} "
            f"within {config.startup_timeout_s:g} s: is `shapeform bridge` running, and is "
            f"the autopilot with sysid of agent {config.agent} reporting its position?"
        )
    why = vehicle.wait_flying(timeout=config.vehicle_ready_timeout_s, stop=config.stop)
    if why is not None:
        vehicle.close()
        raise VehicleError(
            f"agent-{config.agent}: its vehicle did not fly the setpoints within "
            f"{config.vehicle_ready_timeout_s:g} s: {why} (arm it, take off and set GUIDED / "
            "OFFBOARD, or run the bridge with --arm-and-fly)"
        )
    return vehicle
