"""`FleetView`: the core of the live view (no I/O). It keeps the newest accepted State,
Command and FlightStatus per agent, the newest Gains and Estimate, and turns them into the
view's channels (`viewer.outputs`) on request.

What it draws (DESIGN.md §1): the agents and the graph G, the triangular complement G',
the desired shape *at the current scale* placed over the team (the desired points
``p`` with ``|p_h - p_t|^2 = Sbar_k`` scaled by ``sqrt(2 Theta)``, so that
``r = Theta Sbar``, then rotated, possibly mirrored, and translated onto the agents by
least squares: the eye sees the mismatch the law works on), each agent's commanded
velocity, the target estimate with its 2-sigma ellipse; and as numbers the scale Theta,
the shape error ``|r - s Sbar| / |r|`` (best-fit ``s``), ``1/DOS = L`` of the Gains and
``det I``.

Only what changed since the last frame is sent again (``frame`` returns nothing for a
channel whose inputs did not change). Not thread-safe: one thread owns it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
from shapeform.formation.metrics import shape_error
from shapeform.protocols.messages import Command, Estimate, FlightStatus, Gains, Message, State
from shapeform.recording import foxglove
from shapeform.viewer import outputs as out

__all__ = ["FleetView", "ViewFrame", "ScenarioView", "scenario_view", "desired_overlay", "SIGMAS"]

#: A loaded ``scenario.Scenario`` (graph, shape_sq, shape_points, target, control.dt, n).
ScenarioLike = Any

#: The covariance ellipse drawn: 2 sigma (about 86% of a 2-D Gaussian).
SIGMAS = 2.0

_HOLD_COLOR = foxglove.rgba(1.0, 0.15, 0.15)
_COMPLEMENT_COLOR = foxglove.rgba(0.6, 0.6, 0.6, 0.6)
_DESIRED_COLOR = foxglove.rgba(0.2, 0.9, 0.3, 0.8)
_VELOCITY_COLOR = foxglove.rgba(1.0, 0.9, 0.2)
_ESTIMATE_COLOR = foxglove.rgba(0.9, 0.3, 0.9)
_TRUTH_COLOR = foxglove.rgba(1.0, 1.0, 1.0)


@dataclass(frozen=True)
class ScenarioView:
    """What the view needs of a scenario (built from ``scenario.Scenario`` by the process)."""

    n: int
    dt: float  # s per tick
    edges: tuple[tuple[int, int], ...]  # G, 1-based agent ids
    complement: tuple[tuple[int, int], ...]  # G', 1-based agent ids
    edge_index: np.ndarray  # (m, 2) 0-based G edges (formation's convention)
    shape_sq: np.ndarray  # (m,) Sbar
    desired_points: np.ndarray | None  # (n, 2) with |p_h - p_t|^2 = Sbar_k; None: unknown
    target: tuple[float, float] | None = None  # the true target, m (north, east)


@dataclass(frozen=True)
class ViewFrame:
    """One frame: ``(topic, payload bytes)`` per channel that changed."""

    time_ns: int
    messages: list[tuple[str, bytes]] = field(default_factory=list)


def desired_overlay(z: np.ndarray, points: np.ndarray, scale: float) -> np.ndarray:
    """(n, 2) the desired shape ``points`` at scale ``scale`` (``r = scale Sbar``: points
    times ``sqrt(2 scale)``) rotated (or mirrored) and translated onto ``z`` (n, 2) by least
    squares; the scale is not fitted, so a size mismatch shows."""
    q = points * math.sqrt(2.0 * max(scale, 0.0))
    zc, qc = z - z.mean(axis=0), q - q.mean(axis=0)
    best, best_err = qc, math.inf
    for mirror in (False, True):
        p = qc * np.array([1.0, -1.0]) if mirror else qc
        u, _, vt = np.linalg.svd(p.T @ zc)
        d = np.sign(np.linalg.det(u @ vt)) or 1.0
        rot = u @ np.diag([1.0, d]) @ vt
        fitted = p @ rot
        err = float(np.sum((fitted - zc) ** 2))
        if err < best_err - 1e-12:
            best, best_err = fitted, err
    return best + z.mean(axis=0)


def _text(value: str | None) -> str:
    return value or ""


class FleetView:
    """The view's state and its channels (see the module)."""

    def __init__(self, scenario: ScenarioView) -> None:
        self.sc = scenario
        self.states: dict[int, State] = {}
        self.commands: dict[int, Command] = {}
        self.flights: dict[int, FlightStatus] = {}
        self.gains: Gains | None = None
        self.estimate: Estimate | None = None
        self._dirty: set[str] = set()
        self._encoder = msgspec.json.Encoder()

    # -- input -------------------------------------------------------------------------
    def update(self, msg: Message) -> None:
        """Takes one accepted message (other types are ignored)."""
        if isinstance(msg, State):
            self.states[msg.agent] = msg
            self._dirty.update(("state", "cmd", "agents"))
        elif isinstance(msg, Command):
            self.commands[msg.agent] = msg
            self._dirty.update(("cmd", "agents"))
        elif isinstance(msg, Gains):
            self.gains = msg
            self._dirty.update(("state", "agents"))
        elif isinstance(msg, Estimate):
            self.estimate = msg
            self._dirty.update(("target", "metrics"))
        elif isinstance(msg, FlightStatus):
            self.flights[msg.agent] = msg
            self._dirty.add("vehicles")

    @property
    def pending(self) -> bool:
        """True when a frame would send something."""
        return bool(self._dirty)

    # -- output ------------------------------------------------------------------------
    def frame(self, time_ns: int) -> ViewFrame:
        """The messages of the channels whose inputs changed since the last frame."""
        dirty, self._dirty = self._dirty, set()
        frame = ViewFrame(time_ns)
        emit = frame.messages.append
        positions = {a: (s.x, s.y) for a, s in sorted(self.states.items())}
        if "state" in dirty and positions:
            if len(positions) == self.sc.n:  # poses[k] is agent k + 1: only when all are known
                emit((out.POSES_TOPIC, self._poses(time_ns, positions)))
            emit((out.GRAPH_TOPIC, self._graph(time_ns, positions)))
            emit((out.COMPLEMENT_TOPIC, self._complement(time_ns, positions)))
            desired = self._desired(time_ns, positions)
            if desired is not None:
                emit((out.DESIRED_TOPIC, desired))
        if "cmd" in dirty and positions:
            emit((out.VELOCITY_TOPIC, self._velocity(time_ns, positions)))
        if "target" in dirty and self.estimate is not None:
            emit((out.TARGET_TOPIC, self._target(time_ns)))
        if dirty & {"state", "target", "metrics"}:
            emit((out.METRICS_TOPIC, self._encoder.encode(self.metrics(positions))))
        if "agents" in dirty:
            emit((out.AGENTS_TOPIC, self._encoder.encode(self.agents())))
        if "vehicles" in dirty:
            emit((out.VEHICLES_TOPIC, self._encoder.encode(self.vehicles())))
        return frame

    def _poses(self, time_ns: int, positions: dict[int, tuple[float, float]]) -> bytes:
        return foxglove.encode(foxglove.poses_in_frame(time_ns, list(positions.values())))

    def _graph(self, time_ns: int, positions: dict[int, tuple[float, float]]) -> bytes:
        held = {a: _HOLD_COLOR for a, s in self.states.items() if s.hold}
        scene = foxglove.graph_scene_update(
            time_ns, positions, self.sc.edges, agent_colors=held or None
        )
        return foxglove.encode(scene)

    def _complement(self, time_ns: int, positions: dict[int, tuple[float, float]]) -> bytes:
        segments = [
            (positions[a], positions[b])
            for a, b in self.sc.complement
            if a in positions and b in positions
        ]
        entity = foxglove.segments_entity(
            time_ns, "complement-edges", segments, color=_COMPLEMENT_COLOR, thickness=0.01
        )
        return foxglove.encode(foxglove.scene_update([entity]))

    def _z(self, positions: dict[int, tuple[float, float]]) -> np.ndarray | None:
        if len(positions) != self.sc.n:
            return None
        return np.array([positions[a] for a in range(1, self.sc.n + 1)], dtype=float)

    def _scale(self, z: np.ndarray) -> float:
        if self.gains is not None and not self.gains.hold and self.gains.scale > 0:
            return float(self.gains.scale)
        return shape_error(z, self.sc.edge_index, self.sc.shape_sq)[1]

    def _desired(self, time_ns: int, positions: dict[int, tuple[float, float]]) -> bytes | None:
        z = self._z(positions)
        if z is None or self.sc.desired_points is None:
            return None
        q = desired_overlay(z, self.sc.desired_points, self._scale(z))
        pts = {a: (float(q[a - 1, 0]), float(q[a - 1, 1])) for a in range(1, self.sc.n + 1)}
        lines = foxglove.segments_entity(
            time_ns,
            "desired-edges",
            [(pts[a], pts[b]) for a, b in self.sc.edges],
            color=_DESIRED_COLOR,
            thickness=0.02,
        )
        dots = foxglove.spheres_entity(
            time_ns, "desired-points", pts, color=_DESIRED_COLOR, size=0.08, labels=False
        )
        return foxglove.encode(foxglove.scene_update([lines, dots]))

    def _velocity(self, time_ns: int, positions: dict[int, tuple[float, float]]) -> bytes:
        arrows = {
            a: (positions[a], (c.vx, c.vy)) for a, c in self.commands.items() if a in positions
        }
        colors = {a: _HOLD_COLOR if c.hold else _VELOCITY_COLOR for a, c in self.commands.items()}
        entity = foxglove.arrows_entity(time_ns, "commanded-velocity", arrows, colors=colors)
        return foxglove.encode(foxglove.scene_update([entity]))

    def _estimate_point(self) -> tuple[tuple[float, float], Sequence[float]] | None:
        e = self.estimate
        if e is None:
            return None
        if e.fused_x is not None and e.fused_y is not None and e.fused_cov is not None:
            return (e.fused_x, e.fused_y), e.fused_cov
        if e.x is not None and e.y is not None and e.cov is not None:
            return (e.x, e.y), e.cov
        return None

    def _target(self, time_ns: int) -> bytes:
        entities = []
        found = self._estimate_point()
        if found is not None:
            center, cov = found
            ring = foxglove.ellipse_points(center, cov, sigmas=SIGMAS)
            entities.append(
                foxglove.segments_entity(
                    time_ns, "target-ellipse", [], color=_ESTIMATE_COLOR, loop=ring
                )
            )
            entities.append(
                foxglove.spheres_entity(
                    time_ns, "target-estimate", {0: center}, color=_ESTIMATE_COLOR, labels=False
                )
            )
        if self.sc.target is not None:
            entities.append(
                foxglove.spheres_entity(
                    time_ns, "target-truth", {0: self.sc.target}, color=_TRUTH_COLOR, size=0.1,
                    labels=False,
                )
            )  # fmt: skip
        return foxglove.encode(foxglove.scene_update(entities))

    # -- the JSON channels -------------------------------------------------------------
    def metrics(self, positions: dict[int, tuple[float, float]]) -> out.ViewMetrics:
        """The figures of the newest tick (`outputs.ViewMetrics`)."""
        z = self._z(positions)
        tick = max((s.tick for s in self.states.values()), default=None)
        err = fit = None
        if z is not None:
            err, fit = shape_error(z, self.sc.edge_index, self.sc.shape_sq)
        g, e = self.gains, self.estimate
        found = self._estimate_point()
        target_error = None
        if found is not None and self.sc.target is not None:
            (ex, ey), _ = found
            target_error = math.hypot(ex - self.sc.target[0], ey - self.sc.target[1])
        return out.ViewMetrics(
            tick=tick,
            t_s=None if tick is None else tick * self.sc.dt,
            scale=None if g is None else g.scale,
            fit_scale=_finite(fit),
            shape_error=_finite(err),
            inv_dos=None if g is None else _finite(g.mismatch),
            det_fim=None if e is None else _finite(e.det_fim),
            target_error=target_error,
            holding=sum(1 for s in self.states.values() if s.hold),
            gains_tick=None if g is None else g.tick,
        )

    def agents(self) -> out.ViewAgents:
        """HOLD state and reason per agent and of the coordinator (`outputs.ViewAgents`)."""
        rows = []
        for agent in range(1, self.sc.n + 1):
            s, c = self.states.get(agent), self.commands.get(agent)
            if s is None:
                rows.append(out.AgentRow(agent=agent, state="unknown"))
                continue
            rows.append(
                out.AgentRow(
                    agent=agent,
                    state="hold" if s.hold else "running",
                    reason=_text(s.hold_reason),
                    tick=s.tick,
                    x=s.x,
                    y=s.y,
                    vx=None if c is None else c.vx,
                    vy=None if c is None else c.vy,
                    saturated=bool(c is not None and c.saturated),
                )
            )
        g = self.gains
        coordinator = (
            out.CoordinatorRow(state="unknown")
            if g is None
            else out.CoordinatorRow(
                state="hold" if g.hold else "running",
                reason=_text(g.reason),
                tick=g.tick,
                missing=list(g.missing),
            )
        )
        holding = [r.agent for r in rows if r.state == "hold"]
        return out.ViewAgents(agents=rows, coordinator=coordinator, holding=holding)

    def vehicles(self) -> out.ViewVehicles:
        """Each vehicle's flight state (`outputs.ViewVehicles`)."""
        rows = [
            out.VehicleRow(
                agent=f.agent,
                sysid=f.sysid,
                heartbeat=f.heartbeat,
                armed=f.armed,
                mode=_text(f.mode),
                lost=f.lost,
                airborne=f.airborne,
                accepts_setpoints=f.accepts_setpoints,
                reason=_text(f.reason),
                flew=f.flew,
                arm_and_fly=_text(f.arm_and_fly),
            )
            for _, f in sorted(self.flights.items())
        ]
        return out.ViewVehicles(vehicles=rows, lost=[r.agent for r in rows if r.lost])


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def scenario_view(scenario: ScenarioLike) -> ScenarioView:
    """The `ScenarioView` of a loaded scenario (``scenario.Scenario``); the desired points
    are the scenario's ``shape_points``, else a realisation of ``shape_sq``
    (``formation.shapes.realize_shape``; for n >= 4 one of the graph's realisations)."""
    from shapeform.formation.errors import ShapeError
    from shapeform.formation.shapes import realize_shape

    graph = scenario.graph
    edges = tuple((int(a) + 1, int(b) + 1) for a, b in graph.edges)
    complement = tuple((int(a) + 1, int(b) + 1) for a, b in graph.complement)
    points = scenario.shape_points
    if points is None:
        try:
            points = realize_shape(scenario.shape_sq, graph.edges, scenario.n)
        except ShapeError:  # unrealizable lengths: the loader refuses those; draw no overlay
            points = None
    target = scenario.target.position if scenario.target is not None else None
    return ScenarioView(
        n=scenario.n,
        dt=scenario.control.dt,
        edges=edges,
        complement=complement,
        edge_index=np.asarray(graph.edges),
        shape_sq=np.asarray(scenario.shape_sq, dtype=float),
        desired_points=None if points is None else np.asarray(points, dtype=float),
        target=None if target is None else (float(target[0]), float(target[1])),
    )
