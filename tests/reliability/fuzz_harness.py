"""In-process harness of the fuzz campaign: the real decode path and the real bus handlers.

Each :class:`Role` is one subscribing process (agent 1, its MAVLink vehicle feedback, the
coordinator, the localizer, the bridge) built without a zenoh session: its real ``Inbox``,
its real ``Receiver`` and its real handler method (``AgentRun._on_state`` ...), bound to an
instance that carries only the attributes that handler touches. A clean stream of ticks
0..TICKS-1 is fed first; what the role would command next (:meth:`Role.decision`) is the
baseline that garbage must not change. ``feed(key, payload)`` goes through a stand-in zenoh
sample, exactly as a subscriber callback receives it. Also used by
``benchmarks/reliability.py``.
"""

from __future__ import annotations

import json
import threading
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
from shapeform.agent.core import AgentCore
from shapeform.agent.mavlink_vehicle import MavlinkVehicle
from shapeform.agent.run import AgentRun
from shapeform.bridge.bus import BridgeBus
from shapeform.bridge.config import BridgeConfig
from shapeform.bridge.core import BridgeCore
from shapeform.bridge.geodetic import GeoPoint
from shapeform.coordinator.core import CoordinatorCore
from shapeform.coordinator.run import CoordinatorRun
from shapeform.localizer.grouping import TickGrouper
from shapeform.localizer.process import Localizer
from shapeform.protocols.codec import Inbox, Stamper, encode
from shapeform.protocols.keys import bearing_key, cmd_key, gains_key, state_key, vehicle_key
from shapeform.protocols.messages import Bearing, Command, Gains, Message, State, Vehicle
from shapeform.runtime.bus import Receiver
from shapeform.runtime.snapshot import SnapshotStore
from shapeform.scenario import Scenario, load_scenario
from shapeform.scenario.law import law_for

from tests.helpers import REPO

__all__ = ["TICKS", "FLEET", "Role", "Stream", "roles", "scenario"]

TICKS = 10
FLEET = "paper-e1"
_ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)


def scenario() -> Scenario:
    """Paper E1 with a target (so bearings are meaningful)."""
    return load_scenario(REPO / "scenarios" / "paper-e1.toml")


class _Sample:
    """Stands in for a zenoh.Sample: key_expr, kind, payload.to_bytes() (what Receiver reads)."""

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.kind = zenoh.SampleKind.PUT
        self.payload = types.SimpleNamespace(to_bytes=lambda: payload)


@dataclass
class Stream:
    """The clean messages of every publisher, with their stampers (for replays and forgeries)."""

    sc: Scenario
    messages: list[tuple[str, Message]]
    stampers: dict[str, Stamper]

    @classmethod
    def build(cls, sc: Scenario) -> Stream:
        stampers = {
            f"agent-{i}": Stamper(f"agent-{i}", sc.hash, boot=100 + i, clock_ns=lambda: 10**18)
            for i in range(1, sc.n + 1)
        }
        stampers["coordinator"] = Stamper("coordinator", sc.hash, boot=7, clock_ns=lambda: 10**18)
        stampers["bridge"] = Stamper("bridge", sc.hash, boot=9, clock_ns=lambda: 10**18)
        law = law_for(sc)
        z = sc.initial.copy()
        out: list[tuple[str, Message]] = []
        core = CoordinatorCore(law)
        for k in range(TICKS):
            for i in range(1, sc.n + 1):
                st, key = stampers[f"agent-{i}"], state_key(FLEET, i)
                out.append(
                    (
                        key,
                        st.make(
                            State,
                            key=key,
                            tick=k,
                            agent=i,
                            x=float(z[i - 1, 0]),
                            y=float(z[i - 1, 1]),
                            vx=0.0,
                            vy=0.0,
                            hold=False,
                        ),
                    )
                )
                bkey = bearing_key(FLEET, i)
                out.append(
                    (
                        bkey,
                        st.make(
                            Bearing,
                            key=bkey,
                            tick=k,
                            agent=i,
                            x=float(z[i - 1, 0]),
                            y=float(z[i - 1, 1]),
                            bearing_rad=0.1 * i,
                            sigma_rad=0.0174,
                        ),
                    )
                )
                ckey = cmd_key(FLEET, i)
                out.append(
                    (
                        ckey,
                        st.make(
                            Command,
                            key=ckey,
                            tick=k,
                            agent=i,
                            vx=0.01 * i,
                            vy=-0.01,
                            saturated=False,
                            hold=False,
                            gains_tick=k,
                        ),
                    )
                )
                vkey = vehicle_key(FLEET, i)
                out.append(
                    (
                        vkey,
                        stampers["bridge"].make(
                            Vehicle,
                            key=vkey,
                            tick=k,
                            agent=i,
                            sysid=i,
                            x=float(z[i - 1, 0]),
                            y=float(z[i - 1, 1]),
                            z=-10.0,
                            vx=0.0,
                            vy=0.0,
                            vz=0.0,
                        ),
                    )
                )
            fields = core.gains_fields(z)
            gkey = gains_key(FLEET)
            out.append(
                (
                    gkey,
                    stampers["coordinator"].make(
                        Gains, key=gkey, tick=k, hold=False, missing=[], **fields
                    ),
                )
            )
            z = z + 0.01 * sc.control.dt
        return cls(sc, out, stampers)

    def last(self, key: str) -> Message:
        return [m for k, m in self.messages if k == key][-1]


