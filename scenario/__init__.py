"""The scenario file contract (DESIGN.md §3): TOML in, a validated typed `Scenario` out."""

from scenario.loader import OVERRIDE_KEYS, ScenarioError, load_scenario, parse_scale, parse_scenario
from scenario.model import (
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
    "parse_scale",
    "parse_scenario",
    "Scenario",
    "ControlConfig",
    "TargetConfig",
    "BusTable",
    "VehicleTable",
    "MavlinkTable",
]
