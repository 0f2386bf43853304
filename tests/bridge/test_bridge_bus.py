"""The bridge's bus glue without a network: messages it builds, what it does with them."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Any

import pytest
from bridge_helpers import fly
from shapeform.bridge.bus import BridgeBus, setpoint_fields, vehicle_fields
from shapeform.bridge.core import STOPPING, SentSetpoint
from shapeform.bridge.geodetic import ned_to_geodetic
from shapeform.bridge.outbox import Outbox
from shapeform.protocols.codec import Stamper, encode
from shapeform.protocols.errors import MessageError
from shapeform.protocols.messages import Command, FlightStatus, Message, Setpoint, Status, Vehicle
from shapeform.runtime.bus import Received
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from test_bridge_core import ORIGIN, URL, decode, heartbeat, make_core, position, vehicle

HASH = "ab12"
FLEET = "t"


class StubSession:
    """Stands in for a zenoh session: records the subscriber it is asked for."""

    def __init__(self) -> None:
        self.subscribed: list[str] = []

    def declare_subscriber(self, key: str, _callback: object) -> StubSession:
        self.subscribed.append(key)
        return self

    def undeclare(self) -> None:
        return None


@dataclass(frozen=True)
class StandInConfig:
    """What the bridge's bus side reads (``bridge.bus.BridgeBusConfig``), no network."""

    n: int
    fleet: str = FLEET
    bus: BusConfig = BusConfig()
    clocks: Clocks = Clocks(monotonic=lambda: 0.0)
    stop: StopFlag = field(default_factory=StopFlag)
    status_period_s: float = 1.0
    connect_retry_s: float = 0.0

    @property
    def scenario(self) -> SimpleNamespace:
        return SimpleNamespace(hash=HASH, n=self.n)


class StubPublisher:
    def __init__(self, *, fail: bool = False) -> None:
        self.sent: list[tuple[str, Message]] = []
        self.fail = fail

    def put(self, key: str, msg: Message) -> None:
        if self.fail:
            raise MessageError("refused")
        encode(msg)  # what the real Publisher validates
        self.sent.append((key, msg))

    def of(self, msg_type: type[Message]) -> list[Any]:
        return [m for _, m in self.sent if isinstance(m, msg_type)]


def make_bus(n: int = 2, *, fail: bool = False) -> tuple[BridgeBus, StubPublisher, StubSession]:
    session, pub = StubSession(), StubPublisher(fail=fail)
    bus = BridgeBus(
        StandInConfig(n),  # type: ignore[arg-type]
        session,  # type: ignore[arg-type]
        make_core(n),
        publisher=pub,
        threaded=False,
    )
    return bus, pub, session


def command(agent: int, vx: float, vy: float, *, tick: int) -> Received:
    key = f"shapeform/{FLEET}/agent/{agent}/cmd"
    msg = Stamper(f"agent-{agent}", HASH).make(
        Command, key=key, tick=tick, agent=agent, vx=vx, vy=vy, saturated=False, hold=False
    )
    return Received(key, msg, encode(msg), 0)


SENT = SentSetpoint(1.0, 2, 7, URL, 0.5, -0.25, 0.0, None, "", False, 0.01, 1000)


@pytest.mark.parametrize(
    ("hold", "detail", "stale", "reason"),
    [
        (None, "", False, None),
        (
            "stale-command",
            "agent 2: command is 0.61 s old (stale after 0.5 s)",
            True,
            "agent 2: command is 0.61 s old (stale after 0.5 s)",
        ),
        (STOPPING, "agent 2: bridge stopping", True, "agent 2: bridge stopping"),
    ],
)
def test_setpoint_message_of_a_sent_setpoint(
    hold: str | None, detail: str, stale: bool, reason: str | None
) -> None:
    sent = replace(
        SENT, hold=hold, detail=detail, vx=0.0 if hold else 0.5, vy=0.0 if hold else -0.25
    )
    msg = Stamper("bridge", HASH).make(Setpoint, key="k", tick=3, **setpoint_fields(sent))
    encode(msg)
    assert (msg.agent, msg.sysid, msg.type_mask, msg.frame, msg.vz) == (2, 7, 3527, 1, 0.0)
    assert (msg.stale, msg.reason) == (stale, reason)


def test_vehicle_message_of_a_report_and_its_heartbeat_override() -> None:
    core = make_core(1)
    enc = vehicle(1)
    core.receive(heartbeat(enc), 0.0, endpoint=URL)
    point = ned_to_geodetic(3.0, -4.0, -10.0, origin=ORIGIN)
    report = core.receive(position(enc, point, rel=10.0), 0.1, endpoint=URL).reports[0]
    msg = Stamper("bridge", HASH).make(Vehicle, key="k", tick=0, **vehicle_fields(report))
    encode(msg)
    assert (msg.x, msg.y, msg.z) == pytest.approx((3.0, -4.0, -10.0), abs=0.01)
    assert msg.heartbeat_ok and msg.lat_deg == pytest.approx(point.lat_deg)
    assert vehicle_fields(report, heartbeat_ok=False)["heartbeat_ok"] is False


