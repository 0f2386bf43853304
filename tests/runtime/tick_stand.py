"""The stand-in process config of the hosted-run tests (test_serve_many,
test_realtime_together, test_lockstep_together): what :class:`runtime.ticking.TickProcess`
(and so :class:`runtime.process.BusProcess`) reads, on a real zenoh peer session; each
test sets the scenario size, timing and tick mode it needs."""

from __future__ import annotations

from dataclasses import dataclass, field

from shapeform.protocols.vocabulary import TickMode
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag


@dataclass(frozen=True)
class StandControl:
    dt: float = 0.01


@dataclass(frozen=True)
class StandBusTable:
    stale_s: float = 5.0
    stale_ticks: int = 5


@dataclass(frozen=True)
class StandScenario:
    hash: str = "0123456789abcdef"
    n: int = 3
    ticks: int = 20
    control: StandControl = field(default_factory=StandControl)
    bus: StandBusTable = field(default_factory=StandBusTable)


@dataclass(frozen=True)
class StandConfig:
    scenario: StandScenario = field(default_factory=StandScenario)
    bus: BusConfig = field(default_factory=lambda: BusConfig(mode="peer"))
    fleet: str = "together"
    clocks: Clocks = field(default_factory=Clocks)
    stop: StopFlag = field(default_factory=StopFlag)
    status_period_s: float = 1.0
    connect_retry_s: float = 0.0
    republish_s: float = 0.1
    deadline_fraction: float = 0.4
    tick_mode: TickMode = "realtime"
