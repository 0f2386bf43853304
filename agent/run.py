"""One agent's run on the bus: its subscriptions, messages and tick hooks (DESIGN.md §2).

:class:`AgentRun` is the agent's :class:`~runtime.ticking.TickProcess`: the skeleton runs
the clock, the waits, HOLD and Status; this class feeds :class:`agent.core.AgentCore` from
the bus, publishes State / Command / Bearing, moves the vehicle, and places it where the
coordinator's snapshot says it was (:mod:`runtime.snapshot`). :class:`AgentBase` holds what
it shares with the consensus agent (``agent.consensus_run``).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, TypeVar

import zenoh
from shapeform.agent.core import AgentCore, Inputs, gains_problem
from shapeform.agent.mavlink_vehicle import open_vehicle
from shapeform.agent.vehicle import Vehicle, make_vehicle
from shapeform.formation.errors import BearingSensorError
from shapeform.formation.sensing import BearingSensor
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import (
    agent_sender,
    agent_status_key,
    bearing_key,
    cmd_key,
    gains_key,
    state_key,
)
from shapeform.protocols.messages import Bearing, Command, Gains, State
from shapeform.protocols.vocabulary import TEXT_MAX
from shapeform.runtime.bus import Received
from shapeform.runtime.process import StatusExtra
from shapeform.runtime.snapshot import Snapshot, query_snapshot
from shapeform.runtime.ticking import TickProcess

if TYPE_CHECKING:
    from shapeform.agent.process import AgentConfig

__all__ = ["AgentBase", "AgentRun", "lockstep_reason"]

Ready = TypeVar("Ready")

_REALTIME_RETRY_S = 0.2  # realtime: ask the snapshot again this often until the epoch is fixed


def lockstep_reason(tick: int, agents: list[int], gains: str | None, waited_s: float) -> str:
    """The HOLD reason of a lockstep wait, naming what is missing (stable while it waits)."""
    if agents:
        names = ", ".join(f"agent-{j}" for j in agents)
        return f"stale state from {names} (none for tick {tick} after {waited_s:.1f} s)"
    if gains == "no gains":
        return f"no gains for tick {tick} after {waited_s:.1f} s"
    return f"{gains} (tick {tick}, {waited_s:.1f} s)"


class AgentBase(TickProcess[Ready]):
    """What every agent's run shares (:class:`AgentRun`; ``agent.consensus_run`` in consensus
    mode): Bearing and Command out, its Status extra, the vehicle on an overrun and at the
    end. ``Ready`` is what its lockstep waits find."""

    vehicle: Vehicle

    def __init__(self, config: AgentConfig, session: zenoh.Session) -> None:
        """The agent's sender, Status key, own keys and bearing sensor (the subclass adds
        its core, vehicle and subscriptions, then goes live)."""
        super().__init__(
            config,
            session,
            sender=agent_sender(config.agent),
            status_key=agent_status_key(config.fleet, config.agent),
        )
        sc = config.scenario
        self.cfg = config
        self.state_key = state_key(config.fleet, config.agent)
        self.cmd_key = cmd_key(config.fleet, config.agent)
        self.bearing_key = bearing_key(config.fleet, config.agent)
        self.sensor = (
            None
            if sc.target is None
            else BearingSensor.from_target(sc.target, agent_id=config.agent)
        )
        self._bearing_tick = -1  # one bearing per tick, however often State(tick) is re-published

    def _publish_bearing(self, tick: int, x: float, y: float, sensor: BearingSensor) -> None:
        try:
            theta = sensor.measure((x, y))
        except BearingSensorError as exc:  # e.g. the vehicle sits on the target
            self.log.warning("%s: no bearing at tick %d: %s", self.sender, tick, exc)
            return
        msg = self.stamper.make(
            Bearing,
            key=self.bearing_key,
            tick=tick,
            agent=self.cfg.agent,
            x=x,
            y=y,
            bearing_rad=theta,
            sigma_rad=sensor.sigma_rad,
        )
        self.pub.put(self.bearing_key, msg)

    def publish_command(
        self,
        tick: int,
        vx: float,
        vy: float,
        *,
        saturated: bool,
        gains_tick: int | None,
        filtered: bool = False,
    ) -> None:
        reason, key = self.hold_reason, self.cmd_key
        held = reason is not None
        msg = self.stamper.make(
            Command,
            key=key,
            tick=tick,
            agent=self.cfg.agent,
            vx=0.0 if held else vx,
            vy=0.0 if held else vy,
            saturated=saturated and not held,
            hold=held,
            reason=None if reason is None else reason[:TEXT_MAX],
            gains_tick=gains_tick,
            safety=filtered and not held,
        )
        self.pub.put(key, msg)

    def status_extra(self) -> StatusExtra:
        x, y = self.vehicle.position()
        return {"mode": self.mode, "x": x, "y": y, "accepted": self.accepted}

    def realtime_late(self, tick: int, behind: int) -> None:
        """The vehicle kept its last velocity only until that command went stale
        (``stale_ticks``), then held, as an autopilot does whose setpoint stream stops;
        never the stale command for the whole gap."""
        vx, vy = self.vehicle.velocity()
        keep = min(behind, self.stale_ticks)
        self.vehicle.apply(vx, vy, dt=keep * self.dt)
        if behind > keep:
            self.vehicle.apply(0.0, 0.0, dt=(behind - keep) * self.dt)
        super().realtime_late(tick, behind)

    def release(self) -> None:
        self.vehicle.close()

    def peers(self) -> list[str]:
        """The senders whose liveliness tokens :meth:`start` waits for."""
        raise NotImplementedError

    def start(self) -> str | None:
        """Wait for the :meth:`peers`' liveliness tokens."""
        timeout = self.cfg.startup_timeout_s
        missing = self.presence.wait_for(self.peers(), stop=self.stop, timeout=timeout)
        if not missing or self.stop.is_set():
            return None
        names = ", ".join(sorted(missing))
        self.log.error("%s: gave up after %.0f s waiting for %s", self.sender, timeout, names)
        return f"peers never came up: {names}"


