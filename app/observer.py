"""The launcher's own bus client: it watches every State, the Gains, every Status and
every vehicle's FlightStatus (``shapeform.app.flights``).

From the observed States it builds the run's samples ``z`` (ticks+1, n, 2) — the latest
State of each agent and tick, carried forward over ticks an agent did not report (a
realtime agent that skipped a tick, or one that was down; before an agent's first State,
back from it: ``formation.simulate.observed_samples``) — and the metrics with
``formation.simulate.trajectory_from_samples`` and ``formation.metrics.run_metrics``,
exactly as ``simulate`` does for the in-process run.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import zenoh
from shapeform.app.flights import FlightLog
from shapeform.app.reference import guided_metrics, guided_series
from shapeform.formation import FormationLaw
from shapeform.formation.metrics import run_metrics, shape_error
from shapeform.formation.simulate import observed_samples, trajectory_from_samples
from shapeform.localizer.metrics import target_metrics
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import (
    all_agents_wildcard,
    all_flights_wildcard,
    coordinator_status_key,
    estimate_key,
    gains_key,
)
from shapeform.protocols.messages import Command, Estimate, FlightStatus, Gains, State, Status
from shapeform.runtime.bus import Received, Receiver
from shapeform.scenario import Scenario

__all__ = ["Observer"]


class Observer:
    """Subscribes (use as a ``with`` block) and accumulates; thread-safe."""

    def __init__(self, session: zenoh.Session, scenario: Scenario, *, fleet: str) -> None:
        self.scenario = scenario
        self.n = scenario.n
        self.ticks = scenario.ticks
        self._lock = threading.Lock()
        self._pos: dict[tuple[int, int], tuple[float, float]] = {}
        self.last_gains: Gains | None = None
        self._guide: dict[int, tuple[list[float], int]] = {}  # mission: tick -> (v0, leg)
        self._filtered: set[tuple[int, int]] = set()  # (tick, agent) the safety filter changed
        self.last_estimate: Estimate | None = None
        self.statuses: dict[str, Status] = {}
        self.holds: list[tuple[str, int, str]] = []  # (sender, tick, reason) of each HOLD entered
        self.transitions: list[tuple[str, str, int]] = []  # (sender, new state, tick)
        self._newest: dict[int, State] = {}
        self.flights = FlightLog(scenario.n)
        self.tick0_ns: int | None = None  # earliest State of tick 0: the run's time origin
        self.session = session
        self.inbox = Inbox(fleet, scenario.hash, n_agents=scenario.n, check_order=False)
        self._subs = [
            session.declare_subscriber(
                all_agents_wildcard(fleet, "state"), Receiver(self.inbox, self._on_message)
            ),
            session.declare_subscriber(gains_key(fleet), Receiver(self.inbox, self._on_message)),
            session.declare_subscriber(
                all_agents_wildcard(fleet, "status"),
                Receiver(self.inbox, self._on_message),
            ),
            session.declare_subscriber(
                coordinator_status_key(fleet), Receiver(self.inbox, self._on_message)
            ),
            session.declare_subscriber(estimate_key(fleet), Receiver(self.inbox, self._on_message)),
            session.declare_subscriber(
                all_flights_wildcard(fleet), Receiver(self.inbox, self._on_message)
            ),
            *(
                [
                    session.declare_subscriber(
                        all_agents_wildcard(fleet, "cmd"), Receiver(self.inbox, self._on_message)
                    )
                ]
                if scenario.min_separation is not None
                else []
            ),
        ]

    def _on_message(self, rx: Received) -> None:
        msg = rx.msg
        with self._lock:
            if isinstance(msg, State):
                if 0 <= msg.tick <= self.ticks:
                    self._pos[(msg.tick, msg.agent)] = (msg.x, msg.y)
                if msg.tick == 0 and (self.tick0_ns is None or msg.t_ns < self.tick0_ns):
                    self.tick0_ns = msg.t_ns
                newest = self._newest.get(msg.agent)
                if newest is None or msg.tick >= newest.tick:
                    self._newest[msg.agent] = msg
            elif isinstance(msg, Gains):
                if self.last_gains is None or msg.tick >= self.last_gains.tick:
                    self.last_gains = msg
                if msg.v0 is not None and msg.leg is not None and not msg.hold:
                    self._guide[msg.tick] = (msg.v0, msg.leg)
            elif isinstance(msg, Command):
                if msg.safety:
                    self._filtered.add((msg.tick, msg.agent))
            elif isinstance(msg, FlightStatus):
                self.flights.add(msg)
            elif isinstance(msg, Estimate):
                if self.last_estimate is None or msg.tick >= self.last_estimate.tick:
                    self.last_estimate = msg
            elif isinstance(msg, Status):
                before = self.statuses.get(msg.sender)
                if msg.state == "hold" and (
                    before is None or before.reason != msg.reason or before.state != "hold"
                ):
                    self.holds.append((msg.sender, msg.tick, msg.reason or ""))
                if before is None or before.state != msg.state:
                    self.transitions.append((msg.sender, msg.state, msg.tick))
                self.statuses[msg.sender] = msg

    def newest_state(self, agent: int) -> State | None:
        """Agent ``agent``'s State with the highest tick seen."""
        with self._lock:
            return self._newest.get(agent)

    def status(self, sender: str) -> Status | None:
        """The last Status of ``sender``."""
        with self._lock:
            return self.statuses.get(sender)

    def common_tick(self) -> int | None:
        """The tick every agent has reached (the lowest of their newest States); None until all
        were heard."""
        with self._lock:
            if len(self._newest) < self.n:
                return None
            return min(st.tick for st in self._newest.values())

    def progress(self) -> dict[str, Any]:
        """tick, scale and shape error of the newest positions (for the progress line)."""
        with self._lock:
            g = self.last_gains
            holding = sorted(s for s, st in self.statuses.items() if st.state == "hold")
            newest = dict(self._newest)
        k = (
            min((st.tick for st in newest.values()), default=None)
            if len(newest) == self.n
            else None
        )
        z = (
            None
            if k is None
            else np.array([[newest[a].x, newest[a].y] for a in range(1, self.n + 1)])
        )
        err = (
            None
            if z is None
            else shape_error(z, self.scenario.graph.edges, self.scenario.shape_sq)[0]
        )
        return {
            "tick": k,
            "ticks": self.ticks,
            "scale": None if g is None else g.scale,
            "shape_error": err,
            "holding": holding,
        }

    def vehicles(self) -> list[dict[str, Any]]:
        """``app.flights.FlightLog.vehicles`` of what the bridge said, times from tick 0."""
        with self._lock:
            return self.flights.vehicles(t0_ns=self.tick0_ns)

    def estimate_tick(self) -> int | None:
        """The tick of the newest Estimate seen (None before the first)."""
        with self._lock:
            return None if self.last_estimate is None else self.last_estimate.tick

    def samples(self) -> tuple[np.ndarray, np.ndarray, int]:
        """``(t, z, filled)``: times (K+1,), positions (K+1, n, 2), count of filled-in
        samples (``formation.simulate.observed_samples``)."""
        with self._lock:
            z, filled = observed_samples(self._pos, ticks=self.ticks, initial=self.scenario.initial)
        return np.arange(self.ticks + 1) * self.scenario.control.dt, z, int(filled.sum())

    def metrics(self, law: FormationLaw, *, integrator: str) -> dict[str, Any]:
        """The ``simulate`` metrics of the observed run, plus what the bus showed."""
        t, z, filled = self.samples()
        traj = trajectory_from_samples(law, t, z, integrator=integrator)
        out = run_metrics(traj, law, shape_points=self.scenario.shape_points)
        with self._lock:
            if self.scenario.target is not None:
                out.update(target_metrics(self.last_estimate, self.scenario.target.position))
            rejected: dict[str, int] = {}
            for st in self.statuses.values():
                for reason, count in st.rejected.items():
                    rejected[reason] = rejected.get(reason, 0) + count
            out["observed"] = {
                "states": len(self._pos),
                "carried_forward": filled,
                "holds": len(self.holds),
                "rejected": rejected,
                "launcher_rejected": self.inbox.counts(),
            }
            guide, filtered = dict(self._guide), set(self._filtered)
        if self.scenario.mission is not None or self.scenario.min_separation is not None:
            v0, leg = guided_series(guide, self.ticks)
            active = np.zeros((self.ticks, self.n), dtype=bool)
            for k, a in filtered:
                if 0 <= k < self.ticks:
                    active[k, a - 1] = True
            out.update(guided_metrics(self.scenario, t, z, v0, leg, active))
        return out

    def trajectory(self) -> dict[str, Any]:
        """``{"t": [...], "z": [[[x, y], ...], ...]}`` of the samples (JSON floats are exact)."""
        t, z, _ = self.samples()
        return {"t": t.tolist(), "z": z.tolist()}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
