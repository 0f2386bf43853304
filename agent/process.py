"""``shapeform agent``: one agent as its own OS process on the bus (DESIGN.md §2), or
several agents in one process (``--id 1-10``, :func:`main_hosted`; issue 20).

Tick ``k``: publish State(k); wait for Gains(k) and every ``G_tri`` neighbour's State(k)
(lockstep: until they come; realtime: until a deadline inside the tick, then use the
newest); publish Command(k) = ``u_i(k)``; the vehicle moves ``z_i(k+1) = z_i(k) + dt u_i(k)``.
Data missing beyond the scenario's ``[bus]`` timeout puts the agent in HOLD (zero
velocity, a Status with the reason); fresh data resumes it. A (re)starting agent asks the
coordinator's snapshot where it was (:mod:`runtime.snapshot`). The run is
:class:`agent.run.AgentRun` on the one process skeleton (:mod:`runtime.process`,
:mod:`runtime.ticking`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from shapeform.agent.errors import AgentConfigError
from shapeform.agent.mavlink_vehicle import check_tick_mode
from shapeform.agent.run import AgentRun
from shapeform.protocols.keys import agent_sender
from shapeform.protocols.vocabulary import TickMode
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import TICK_ZENOH_RUNTIME, Build, serve, serve_many
from shapeform.runtime.ticking import lockstep_together, realtime_together, timing_problem
from shapeform.scenario import Scenario

__all__ = ["AgentConfig", "main", "main_hosted"]


@dataclass(frozen=True, kw_only=True)
class AgentConfig:
    """Everything one agent process needs (built by the CLI, or by tests directly).

    ``mode`` None means the scenario's ``[bus] mode``. Times are seconds.
    """

    scenario: Scenario
    agent: int  # 1-based id
    bus: BusConfig
    fleet: str
    mode: TickMode | None = None
    clocks: Clocks = field(default_factory=Clocks)
    stop: StopFlag = field(default_factory=StopFlag)
    republish_s: float = 0.15  # lockstep: re-publish the waiting State this often
    status_period_s: float = 1.0  # a Status (with reject counters) at least this often
    snapshot_timeout_s: float = 1.0
    startup_timeout_s: float = 120.0  # waiting for the coordinator and the neighbours
    vehicle_ready_timeout_s: float = 240.0  # mavlink: until the vehicle flies (arm-and-fly)
    linger_s: float = 3.0  # after the last tick: keep answering until the coordinator leaves
    deadline_fraction: float = 0.6  # realtime: wait this fraction of a tick for inputs
    connect_retry_s: float = 10.0

    def __post_init__(self) -> None:
        n = self.scenario.n
        if (
            isinstance(self.agent, bool)
            or not isinstance(self.agent, int)
            or not 1 <= self.agent <= n
        ):
            raise AgentConfigError(
                f"--id {self.agent!r}: the scenario {self.scenario.name!r} has agents 1..{n}"
            )
        names = ("republish_s", "status_period_s", "snapshot_timeout_s", "linger_s")
        problem = timing_problem(
            self.tick_mode, self.deadline_fraction, {k: getattr(self, k) for k in names}
        )
        if problem is not None:
            raise AgentConfigError(problem)
        check_tick_mode(self.scenario.vehicle.model, self.tick_mode)

    @property
    def tick_mode(self) -> TickMode:
        """ "lockstep" or "realtime"."""
        return self.mode or self.scenario.bus.mode


def _build(config: AgentConfig) -> Build:
    """Agent ``config.agent``'s run on a session: :class:`agent.run.AgentRun`, or in
    ``[control] coordination = "consensus"`` the coordinator-free
    :class:`agent.consensus_run.ConsensusAgentRun` (issue 17)."""
    if config.scenario.control.coordination == "consensus":
        from shapeform.agent.consensus_run import ConsensusAgentRun

        return lambda session: ConsensusAgentRun(config, session)
    return lambda session: AgentRun(config, session)


def main(config: AgentConfig) -> int:
    """Run agent ``config.agent`` until its last tick or SIGTERM/SIGINT; 0 on a clean end."""
    return serve(config, _build(config), zenoh_runtime=TICK_ZENOH_RUNTIME)


def main_hosted(config: AgentConfig, agents: Sequence[int]) -> int:
    """Run the agents ``agents`` in this one process (issue 20): one Zenoh session for all,
    each agent ``dataclasses.replace(config, agent=i)`` (the same scenario, bus, clocks and
    StopFlag) with its own run (:func:`runtime.process.serve_many`): with a coordinator
    all on one thread (:func:`runtime.ticking.realtime_together` or
    :func:`~runtime.ticking.lockstep_together`), in consensus mode each on its own.
    0 only if every agent ended cleanly, else the worst code; one id is :func:`main`."""
    ids = list(agents)
    if not ids or len(set(ids)) != len(ids):
        raise AgentConfigError(f"--id: give distinct agent ids, found {ids}")
    configs = [replace(config, agent=i) for i in ids]  # each id checked by __post_init__
    if len(configs) == 1:
        return main(configs[0])
    builds = [(agent_sender(c.agent), _build(c)) for c in configs]
    # with a coordinator the hosted agents tick on one thread (one wake-up per tick for the
    # process); consensus keeps one thread per agent
    coordinated = config.scenario.control.coordination != "consensus"
    together = None
    if coordinated:
        together = realtime_together if config.tick_mode == "realtime" else lockstep_together
    return serve_many(config, builds, zenoh_runtime=TICK_ZENOH_RUNTIME, together=together)