def test_commands_reach_the_core_and_set_the_header_ticks() -> None:
    bus, pub, session = make_bus()
    assert session.subscribed == [f"shapeform/{FLEET}/agent/*/cmd"]
    fly(bus.core, 1, 2)
    bus._on_command(command(2, 0.75, -0.5, tick=41))
    out = bus.core.step(0.0)
    got = {
        m.target_system: (m.vx, m.vy)
        for m in decode([p.data for p in out.packets if p.kind == "setpoint"])
    }
    assert got == {1: (0.0, 0.0), 2: (0.75, -0.5)}
    for sent in out.setpoints:
        bus.on_setpoint(sent)
    setpoints = {m.agent: m for m in pub.of(Setpoint)}
    assert setpoints[1].stale and "no command received yet" in (setpoints[1].reason or "")
    assert (setpoints[2].tick, setpoints[2].stale, setpoints[2].vx) == (41, False, 0.75)
    assert bus.state() == ("hold", "agent 1: no command received yet")


def test_lost_heartbeat_reaches_the_agent_and_the_status() -> None:
    bus, pub, _ = make_bus(1)
    enc = vehicle(1)
    bus.core.step(0.0)
    bus.core.receive(heartbeat(enc) + position(enc, ORIGIN), 0.1, endpoint=URL)
    bus.core.step(3.5)  # heartbeat_timeout 3 s
    for event in bus.core.drain_events():
        bus.on_event(event)
    lost = pub.of(Vehicle)
    assert len(lost) == 1 and lost[0].heartbeat_ok is False  # the last position, flagged
    status = next(s for s in pub.of(Status) if s.extra["event"] == "heartbeat-lost")
    assert status.state == "error"
    assert "agent 1 (sysid 1): no heartbeat for 3.4 s" in (status.reason or "")
    bus.publish_flights()
    (flight,) = pub.of(FlightStatus)
    assert (flight.lost, flight.heartbeat, flight.accepts_setpoints) == (True, "lost", False)
    assert flight.reason == "HEARTBEAT of sysid 1 lost" and flight.lost_t_ns is not None


def test_flight_status_is_published_on_change_and_says_why_not_flying() -> None:
    bus, pub, _ = make_bus(1)
    enc = vehicle(1)
    bus.core.receive(heartbeat(enc) + position(enc, ORIGIN), 0.1, endpoint=URL)
    bus.publish_flights()
    bus.publish_flights()  # unchanged: not published again
    (first,) = pub.of(FlightStatus)
    assert (first.agent, first.sysid, first.autopilot, first.armed, first.mode) == (
        1,
        1,
        "ardupilot",
        False,
        "STABILIZE",
    )
    assert first.reason == "disarmed, in STABILIZE, not GUIDED, on the ground"
    assert not first.accepts_setpoints and not first.flew
    assert bus.state() == ("hold", "agent 1: disarmed, in STABILIZE, not GUIDED, on the ground")
    fly(bus.core, 1, now=0.2)
    bus.publish_flights()
    second = pub.of(FlightStatus)[-1]
    assert (second.accepts_setpoints, second.reason, second.mode) == (True, None, "GUIDED")
    assert bus.state() == ("running", None)


def test_publish_errors_are_counted_not_raised() -> None:
    bus, _, _ = make_bus(1, fail=True)
    bus.on_setpoint(replace(SENT, agent=1, sysid=1))
    bus.status("running")
    assert bus.outbox.errors == 2


def test_outbox_publishes_in_order_off_the_caller_thread_and_counts_overflow() -> None:
    gate = threading.Event()

    class Slow(StubPublisher):
        def put(self, key: str, msg: Message) -> None:
            gate.wait(5.0)
            super().put(key, msg)

    pub = Slow()
    box = Outbox(pub, maxsize=3)
    msgs = [
        Stamper("bridge", HASH).make(Status, key="k", tick=k, state="running") for k in range(6)
    ]
    for m in msgs:
        box.put("k", m)  # returns at once although the publisher is stuck
    gate.set()
    box.close()
    assert 1 <= box.dropped <= 3 and [m.tick for _, m in pub.sent] == sorted(
        m.tick for _, m in pub.sent
    )
    assert len(pub.sent) + box.dropped == 6


def test_final_zero_reaches_every_vehicle_whatever_was_commanded() -> None:
    core = make_core(3)
    core.step(0.0)
    core.set_command(2, 1.0, 1.0, 0.0)
    out = core.final_zero(0.01)
    msgs = decode([p.data for p in out.packets])
    assert sorted(m.target_system for m in msgs) == [1, 2, 3]
    assert all(
        (m.vx, m.vy, m.vz, m.type_mask, m.coordinate_frame) == (0, 0, 0, 3527, 1) for m in msgs
    )
    assert {s.hold for s in out.setpoints} == {STOPPING}
