"""``shapeform coordinator``: the global scale and weights, as its own OS process (DESIGN.md §2).

Subscribes to every agent's State; for tick ``k`` publishes Gains(k) (tick, mode, scale,
weights ``w`` per G_tri edge, per-axis gains as a flat 2n list, hold flag, missing
agents). Lockstep: once it holds every State(k). Realtime: on its clock at ``epoch + k dt``
(plus a short wait for the States of k), with the newest States, naming the agents whose
State is missing and holding when any is stale. A restarted coordinator learns the
current tick (and the realtime epoch) from the agents' States; a restarting agent learns
where it was from the snapshot queryable (:mod:`runtime.snapshot`). The run is
:class:`coordinator.run.CoordinatorRun` on the one process skeleton
(:mod:`runtime.process`, :mod:`runtime.ticking`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shapeform.coordinator.errors import CoordinatorConfigError
from shapeform.coordinator.run import CoordinatorRun
from shapeform.formation import FormationLaw
from shapeform.protocols.vocabulary import TickMode
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import TICK_ZENOH_RUNTIME, serve
from shapeform.runtime.ticking import timing_problem
from shapeform.scenario import Scenario
from shapeform.scenario.law import law_for

__all__ = ["CoordinatorConfig", "main"]


@dataclass(frozen=True, kw_only=True)
class CoordinatorConfig:
    """Everything the coordinator process needs. ``law`` None: ``law_for(scenario)``."""

    scenario: Scenario
    bus: BusConfig
    fleet: str
    mode: TickMode | None = None
    law: FormationLaw | None = None
    clocks: Clocks = field(default_factory=Clocks)
    stop: StopFlag = field(default_factory=StopFlag)
    republish_s: float = 0.15  # lockstep: re-publish the last Gains this often while waiting
    status_period_s: float = 1.0
    deadline_fraction: float = 0.4  # realtime: wait this fraction of a tick for the States
    start_lead_s: float = 0.5  # realtime: tick 0 starts this long after every agent is up
    startup_timeout_s: float = 120.0
    end_wait_s: float = 3.0  # after the last Gains: wait this long for the final States
    connect_retry_s: float = 10.0

    def __post_init__(self) -> None:
        names = ("republish_s", "status_period_s", "start_lead_s", "end_wait_s")
        problem = timing_problem(
            self.tick_mode, self.deadline_fraction, {k: getattr(self, k) for k in names}
        )
        if problem is not None:
            raise CoordinatorConfigError(problem)

    @property
    def tick_mode(self) -> TickMode:
        """ "lockstep" or "realtime"."""
        return self.mode or self.scenario.bus.mode


def main(config: CoordinatorConfig) -> int:
    """Run the coordinator until the last tick or SIGTERM/SIGINT; 0 on a clean end."""
    law = config.law or law_for(config.scenario)
    return serve(
        config,
        lambda session: CoordinatorRun(config, law, session),
        zenoh_runtime=TICK_ZENOH_RUNTIME,
    )