class AgentRun(AgentBase[Inputs]):
    """One run of agent ``config.agent``: core, vehicle, sensor and their messages."""

    log = logging.getLogger(__name__)

    def __init__(self, config: AgentConfig, session: zenoh.Session) -> None:
        super().__init__(config, session)
        sc = config.scenario
        self.core = AgentCore(config.agent, sc.graph, sc.control.law, safety=sc.safety)
        # mavlink: waits for the vehicle's feedback (and flight) before going live
        self.vehicle: Vehicle = open_vehicle(config, session, self.inbox)
        for j in self.core.neighbours:
            self.subscribe(state_key(config.fleet, j), self._on_state)
        self.subscribe(gains_key(config.fleet), self._on_gains)
        self.go_live()

    # -- bus callbacks (zenoh threads) -------------------------------------------------
    def _on_state(self, rx: Received) -> None:
        msg = rx.msg
        if isinstance(msg, State):
            with self.cond:
                self.core.add_state(msg)
                if self.awaiting == msg.tick and self.core.complete(msg.tick):
                    self.cond.notify_all()  # the tick the loop awaits is complete: one wake

    def _on_gains(self, rx: Received) -> None:
        if not isinstance(rx.msg, Gains):
            return
        problem = gains_problem(rx.msg, self.core.graph)
        if problem is not None:
            self.inbox.note("gains-size", key=rx.key, detail=problem)
            return
        with self.cond:
            self.core.add_gains(rx.msg)
            self._wake_if_ready()

    def _wake_if_ready(self) -> None:
        """Holding ``cond``: wake the tick loop only when the tick it awaits is complete."""
        if self.awaiting is not None and self.core.complete(self.awaiting):
            self.cond.notify_all()

    # -- publishing --------------------------------------------------------------------
    def publish_state(self, tick: int) -> None:
        x, y = self.vehicle.position()
        vx, vy = self.vehicle.velocity()
        reason, key = self.hold_reason, self.state_key  # the hot path: no helper calls
        msg = self.stamper.make(
            State,
            key=key,
            tick=tick,
            agent=self.cfg.agent,
            x=x,
            y=y,
            vx=vx,
            vy=vy,
            hold=reason is not None,
            hold_reason=None if reason is None else reason[:TEXT_MAX],
            source=self.vehicle.source,
        )
        self.pub.put(key, msg)
        if (
            self.sensor is not None
            and tick > self._bearing_tick
            and self.sensor.due(tick, dt=self.dt)
        ):
            self._bearing_tick = tick
            self._publish_bearing(tick, x, y, self.sensor)

    def command(self, tick: int, inputs: Inputs) -> tuple[float, float]:
        """Compute and publish Command(tick) from ``inputs``; returns the velocity to apply."""
        vx, vy, saturated, filtered = self.core.velocity(self.vehicle.position(), inputs)
        gains_tick = None if inputs.gains is None else inputs.gains.tick
        reason = inputs.hold_reason or self.vehicle.hold_reason()
        if reason is None and not (math.isfinite(vx) and math.isfinite(vy)):
            reason = (
                "non-finite velocity from the gains of tick "
                f"{gains_tick if gains_tick is not None else '?'}"
            )
        if reason != self.hold_reason:  # the common tick changes nothing: no call
            self.set_hold(reason)
        self.publish_command(
            tick, vx, vy, saturated=saturated, gains_tick=gains_tick, filtered=filtered
        )
        return (0.0, 0.0) if self.hold_reason else (vx, vy)

    def step(self, tick: int, inputs: Inputs) -> None:
        """Command(tick) out, the vehicle moves one tick, the core forgets old ticks."""
        vx, vy = self.command(tick, inputs)
        self.vehicle.apply(vx, vy, dt=self.dt)
        with self.cond:
            self.core.prune(tick)

    # -- start and the tick hooks --------------------------------------------------------
    def peers(self) -> list[str]:
        """The coordinator and the neighbours."""
        return ["coordinator", *(agent_sender(j) for j in self.core.neighbours)]

    # lockstep (TickProcess.lockstep's loop): tick k ends when Command(k) is out; the run
    # equals the in-process Euler run
    def lockstep_begin(self) -> int:
        return self.resume_from(self.snapshot())

    def lockstep_publish(self, tick: int) -> bool:
        self.publish_state(tick)
        return tick >= self.ticks

    def lockstep_step(self, tick: int, found: Inputs) -> None:
        self.step(tick, found)
        self.maybe_status()

    def lockstep_ready(self, tick: int) -> Inputs | None:
        return self.core.lockstep_inputs(tick)

    def lockstep_republish(self, tick: int) -> None:
        self.publish_state(tick)

    def lockstep_stale(self, tick: int) -> None:
        with self.cond:
            agents, gains = self.core.missing(tick)
        if self.set_hold(lockstep_reason(tick, agents, gains, self.stale_s)):
            self.publish_command(tick, 0.0, 0.0, saturated=False, gains_tick=None)

    def realtime_start(self) -> tuple[int, int] | None:
        """(tick, epoch_ns) from the coordinator's snapshot, asked until it fixed the epoch."""
        while not self.stop.is_set():
            snap = self.snapshot()
            if snap is not None and snap.epoch_ns is not None:
                tick = self.resume_from(snap)
                now_tick = (self.clocks.wall_ns() - snap.epoch_ns) // self.dt_ns
                return max(tick, int(now_tick), 0), snap.epoch_ns
            self.maybe_status()
            self.stop.wait(_REALTIME_RETRY_S)
        return None

    def realtime_ready(self, tick: int) -> bool:
        return self.core.complete(tick)

    def realtime_publish(self, tick: int) -> None:
        self.publish_state(tick)

    def realtime_tick(self, tick: int, deadline_ns: int) -> None:
        with self.cond:
            self.await_deadline(tick, deadline_ns)
            inputs = self.core.newest_inputs(tick, stale_ticks=self.stale_ticks)
        self.step(tick, inputs)

    def realtime_end(self) -> None:
        self.publish_state(self.ticks)

    def finish(self, last_tick: int) -> None:
        """After the last tick: publish the final State until the coordinator has left (or
        linger_s)."""
        self.tick = last_tick
        self.publish_status("done")
        mono = self.clocks.monotonic
        started = mono()
        while mono() - started < self.cfg.linger_s and self.presence.is_alive("coordinator"):
            self.publish_state(last_tick)
            if self.stop.wait(self.cfg.republish_s):
                break
        self.log.info("%s: done at tick %d", self.sender, last_tick)

    # -- restart -------------------------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        sc = self.cfg.scenario
        inbox = Inbox(self.fleet, sc.hash, n_agents=sc.n, check_order=False)
        try:
            return query_snapshot(
                self.session, inbox, fleet=self.fleet, timeout=self.cfg.snapshot_timeout_s
            )
        except Exception as exc:  # a refused query (ACL) or a closed session: start without it
            self.log.warning("%s: snapshot query failed: %r", self.sender, exc)
            return None

    def resume_from(self, snap: Snapshot | None) -> int:
        """Place the vehicle and seed the tables from a snapshot; returns the tick to resume at."""
        sc = self.cfg.scenario
        own = None if snap is None else snap.latest_state(self.cfg.agent)
        if own is not None:
            x, y = own.x, own.y
        else:
            x, y = float(sc.initial[self.core.index, 0]), float(sc.initial[self.core.index, 1])
        if self.vehicle.source == "model":  # an autopilot's position is its own, never placed
            self.vehicle = make_vehicle(sc.vehicle.model, x, y, max_speed=sc.control.law.max_speed)
        else:
            x, y = self.vehicle.position()
        if snap is not None:
            with self.cond:
                for st in snap.states:
                    self.core.add_state(st)
                for g in snap.gains:
                    if gains_problem(g, self.core.graph) is None:
                        self.core.add_gains(g)
        tick = 0 if own is None else own.tick
        where = (
            "the scenario's initial position"
            if own is None
            else f"its last state (tick {own.tick})"
        )
        self.log.info(
            "%s: starting at tick %d from %s (%.6g, %.6g)", self.sender, tick, where, x, y
        )
        return tick
