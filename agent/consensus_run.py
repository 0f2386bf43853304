"""One agent's run without a coordinator (``[control] coordination = "consensus"``, issue 17).

:class:`ConsensusAgentRun` is the agent's :class:`~runtime.ticking.TickProcess` in consensus
mode: it hears only its ``G_tri`` neighbours (their State and Consensus rounds), runs
:class:`agent.consensus_core.ConsensusCore` (the tick of ``formation.consensus``) and
publishes State / Consensus / Command / Bearing; no process holds every position.

* lockstep: State(k), wait for every neighbour's State(k); Consensus(k, 0); for each round
  wait for every neighbour's Consensus(k, r-1), mix, Consensus(k, r); Command(k); move. The
  run equals ``formation.consensus.simulate_consensus`` bit for bit (same code, same floats;
  JSON carries each float exactly). While waiting the agent re-publishes every message of
  the tick (a lost one, or a restarted neighbour, cannot deadlock); after ``stale_s`` it
  HOLDs naming what it waits for: an agent lost holds its neighbours, whose waits hold
  theirs, so the whole team stops within a few ``stale_s`` and resumes when it returns.
* realtime: the tick's budget (``deadline_fraction``) is cut into ``R + 1`` slices: States,
  then one slice per round; a neighbour whose round has not come by a slice's end is mixed
  with its newest message if that one was not mixed yet, else that edge does not push this
  round (counted as ``late_rounds``; the edge-flow form, ``formation.consensus_flows``,
  keeps the sums' invariant through late, lost or repeated messages). A neighbour whose newest State
  is ``stale_ticks`` old puts the agent in HOLD (zero velocity); the consensus goes on. The
  epoch (wall-clock ns of tick 0) is agreed without a centre: once every agent's liveliness
  token is up, each proposes ``now + START_LEAD_S`` and keeps the earliest it hears from its
  neighbours (their Status ``extra.epoch_ns``) until shortly before it (an agent that came
  up late has heard the others' proposals meanwhile and takes theirs; one in the past
  only means the first ticks are skipped).
* restart: each agent answers a snapshot queryable (``agent/<i>/snapshot``) with what it
  holds: its own last three ticks of States and Consensus rounds, its neighbours' last
  ones, and a Status with the epoch. A restarted agent asks them all and resumes at the
  tick ``k`` of its newest State they hold, at that position; the estimate is not
  re-initialised but rebuilt: each edge's two halves (what it moved to neighbour ``j``,
  as ``j`` holds its message; what ``j`` moved to it, from ``j``'s own) of the last round
  of tick ``k-1``, so the team's sum of estimates equals the sum of local terms again at
  once and the lockstep run stays bit for bit the in-process one. Nothing held: a fresh
  start from the scenario's initial position with zero flows.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import msgspec
import zenoh
from shapeform.agent.consensus_core import ConsensusCore, TickWork
from shapeform.agent.consensus_realtime import ConsensusRealtime, Ready, Stage
from shapeform.agent.mavlink_vehicle import open_vehicle
from shapeform.agent.run import lockstep_reason
from shapeform.agent.vehicle import make_vehicle
from shapeform.protocols.codec import Inbox, encode
from shapeform.protocols.keys import (
    agent_sender,
    agent_snapshot_key,
    agent_status_key,
    consensus_key,
    snapshot_agent,
    state_key,
)
from shapeform.protocols.messages import Consensus, Message, State, Status
from shapeform.protocols.vocabulary import clip_text
from shapeform.runtime.bus import Received
from shapeform.runtime.process import StatusExtra
from shapeform.runtime.snapshot import query_messages, reply_all
from shapeform.scenario.law import consensus_law

if TYPE_CHECKING:
    from shapeform.agent.process import AgentConfig

__all__ = ["ConsensusAgentRun"]


class ConsensusAgentRun(ConsensusRealtime):
    """Agent ``config.agent`` in consensus mode (see the module)."""

    log = logging.getLogger(__name__)

    def __init__(self, config: AgentConfig, session: zenoh.Session) -> None:
        super().__init__(config, session)
        sc = config.scenario
        self.ccore = ConsensusCore(config.agent, sc.graph, consensus_law(sc))
        self.consensus_key = consensus_key(config.fleet, config.agent)
        self.stage: Stage = (0, -1)
        #: What this agent sent of the current and last tick: (key, message), re-published
        #: while a lockstep wait lasts, and part of its snapshot answer.
        self.sent: dict[int, list[tuple[str, Message]]] = {}
        self.late_rounds = 0
        self._epoch_heard: int | None = None
        self.vehicle = open_vehicle(config, session, self.inbox)
        for j in self.ccore.neighbours:
            self.subscribe(state_key(config.fleet, j), self._on_state)
            self.subscribe(consensus_key(config.fleet, j), self._on_round)
            self.subscribe(agent_status_key(config.fleet, j), self._on_status)
        self.keep(
            session.declare_queryable(agent_snapshot_key(config.fleet, config.agent), self._answer)
        )
        self.go_live()

    # -- bus callbacks (zenoh threads) ---------------------------------------------------
    def _on_state(self, rx: Received) -> None:
        if isinstance(rx.msg, State):
            with self.cond:
                self.ccore.add_state(rx.msg)
                self._wake_if_ready()

    def _on_round(self, rx: Received) -> None:
        if isinstance(rx.msg, Consensus):
            with self.cond:
                self.ccore.add_round(rx.msg)
                self._wake_if_ready()

    def _on_status(self, rx: Received) -> None:
        msg = rx.msg
        if isinstance(msg, Status):
            epoch = msg.extra.get("epoch_ns")
            if isinstance(epoch, int) and epoch > 0:
                with self.cond:  # the earliest proposal wins (see consensus_realtime)
                    if self._epoch_heard is None or epoch < self._epoch_heard:
                        self._epoch_heard = epoch

    def _wake_if_ready(self) -> None:
        if self.awaiting is not None and self.lockstep_ready(self.awaiting) is not None:
            self.cond.notify_all()

    def _answer(self, query: zenoh.Query) -> None:
        """The snapshot queryable: own and neighbours' messages, then a Status (epoch)."""
        fleet = self.fleet
        with self.cond:
            msgs: list[tuple[str, Message]] = [kv for t in sorted(self.sent) for kv in self.sent[t]]
            for m in self.ccore.held():
                key_of = state_key if isinstance(m, State) else consensus_key
                msgs.append((key_of(fleet, m.agent), m))
        key = agent_snapshot_key(fleet, self.cfg.agent)
        status = self.status_message(
            "hold" if self.hold_reason else "running", self.hold_reason, numbered_on=key
        )
        entries = [(k, encode(m)) for k, m in msgs]
        entries.append((self.status_key, encode(status)))
        reply_all(query, key, entries)

    # -- publishing ----------------------------------------------------------------------
    def _sent(self, tick: int, key: str, msg: Message) -> None:
        with self.cond:
            self.sent.setdefault(tick, []).append((key, msg))
            for old in [t for t in self.sent if t < tick - 2]:
                del self.sent[old]

    def publish_state(self, tick: int) -> None:
        x, y = self.vehicle.position()
        vx, vy = self.vehicle.velocity()
        reason, key = self.hold_reason, self.state_key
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
            hold_reason=clip_text(reason),
            source=self.vehicle.source,
        )
        self.pub.put(key, msg)
        with self.cond:  # the newest State of a tick replaces an older one
            kept = self.sent.setdefault(tick, [])
            kept[:] = [(k, m) for k, m in kept if not isinstance(m, State)]
        self._sent(tick, key, msg)
        sensor = self.sensor
        if sensor is not None and tick > self._bearing_tick and sensor.due(tick, dt=self.dt):
            self._bearing_tick = tick
            self._publish_bearing(tick, x, y, sensor)

    def publish_round(self, work: TickWork, rnd: int) -> None:
        with self.cond:
            flows = self.ccore.flows_out()
        msg = self.stamper.make(
            Consensus,
            key=self.consensus_key,
            tick=work.tick,
            agent=self.cfg.agent,
            round=rnd,
            x=[float(v) for v in work.x[rnd]],
            flows=flows,
        )
        self.pub.put(self.consensus_key, msg)
        self._sent(work.tick, self.consensus_key, msg)

    def status_extra(self) -> StatusExtra:
        extra = super().status_extra()
        extra["coordination"] = "consensus"
        extra["late_rounds"] = self.late_rounds
        if self.epoch_ns is not None:
            extra["epoch_ns"] = self.epoch_ns
        return extra

    def command_from(self, tick: int, work: TickWork | None, hold: str | None) -> None:
        """Command(tick) from the tick's estimate (zero in HOLD), then the vehicle moves."""
        vx = vy = 0.0
        saturated = False
        if work is not None:
            vx, vy, saturated = self.ccore.velocity(work)
        reason = hold or self.vehicle.hold_reason()
        if reason is None and not (math.isfinite(vx) and math.isfinite(vy)):
            reason = f"non-finite velocity from the consensus estimate of tick {tick}"
        if reason != self.hold_reason:
            self.set_hold(reason)
        self.publish_command(tick, vx, vy, saturated=saturated, gains_tick=None)
        v = (0.0, 0.0) if self.hold_reason else (vx, vy)
        self.vehicle.apply(v[0], v[1], dt=self.dt)
        with self.cond:
            self.ccore.prune(tick)

    # -- start ---------------------------------------------------------------------------
    def peers(self) -> list[str]:
        """The neighbours (there is no coordinator)."""
        return [agent_sender(j) for j in self.ccore.neighbours]

    # -- lockstep ------------------------------------------------------------------------
    def lockstep(self) -> int | None:
        tick = self.resume(self.snapshot_messages())
        while not self.stop.is_set():
            self.tick = tick
            self.publish_state(tick)
            if tick >= self.ticks:
                return tick
            states = self._await(tick, -1)
            if not isinstance(states, dict):  # None: a stop
                return None
            with self.cond:
                work = self.ccore.begin(tick, self.vehicle.position(), states)
            self.publish_round(work, 0)
            for rnd in range(1, self.ccore.law.rounds_at(tick) + 1):
                msgs = self._await(tick, rnd - 1)
                if not isinstance(msgs, list):  # None: a stop
                    return None
                with self.cond:
                    self.ccore.mix(work, msgs)
                self.publish_round(work, rnd)
            self.command_from(tick, work, None)
            self.maybe_status()
            tick += 1
        return None

    def _await(self, tick: int, rnd: int) -> Ready | None:
        with self.cond:
            self.stage = (tick, rnd)
        return self.await_lockstep(tick)

    def lockstep_ready(self, tick: int) -> Ready | None:
        t, rnd = self.stage
        if t != tick:
            return None
        return self.ccore.states_at(tick) if rnd < 0 else self.ccore.round_at(tick, rnd)

    def lockstep_republish(self, tick: int) -> None:
        """Every message of this tick again, with new headers (a restarted neighbour, or a
        lost message, gets them)."""
        with self.cond:
            again = list(self.sent.get(tick, []))
        for key, msg in again:
            header = self.stamper.next(tick, key=key)
            self.pub.put(key, msgspec.structs.replace(msg, **header))

    def lockstep_stale(self, tick: int) -> None:
        t, rnd = self.stage
        with self.cond:
            if rnd < 0:
                reason = lockstep_reason(tick, self.ccore.missing_states(tick), None, self.stale_s)
            else:
                names = ", ".join(f"agent-{j}" for j in self.ccore.missing_round(tick, rnd))
                reason = (
                    f"stale consensus from {names} (no round {rnd} of tick {tick} after "
                    f"{self.stale_s:.1f} s)"
                )
        if self.set_hold(reason):
            self.publish_command(tick, 0.0, 0.0, saturated=False, gains_tick=None)

    # -- the end -------------------------------------------------------------------------
    def finish(self, last_tick: int) -> None:
        """``done``; the final State again until every neighbour's final State was seen
        (they need nothing more), at most ``linger_s``."""
        self.tick = last_tick
        self.publish_status("done")
        mono = self.clocks.monotonic
        started = mono()
        while mono() - started < self.cfg.linger_s:
            with self.cond:
                waiting = self.ccore.missing_states(last_tick)
            if not waiting:
                break
            self.publish_state(last_tick)
            if self.stop.wait(self.cfg.republish_s):
                break
        self.log.info("%s: done at tick %d", self.sender, last_tick)

    # -- restart -------------------------------------------------------------------------
    def snapshot_messages(self) -> list[tuple[str, Message]] | None:
        sc = self.cfg.scenario
        inbox = Inbox(self.fleet, sc.hash, n_agents=sc.n, check_order=False)
        try:
            return query_messages(
                self.session,
                inbox,
                agent_snapshot_key(self.fleet),
                timeout=self.cfg.snapshot_timeout_s,
            )
        except Exception as exc:  # a refused query (ACL) or a closed session: start without it
            self.log.warning("%s: snapshot query failed: %r", self.sender, exc)
            return None

    def resume(self, answers: list[tuple[str, Message]] | None) -> int:
        """Place the vehicle, the flows and the tables from the neighbours' answers; returns
        the tick to resume at: that of this agent's newest State they hold (see the module)."""
        me, sc = self.cfg.agent, self.cfg.scenario
        msgs = [m for _, m in answers or []]
        mine = [m for m in msgs if isinstance(m, State) and m.agent == me]
        own = max(mine, key=lambda s: (s.tick, s.t_ns)) if mine else None
        tick = 0 if own is None else own.tick
        with self.cond:
            for m in msgs:
                if isinstance(m, State) and m.agent != me:
                    self.ccore.add_state(m)
                elif isinstance(m, Consensus) and m.agent != me:
                    self.ccore.add_round(m)
            held: dict[int, list[Consensus]] = {}
            for key, m in answers or []:
                j = snapshot_agent(key)
                if j is not None and isinstance(m, Consensus):
                    held.setdefault(j, []).append(m)
            restored = self.ccore.restore_edges(held, tick) if own is not None else 0
        if own is not None:
            x, y = own.x, own.y
        else:
            x, y = float(sc.initial[me - 1, 0]), float(sc.initial[me - 1, 1])
        if self.vehicle.source == "model":
            self.vehicle = make_vehicle(sc.vehicle.model, x, y, max_speed=sc.control.law.max_speed)
        where = "the scenario's initial position" if own is None else "its last state"
        self.log.info(
            "%s: starting at tick %d from %s (%.6g, %.6g), flows of %d of %d edges restored",
            self.sender,
            tick,
            where,
            x,
            y,
            restored,
            len(self.ccore.neighbours),
        )
        return tick
