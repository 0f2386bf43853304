"""The scenario file's schema (DESIGN.md §3): every table and key, its kind and range, its
default and whether it is required, declared once here; the loader (``loader.py``) walks it.

A default is the field default of the typed scenario (``scenario/model.py``, ``LawSpec``,
``Mission``, ``Safety``), read from the class; bounds come from ``scenario/limits.py`` and
choices from ``protocols/vocabulary.py``. Unknown tables and keys are refused. What needs
mathematics (rigidity, collinearity, realisable shapes, the mission's speeds, the scale
floor) is checked after the walk, by the loader and ``guidance.py``.

:func:`json_schema` gives the same schema as JSON Schema (draft 2020-12) for editors and
the docs (``python -m shapeform.scenario`` prints it). It cannot say what depends on the
agent count (one point, endpoint or altitude per agent, agent ids up to ``agents``),
that numbers are finite (JSON has no nan), that 3.0 is no integer (TOML tells them apart)
nor what needs the mathematics: there the loader alone refuses.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from shapeform.formation import LawSpec
from shapeform.formation.mission import Mission, Safety
from shapeform.protocols.vocabulary import (
    AUTOPILOTS,
    COORDINATIONS,
    NORMALIZATIONS,
    RIGIDITIES,
    TICK_MODES,
    VEHICLE_MODELS,
)
from shapeform.scenario import limits
from shapeform.scenario.kinds import JSON, Choice, Flag, Integer, Kind, Number, Scale, Text
from shapeform.scenario.lists import Edges, ListOf, OneOrPerAgent, Point, Points, Vector, Waypoints
from shapeform.scenario.model import (
    BusTable,
    ControlConfig,
    MavlinkTable,
    Scenario,
    TargetConfig,
    VehicleTable,
)

__all__ = [
    "Key",
    "Table",
    "REQUIRED",
    "NAME",
    "TABLES",
    "OVERRIDES",
    "OVERRIDE_KEYS",
    "json_schema",
    "default_of",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a key the file must give.
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Key:
    """One key: its kind, its default (REQUIRED; None: the scenario has None when the file
    leaves it out; else the model's field default, :func:`default_of`) and what it means
    (unit, frame) for the JSON Schema's description."""

    name: str
    kind: Kind
    default: Any
    doc: str


@dataclass(frozen=True)
class Table:
    """``[name]``: its keys in reading order; ``presence``: the file must give it, may leave
    it out (the scenario then has None), or leaves it to its keys' defaults; ``one_of``:
    exactly one of these keys."""

    name: str
    keys: tuple[Key, ...]
    presence: Literal["required", "optional", "defaults"]
    doc: str
    one_of: tuple[str, ...] = ()


def default_of(model: type, name: str) -> Any:
    """The default of field ``name`` of the dataclass ``model`` (read, not repeated)."""
    found = {f.name: f for f in dataclasses.fields(model)}[name]
    if found.default is dataclasses.MISSING:
        raise LookupError(f"{model.__name__}.{name} has no default")  # the schema's own bug
    return found.default


def _key(name: str, kind: Kind, model: type, doc: str, *, attr: str = "") -> Key:
    """A key whose default is ``model``'s field ``attr`` (its own name by default)."""
    return Key(name, kind, default_of(model, attr or name), doc)


def _required(name: str, kind: Kind, doc: str) -> Key:
    """A key the file must give."""
    return Key(name, kind, REQUIRED, doc)


def _positive(limit: float | None = None) -> Number:
    return Number(above=0, limit=limit)


RATE = _positive(limits.MAX_RATE_HZ)
SECONDS = _positive(limits.MAX_SECONDS)
LAT_LON_ALT = Vector(
    ("lat_deg", "lon_deg", "alt_m"),
    (
        Number(within=(-90.0, 90.0), unit=" deg"),
        Number(within=(-180.0, 180.0), unit=" deg"),
        Number(within=(-limits.MAX_ALTITUDE_M, limits.MAX_ALTITUDE_M), unit=" m"),
    ),
)
SYSID = Integer(low=1, high=254)
SETPOINT_HZ = Number(
    at_least=limits.MIN_SETPOINT_HZ,
    limit=limits.MAX_RATE_HZ,
    why="PX4 and ArduPilot time out on slower streams",
)

#: The top-level keys besides the tables.
NAME = (
    Key(
        "name",
        Text("a non-empty string without / * $ # ? or spaces", forbid="/*$#? "),
        None,
        "the scenario's name, in key expressions (default: the file's name without .toml)",
    ),
)

FORMATION = Table(
    "formation",
    (
        _required("agents", Integer(low=3, limit=limits.MAX_AGENTS,
                                    below="a formation needs at least 3 agents"),
                  "number of agents n (ids 1..n)"),
        _key("rigidity", Choice(RIGIDITIES), Scenario,
             '"minimal": m = 2n - 3 edges; "rigid": redundant edges too'),
        _required("edges", Edges(), "[i, j] pairs of 1-based agent ids; order = edge index"),
        Key("shape_sq", ListOf(Number(within=limits.SHAPE_SQ_RANGE, unit=" m^2"),
                               "squared edge lengths, m^2"), None,
            "desired squared edge lengths, m^2, one per edge (or shape_points)"),
        Key("shape_points", Points(), None, "desired [x, y] positions, m, one per agent"),
        _required("initial", Points(), "initial [x, y] positions, m north/east, one per agent"),
    ),
    "required",
    "the graph, the desired shape and the initial positions",
    one_of=("shape_sq", "shape_points"),
)  # fmt: skip

CONTROL = Table(
    "control",
    (
        _key("scale", Scale(), LawSpec, '"varying", "optimal-constant", a number or '
             "{ final = lambda }", attr="mode"),
        _key("normalize", Choice(NORMALIZATIONS), LawSpec, "the gain normalisation"),
        _key("gain", _positive(limits.MAX_GAIN), LawSpec, "k (1/(s m^2) under unit)"),
        _key("rate_hz", RATE, ControlConfig, "control ticks per second, Hz"),
        _key("max_speed", _positive(limits.MAX_SPEED), LawSpec, "per agent, m/s"),
        _key("duration", _positive(), ControlConfig, "s of simulated time"),
        _key("coordination", Choice(COORDINATIONS), ControlConfig,
             "a coordinator process, or consensus among the agents"),
        _key("consensus_rounds", Integer(low=1, limit=limits.MAX_CONSENSUS_ROUNDS),
             ControlConfig, "consensus: averaging rounds per control tick"),
        _key("consensus_warmup_rounds", Integer(low=0, limit=limits.MAX_CONSENSUS_ROUNDS),
             ControlConfig, "consensus: extra rounds at tick 0"),
    ),
    "defaults",
    "the law, its rate and duration",
)  # fmt: skip

TARGET = Table(
    "target",
    (
        _required("position", Point(), "[x, y] of the stationary target, m"),
        _key("bearing_noise_deg", Number(above=0, limit=limits.MAX_NOISE_DEG), TargetConfig,
             "standard deviation of a bearing, deg"),
        _key("rate_hz", RATE, TargetConfig, "bearings per second, Hz (default: one per tick)"),
        _key("seed", Integer(low=0), TargetConfig, "seed of the bearing noise"),
    ),
    "optional",
    "bearing-only localisation of a stationary target",
)  # fmt: skip

BUS = Table(
    "bus",
    (
        _key("mode", Choice(TICK_MODES), BusTable, "wait for the messages, or the wall clock"),
        _key("stale_ticks", Integer(low=1, limit=limits.MAX_TICKS), BusTable,
             "realtime: data older than this many ticks -> HOLD"),
        _key("stale_s", SECONDS, BusTable, "lockstep: waiting longer than this, s -> HOLD"),
    ),
    "defaults",
    "tick mode and staleness timeouts",
)  # fmt: skip

VEHICLE = Table(
    "vehicle",
    (_key("model", Choice(VEHICLE_MODELS), VehicleTable, "the agents' vehicle model"),),
    "defaults",
    "the agents' vehicle model",
)

MISSION = Table(
    "mission",
    (
        _required("waypoints", Waypoints(), "[x, y] m north/east, or [x, y, hold_s]"),
        _required("cruise", _positive(limits.MAX_SPEED),
                  "m/s of the centroid, below [control] max_speed"),
        _key("radius", _positive(limits.MAX_COORD_M), Mission,
             "m: a waypoint is reached within it"),
        Key("slow_radius", _positive(limits.MAX_COORD_M), None,
            f"m: the speed falls to zero inside it (default: Mission's "
            f"{default_of(Mission, 'slow_radius'):g}, or radius when larger)"),
    ),
    "optional",
    "the centroid through waypoints, the shape kept on the way",
)  # fmt: skip

SAFETY = Table(
    "safety",
    (
        _required("min_separation", _positive(limits.MAX_COORD_M),
                  "m between any two agents: the scale floor, and the filter"),
        Key("filter", Flag(), True, "the per-agent safety filter during the transient"),
        _key("alpha", RATE, Safety, "1/s: how fast the barrier may close"),
        _key("range", _positive(), Safety, "m: the agents a filter considers (default: all)",
             attr="sensing_range"),
    ),
    "optional",
    "the minimum separation: the scale floor and the per-agent filter",
)  # fmt: skip

MAVLINK = Table(
    "mavlink",
    (
        _key("url", Text("a pymavlink connection string"), MavlinkTable,
             "one link for every vehicle"),
        _key("endpoints", ListOf(Text("a connection string"), "connection strings",
                                 per_agent=True), MavlinkTable, "one link per agent"),
        _key("sysids", ListOf(SYSID, "system ids", per_agent=True, distinct=True),
             MavlinkTable, "each agent's MAVLink system id"),
        _key("bridge_sysid", Integer(low=1, high=255), MavlinkTable, "the bridge's system id"),
        _key("bridge_compid", Integer(low=1, high=255), MavlinkTable,
             "the bridge's component id"),
        _key("origin", LAT_LON_ALT, MavlinkTable, "the local frame's origin"),
        _key("altitude", OneOrPerAgent(_positive(limits.MAX_ALTITUDE_M)), MavlinkTable,
             "m above home: one, or one per vehicle (layers)"),
        _key("setpoint_hz", SETPOINT_HZ, MavlinkTable, "setpoints per agent per second, Hz"),
        _key("stale_after", SECONDS, MavlinkTable,
             "s: older commands -> zero velocity; older vehicle feedback -> HOLD"),
        _key("autopilot", Choice(AUTOPILOTS), MavlinkTable,
             '"auto": from each vehicle\'s HEARTBEAT'),
        _key("heartbeat_timeout", SECONDS, MavlinkTable,
             "s without a vehicle HEARTBEAT -> reported lost"),
        _key("telemetry_hz", RATE, MavlinkTable, "position messages asked of each vehicle, Hz"),
        _key("arm_timeout", SECONDS, MavlinkTable, "s of arming attempts (--arm-and-fly)"),
        _key("ready_timeout", SECONDS, MavlinkTable,
             "s an agent waits for its vehicle to fly the setpoints"),
    ),
    "defaults",
    "the bridge's links and frames",
)  # fmt: skip

#: Every table, in reading order: [formation] first (its ``agents`` sizes the lists).
TABLES: tuple[Table, ...] = (FORMATION, CONTROL, TARGET, BUS, VEHICLE, MISSION, SAFETY, MAVLINK)
#: The keys the command line overrides (``--scale``, ``--mode``, ...) and their tables.
OVERRIDES: dict[str, str] = {
    "scale": "control",
    "normalize": "control",
    "duration": "control",
    "rate_hz": "control",
    "gain": "control",
    "max_speed": "control",
    "mode": "bus",
    "coordination": "control",
}
OVERRIDE_KEYS: tuple[str, ...] = tuple(OVERRIDES)


def _plain(value: Any) -> Any:
    """A default as JSON holds it (tuples as lists); None for none JSON can hold (inf)."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _properties(keys: tuple[Key, ...]) -> tuple[JSON, list[str]]:
    properties: JSON = {}
    for key in keys:
        prop = {**key.kind.json_schema(), "description": key.doc}
        default = _plain(key.default) if key.default is not REQUIRED else None
        if default is not None:
            prop["default"] = default
        properties[key.name] = prop
    return properties, [k.name for k in keys if k.default is REQUIRED]


def _table_schema(table: Table) -> JSON:
    properties, required = _properties(table.keys)
    out: JSON = {
        "type": "object",
        "description": table.doc,
        "properties": properties,
        "additionalProperties": False,
    }
    if required:
        out["required"] = required
    if table.one_of:
        out["oneOf"] = [{"required": [k]} for k in table.one_of]
    return out


def json_schema() -> JSON:
    """The scenario file as JSON Schema (draft 2020-12), from the same tables the loader
    walks (see the module's docstring for what it cannot say)."""
    properties, _ = _properties(NAME)
    properties.update({t.name: _table_schema(t) for t in TABLES})
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "shapeform scenario",
        "description": "A shapeform scenario file (TOML; DESIGN.md §3).",
        "type": "object",
        "properties": properties,
        "required": [t.name for t in TABLES if t.presence == "required"],
        "additionalProperties": False,
    }
