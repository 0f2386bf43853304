"""The coordinator's run on the bus: every State in, Gains out, the snapshot (DESIGN.md §2).

:class:`CoordinatorRun` is the coordinator's :class:`~runtime.ticking.TickProcess`: the
skeleton runs the clock, the waits, HOLD and Status; this class feeds
:class:`coordinator.core.CoordinatorCore` from the bus, publishes Gains(k), answers the
snapshot queryable (:mod:`runtime.snapshot`) and, at the end, logs the run's final
metrics (``formation.metrics.final_metrics``) so that its log alone says whether it worked.
"""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
import zenoh
from shapeform.coordinator.core import CoordinatorCore
from shapeform.formation import FormationLaw
from shapeform.formation.metrics import run_metrics
from shapeform.formation.simulate import trajectory_from_samples
from shapeform.protocols.codec import encode
from shapeform.protocols.keys import (
    agent_sender,
    all_agents_wildcard,
    coordinator_status_key,
    gains_key,
)
from shapeform.protocols.messages import Gains, State
from shapeform.protocols.vocabulary import TEXT_MAX
from shapeform.runtime.bus import Received
from shapeform.runtime.process import StatusExtra
from shapeform.runtime.snapshot import SnapshotStore
from shapeform.runtime.ticking import TickProcess

if TYPE_CHECKING:
    from shapeform.coordinator.process import CoordinatorConfig

__all__ = ["CoordinatorRun", "stale_reason", "final_metrics", "metrics_line"]

#: What lockstep tick ``k`` waits for: the complete tick found and its positions (n, 2).
Found = tuple[int, "np.ndarray | None"]


def stale_reason(agents: list[int], newest: dict[int, int | None], tick: int) -> str:
    """ "stale state from agent-2 (5 ticks old), agent-4 (none yet)"."""
    parts = []
    for a in agents:
        t = newest.get(a)
        parts.append(f"agent-{a} (none yet)" if t is None else f"agent-{a} ({tick - t} ticks old)")
    return "stale state from " + ", ".join(parts)


def final_metrics(
    law: FormationLaw, z: np.ndarray, *, t: float, shape_points: np.ndarray | None
) -> dict[str, Any]:
    """``formation.metrics.run_metrics`` of the final geometry ``z`` (n, 2) at time ``t`` s
    alone: its end-of-run figures (final scale, shape error, converged, similarity) are
    those ``up`` and ``analyze`` report; those over the whole run (J, routes) are not kept."""
    traj = trajectory_from_samples(law, np.array([t]), z[None], integrator="distributed")
    return run_metrics(traj, law, shape_points=shape_points)


def metrics_line(metrics: dict[str, Any]) -> str:
    """ "final scale 0.5, shape error 1.2e-07, converged true" (+ similarity when known)."""
    text = (
        f"final scale {metrics['final_scale']:.6g}, shape error {metrics['shape_error']:.3e}, "
        f"converged {str(metrics['converged']).lower()}"
    )
    if metrics.get("similarity_error") is not None:
        text += f", similarity error {metrics['similarity_error']:.3e}"
        text += ", mirrored" if metrics.get("mirrored") else ""
    if metrics.get("settled_in_flip"):
        text += ", settled in a flip of the graph"
    return text


