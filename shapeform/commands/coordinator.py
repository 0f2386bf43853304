"""``shapeform coordinator SCENARIO``: the coordinator process (DESIGN.md §2)."""

from __future__ import annotations

import argparse

from shapeform.commands.check import add_check_arg, run_check
from shapeform.commands.common import (
    add_bus_args,
    bus_config_from_args,
    fleet_from_args,
    startup_timeouts,
)
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.coordinator.process import CoordinatorConfig, main
from shapeform.errors import ShapeformError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("coordinator", help="run the coordinator process (global scale and weights)")
    add_scenario_args(p, mode=True)
    add_bus_args(p)
    add_check_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    if scenario.control.coordination == "consensus":  # issue 17: nothing to coordinate
        return fail(
            'coordinator: [control] coordination is "consensus": no coordinator runs in that '
            "mode (the agents track the global sums with their neighbours)"
        )
    config = CoordinatorConfig(
        scenario=scenario,
        fleet=fleet_from_args(args, scenario_name=scenario.name),
        bus=bus_config_from_args(args, default_user="coordinator"),
        **startup_timeouts(scenario),
    )
    if args.check:
        return run_check(args, role="coordinator", scenario=config.scenario, bus=config.bus)
    try:
        return main(config)
    except ShapeformError as exc:
        return fail(f"coordinator: {exc}", exc=exc)
