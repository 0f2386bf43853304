"""The scenario file contract (DESIGN.md §3): TOML in, a validated typed `Scenario` out.

The file's tables and keys are declared once, in ``schema.py``; ``python -m
shapeform.scenario`` prints them as JSON Schema (``schema.json_schema()``)."""

from shapeform.scenario.errors import ScenarioError
from shapeform.scenario.loader import (
    OVERRIDE_KEYS,
    bundled_scenarios,
    load_scenario,
    parse_scale,
    parse_scenario,
    read_document,
    resolve_scenario,
)
from shapeform.scenario.model import (
    BusTable,
    ControlConfig,
    MavlinkTable,
    Scenario,
    TargetConfig,
    VehicleTable,
)

__all__ = [
    "OVERRIDE_KEYS",
    "ScenarioError",
    "load_scenario",
    "bundled_scenarios",
    "resolve_scenario",
    "parse_scale",
    "parse_scenario",
    "read_document",
    "Scenario",
    "ControlConfig",
    "TargetConfig",
    "BusTable",
    "VehicleTable",
    "MavlinkTable",
]