class Role:
    """One subscribing process: its keys, the real Receiver+handler, and its decision."""

    def __init__(
        self,
        name: str,
        keys: list[str],
        inbox: Inbox,
        handler: Callable[[Any], None] | None,
        decision: Callable[[], Any],
        drain: Callable[[], None] | None = None,
    ) -> None:
        self.name = name
        self.keys = keys
        self.inbox = inbox
        self.receiver = Receiver(inbox, handler)
        self.decision = decision
        self._drain = drain
        self.fed = 0

    def feed(self, key: str, payload: bytes) -> None:
        self.receiver(_Sample(key, payload))
        if self._drain is not None:
            self._drain()
        self.fed += 1

    def rejects(self) -> int:
        return sum(self.inbox.counts().values())


def _agent_role(sc: Scenario) -> Role:
    run: Any = object.__new__(AgentRun)
    run.core = AgentCore(1, sc.graph, sc.control.law)
    run.cond = threading.Condition()
    run.inbox = Inbox(FLEET, sc.hash, n_agents=sc.n)
    run.awaiting = None
    keys = [state_key(FLEET, j) for j in run.core.neighbours] + [gains_key(FLEET)]

    def on_any(rx: Any) -> None:  # the agent subscribes each key with its own handler
        (run._on_gains if isinstance(rx.msg, Gains) else run._on_state)(rx)

    def decision() -> Any:
        inputs = run.core.newest_inputs(TICKS, stale_ticks=sc.bus.stale_ticks)
        return inputs.hold_reason, run.core.velocity(tuple(sc.initial[0]), inputs)

    return Role("agent-1", keys, run.inbox, on_any, decision)


def _vehicle_role(sc: Scenario) -> Role:
    """Agent 1's ``[vehicle] model = "mavlink"`` feedback (agent/1/vehicle, from the bridge)."""
    vehicle = MavlinkVehicle(
        1, stale_after=sc.mavlink.stale_after, placeholder=(0.0, 0.0), clock=lambda: 1.0
    )
    inbox = Inbox(FLEET, sc.hash, n_agents=sc.n)

    def decision() -> Any:  # the position the agent flies from, and whether it must hold
        return vehicle.position(), vehicle.hold_reason(), vehicle.received

    return Role("agent-1 vehicle", [vehicle_key(FLEET, 1)], inbox, vehicle.on_message, decision)


def _coordinator_role(sc: Scenario) -> Role:
    run: Any = object.__new__(CoordinatorRun)
    run.core = CoordinatorCore(law_for(sc))
    run.cond = threading.Condition()
    run.inbox = Inbox(FLEET, sc.hash, n_agents=sc.n)
    run.dt_ns = int(round(sc.control.dt * 1e9))
    run.snapshot = SnapshotStore(FLEET, lambda: ("k", b"{}"))

    def decision() -> Any:
        return run.core.newest_tick(), json.dumps(
            run.core.gains_fields(run.core.newest_positions())
        )

    return Role(
        "coordinator",
        [state_key(FLEET, i) for i in range(1, sc.n + 1)],
        run.inbox,
        run._on_state,
        decision,
    )


def _localizer_role(sc: Scenario) -> Role:
    loc: Any = object.__new__(Localizer)
    loc.inbox = Inbox(FLEET, sc.hash, n_agents=sc.n)
    loc.receiver = Receiver(loc.inbox)
    loc.grouper = TickGrouper(sc.n, grace_s=1e9)
    loc._drops = {}
    loc.config = types.SimpleNamespace(poll_s=0.0, clock=lambda: 0.0)
    role = Role(
        "localizer",
        [bearing_key(FLEET, i) for i in range(1, sc.n + 1)],
        loc.inbox,
        None,
        lambda: (repr(loc.grouper._open), dict(loc._drops)),
        drain=loc._drain,
    )
    role.receiver = loc.receiver  # the localizer's own queueing Receiver, drained by its loop
    return role


def _bridge_role(sc: Scenario) -> Role:
    cfg = BridgeConfig.for_fleet(sc.n, max_speed=2.0, origin=_ORIGIN, url="udpout:127.0.0.1:14550")
    bus: Any = object.__new__(BridgeBus)
    bus.core = BridgeCore(cfg)
    bus._lock = threading.Lock()
    bus._ticks = {}
    bus.clock = lambda: 1.0
    bus.inbox = Inbox(FLEET, sc.hash, n_agents=sc.n)

    def decision() -> Any:
        return [bus.core._gate.resolve(a, 1.0) for a in range(1, sc.n + 1)], dict(bus._ticks)

    return Role(
        "bridge",
        [cmd_key(FLEET, i) for i in range(1, sc.n + 1)],
        bus.inbox,
        bus._on_command,
        decision,
    )


def roles(stream: Stream) -> list[Role]:
    """Every subscribing role, fed the clean stream on its keys."""
    out = [
        _agent_role(stream.sc),
        _vehicle_role(stream.sc),
        _coordinator_role(stream.sc),
        _localizer_role(stream.sc),
        _bridge_role(stream.sc),
    ]
    for role in out:
        for key, msg in stream.messages:
            if key in role.keys:
                role.feed(key, encode(msg))
        role.fed = 0
    return out
