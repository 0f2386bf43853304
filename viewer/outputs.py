"""The view's own channels: what Foxglove plots and tabulates, as JSON with a JSON Schema
(DESIGN.md §1 for the quantities). The 3D channels are the Foxglove SDK's well-known
messages (``recording.foxglove``); these are shapeform's, named ``shapeform.View*``.

Every number is finite or null (JSON has no NaN): null means "not known yet".
"""

from __future__ import annotations

from typing import Any

import msgspec

__all__ = [
    "POSES_TOPIC",
    "GRAPH_TOPIC",
    "COMPLEMENT_TOPIC",
    "DESIRED_TOPIC",
    "VELOCITY_TOPIC",
    "TARGET_TOPIC",
    "METRICS_TOPIC",
    "AGENTS_TOPIC",
    "VEHICLES_TOPIC",
    "SCENE_TOPICS",
    "ViewMetrics",
    "AgentRow",
    "CoordinatorRow",
    "ViewAgents",
    "VehicleRow",
    "ViewVehicles",
    "JSON_CHANNELS",
    "json_schema",
]

#: ``foxglove.PosesInFrame``: the agents in id order (the recorder writes the same channel).
POSES_TOPIC = "foxglove/poses"
#: ``foxglove.SceneUpdate``: G's edges, a sphere and label per agent (red while in HOLD).
GRAPH_TOPIC = "foxglove/graph"
#: ``foxglove.SceneUpdate``: the triangular complement G' (agent pairs two hops apart).
COMPLEMENT_TOPIC = "foxglove/complement"
#: ``foxglove.SceneUpdate``: the desired shape at the current scale, placed over the team.
DESIRED_TOPIC = "foxglove/desired"
#: ``foxglove.SceneUpdate``: each agent's commanded velocity as an arrow (1 s of travel).
VELOCITY_TOPIC = "foxglove/velocity"
#: ``foxglove.SceneUpdate``: the target estimate, its 2-sigma covariance ellipse, the truth.
TARGET_TOPIC = "foxglove/target"
#: ``shapeform.ViewMetrics``: scale, shape error, 1/DOS, det I (plottable numbers).
METRICS_TOPIC = "foxglove/metrics"
#: ``shapeform.ViewAgents``: HOLD state and reason per agent and of the coordinator.
AGENTS_TOPIC = "foxglove/agents"
#: ``shapeform.ViewVehicles``: each MAVLink vehicle's armed / mode / lost state.
VEHICLES_TOPIC = "foxglove/vehicles"

#: The SceneUpdate channels (the poses are a PosesInFrame).
SCENE_TOPICS = (GRAPH_TOPIC, COMPLEMENT_TOPIC, DESIRED_TOPIC, VELOCITY_TOPIC, TARGET_TOPIC)


def _d(text: str) -> msgspec.Meta:
    return msgspec.Meta(description=text)


class ViewMetrics(msgspec.Struct, frozen=True, kw_only=True):
    """The formation's figures at the newest tick (DESIGN.md §1)."""

    tick: int | None = msgspec.field(default=None)
    t_s: float | None = None  # s of simulated time: tick * dt
    scale: float | None = None  # Theta of the newest Gains
    fit_scale: float | None = None  # best-fit scale of the geometry, r . Sbar / Sbar . Sbar
    shape_error: float | None = None  # |r - s Sbar| / |r|, s the best-fit scale
    inv_dos: float | None = None  # 1/DOS = L = |R^T (r - Theta Sbar)|^2 of the Gains, m^6
    det_fim: float | None = None  # det I of the newest Estimate, m^-4
    target_error: float | None = None  # |estimate - true target|, m (scenario [target])
    holding: int = 0  # agents in HOLD
    gains_tick: int | None = None


class AgentRow(msgspec.Struct, frozen=True, kw_only=True):
    agent: int
    state: str  # "running" | "hold" | "unknown" (no State yet)
    reason: str = ""  # why it holds ("" when not holding)
    tick: int | None = None  # tick of its newest State
    x: float | None = None  # m, north
    y: float | None = None  # m, east
    vx: float | None = None  # commanded velocity, m/s, north
    vy: float | None = None  # commanded velocity, m/s, east
    saturated: bool = False  # max_speed limited the newest command


class CoordinatorRow(msgspec.Struct, frozen=True, kw_only=True):
    state: str  # "running" | "hold" | "unknown" (no Gains yet)
    reason: str = ""
    tick: int | None = None  # tick of the newest Gains
    missing: list[int] = msgspec.field(default_factory=list)  # agents missing at that tick


class ViewAgents(msgspec.Struct, frozen=True, kw_only=True):
    """HOLD state and reason per agent (``agents[i-1]`` is agent i) and of the coordinator."""

    agents: list[AgentRow]
    coordinator: CoordinatorRow
    holding: list[int] = msgspec.field(default_factory=list)  # agent ids in HOLD


class VehicleRow(msgspec.Struct, frozen=True, kw_only=True):
    agent: int
    sysid: int
    heartbeat: str  # "never" | "ok" | "lost"
    armed: bool | None = None
    mode: str = ""
    lost: bool = False
    airborne: bool | None = None
    accepts_setpoints: bool = False
    reason: str = ""
    flew: bool = False
    arm_and_fly: str = ""


class ViewVehicles(msgspec.Struct, frozen=True, kw_only=True):
    """Each MAVLink vehicle as the bridge reports it (``bridge/<i>/flight``)."""

    vehicles: list[VehicleRow]
    lost: list[int] = msgspec.field(default_factory=list)  # agent ids of lost vehicles


def json_schema(struct: type[msgspec.Struct], name: str) -> dict[str, Any]:
    """A self-contained JSON Schema object titled ``name`` (what Foxglove's JSON channels take)."""
    exported = msgspec.json.schema(struct)
    defs = exported.get("$defs", {})
    body = dict(defs.pop(struct.__name__, exported))
    body["title"] = name
    if defs:
        body["$defs"] = defs
    return body


#: topic -> (schema name, struct) of the JSON channels.
JSON_CHANNELS: dict[str, tuple[str, type[msgspec.Struct]]] = {
    METRICS_TOPIC: ("shapeform.ViewMetrics", ViewMetrics),
    AGENTS_TOPIC: ("shapeform.ViewAgents", ViewAgents),
    VEHICLES_TOPIC: ("shapeform.ViewVehicles", ViewVehicles),
}