class CoordinatorRun(TickProcess[Found]):
    """One run of the coordinator: core, law, Gains, snapshot queryable, start-up advice."""

    log = logging.getLogger(__name__)

    def __init__(
        self, config: CoordinatorConfig, law: FormationLaw, session: zenoh.Session
    ) -> None:
        super().__init__(
            config, session, sender="coordinator", status_key=coordinator_status_key(config.fleet)
        )
        self.cfg = config
        self.core = CoordinatorCore(
            law, mission=config.scenario.mission, dt=config.scenario.control.dt
        )
        self.gains_key = gains_key(config.fleet)
        self.last_gains: Gains | None = None
        self._advice: threading.Thread | None = None
        self.snapshot = SnapshotStore(config.fleet, self._status_entry)
        self.keep(self.snapshot.declare(session))
        self.subscribe(all_agents_wildcard(config.fleet, "state"), self._on_state)
        self.go_live()

    def _on_state(self, rx: Received) -> None:
        if not isinstance(rx.msg, State):
            return
        self.snapshot.add_state(rx.msg.agent, rx.msg.tick, rx.key, rx.payload)
        with self.cond:
            if self.core.add_state(rx.msg, dt_ns=self.dt_ns):  # one wake per complete tick
                self.cond.notify_all()

    # -- publishing --------------------------------------------------------------------
    def status_extra(self) -> StatusExtra:
        extra: StatusExtra = {"tick": self.tick, "mode": self.mode, "accepted": self.inbox.accepted}
        if self.epoch_ns is not None:
            extra["epoch_ns"] = self.epoch_ns
        return extra

    def _status_entry(self) -> tuple[str, bytes]:
        """The Status a snapshot answer carries, numbered on the snapshot key (see there)."""
        state = "hold" if self.hold_reason else "running"
        msg = self.status_message(state, self.hold_reason, numbered_on=self.snapshot.key)
        return self.status_key, encode(msg)

    def publish_gains(
        self, tick: int, z: np.ndarray | None, *, missing: list[int], hold: str | None
    ) -> None:
        """Compute and publish Gains(tick) at positions ``z``; a degenerate geometry holds."""
        fields = self.core.gains_fields(z, tick=tick)
        if not (np.isfinite(fields["weights"]).all() and np.isfinite(fields["scale"])):
            hold = hold or "degenerate geometry: the weights are not finite"
            fields.update(weights=[0.0] * len(fields["weights"]), scale=0.0, mismatch=None)
        msg = self.stamper.make(
            Gains,
            key=self.gains_key,
            tick=tick,
            hold=hold is not None,
            missing=missing,
            reason=None if hold is None else hold[:TEXT_MAX],
            **fields,
        )
        self._send_gains(msg)
        if z is not None and self._advice is None:
            self._start_advice(tick, z)

    def _start_advice(self, tick: int, z: np.ndarray) -> None:
        """At the first tick with every position: warn when the law would saturate max_speed
        in most of the first second (formation.advice). On its own thread, after Gains(tick)
        went out: the in-process run it takes must not delay a realtime tick."""
        horizon = min(1.0, self.cfg.scenario.control.duration)

        def advise() -> None:
            text = self.core.saturation_warning(z.copy(), dt=self.dt, horizon=horizon)
            if text is not None:
                self.log.warning("coordinator: %s (from the positions of tick %d)", text, tick)

        self._advice = threading.Thread(target=advise, name="coordinator-advice", daemon=True)
        self._advice.start()

    def _send_gains(self, msg: Gains) -> None:
        self.pub.put(self.gains_key, msg)
        self.snapshot.add_gains(self.gains_key, msg)
        self.last_gains = msg

    # -- lockstep ------------------------------------------------------------------------
    def lockstep(self) -> int | None:
        """Gains(k) as soon as every State(k) is in; the last Gains again meanwhile."""
        next_tick = 0
        while True:
            found = self.await_lockstep(next_tick)
            if found is None:
                return None
            tick, z = found
            self.tick = tick
            if tick >= self.ticks:
                return tick
            if tick != next_tick:
                self.log.info("coordinator: the agents are at tick %d; continuing from there", tick)
            self.publish_gains(tick, z, missing=[], hold=None)
            if self.hold_reason is not None:  # the common tick changes nothing: no call
                self.set_hold(None)
            next_tick = tick + 1
            with self.cond:
                self.core.prune(tick)

    def lockstep_ready(self, tick: int) -> Found | None:
        """The lowest complete tick >= ``tick`` and its positions (none past the last tick)."""
        found = self.core.complete_tick(tick)
        if found is None:
            return None
        return found, self.core.positions(found) if found < self.ticks else None

    def lockstep_republish(self, tick: int) -> None:
        """The last Gains again with a new header (seq, time): a lost one cannot deadlock."""
        g = self.last_gains
        if g is not None:
            header = self.stamper.next(g.tick, key=self.gains_key)
            self._send_gains(msgspec.structs.replace(g, **header))

    def lockstep_stale(self, tick: int) -> None:
        with self.cond:
            expect = max(tick, self.core.newest_tick() or 0)
            missing = self.core.missing(expect)
        names = ", ".join(f"agent-{a}" for a in missing) or "nobody (states of older ticks)"
        self.set_hold(f"no state of tick {expect} from {names} for {self.stale_s:.1f} s")

    # -- realtime ------------------------------------------------------------------------
    def agents(self) -> list[str]:
        return [agent_sender(a) for a in range(1, self.cfg.scenario.n + 1)]

    def realtime_start(self) -> tuple[int, int] | None:
        """(first tick, epoch_ns): the agents' epoch on a restart, else a new one once all
        are up."""
        mono, wall = self.clocks.monotonic, self.clocks.wall_ns
        grace_s = max(5 * self.dt, 0.3)
        started, all_up_at = mono(), None
        while not self.stop.is_set():
            with self.cond:
                hint = self.core.epoch_hint_ns if self.core.seen_any else None
            if hint is not None:
                tick = max(0, (wall() - hint) // self.dt_ns + 1)
                self.log.info(
                    "coordinator: agents already running; adopting their epoch, first tick %d", tick
                )
                return int(tick), hint
            if all_up_at is None and not (set(self.agents()) - self.presence.alive()):
                all_up_at = mono()
            if all_up_at is not None and mono() - all_up_at >= grace_s:
                return 0, wall() + int(self.cfg.start_lead_s * 1e9)
            if mono() - started > self.cfg.startup_timeout_s:
                missing = sorted(set(self.agents()) - self.presence.alive())
                self.log.error("coordinator: gave up waiting for %s", ", ".join(missing))
                return None
            self.stop.wait(0.02)
        return None

    def realtime_ready(self, tick: int) -> bool:
        return not self.core.missing(tick)

    def realtime_tick(self, tick: int, deadline_ns: int) -> None:
        """Wait for the States of ``tick`` until the deadline, then Gains(tick) from the newest."""
        core = self.core
        with self.cond:
            self.await_deadline(tick, deadline_ns)
            z = core.newest_positions()
            stale = core.stale(tick, stale_ticks=self.stale_ticks)
            missing = core.missing(tick)
            newest = {a: core.newest_tick_of(a) for a in stale}
            core.prune(tick)
        hold = stale_reason(stale, newest, tick) if stale else None
        self.set_hold(hold)
        self.publish_gains(tick, z, missing=missing, hold=hold)

    def realtime_end(self) -> None:
        """Wait (up to ``end_wait_s``) for every agent's final State(ticks)."""
        mono = self.clocks.monotonic
        started = mono()
        with self.cond:
            while (
                not self.stop.is_set()
                and self.core.missing(self.ticks)
                and mono() - started < self.cfg.end_wait_s
            ):
                self.cond.wait(0.05)
            late = self.core.missing(self.ticks)
        if late:
            names = ", ".join(f"agent-{a}" for a in late)
            self.log.warning("coordinator: no final state from %s", names)

    # -- the end -------------------------------------------------------------------------
    def finish(self, last_tick: int) -> None:
        """``done``, and the final metrics from the final States (the newest where missing)."""
        self.tick = last_tick
        self.publish_status("done")
        with self.cond:
            complete = not self.core.missing(last_tick)
            z = self.core.positions(last_tick) if complete else self.core.newest_positions()
        if z is None:
            self.log.info("coordinator: done at tick %d (no final positions)", last_tick)
            return
        sc = self.cfg.scenario
        t_end = last_tick * self.dt
        metrics = final_metrics(self.core.law, z, t=t_end, shape_points=sc.shape_points)
        self.log.info("coordinator: done at tick %d: %s", last_tick, metrics_line(metrics))

    def release(self) -> None:
        if self._advice is not None:
            self._advice.join(timeout=5.0)
