"""``shapeform record SCENARIO --out RUN.mcap``: the recorder process (DESIGN.md §2, §3).

Give it the same scenario file and overrides as the other processes of the run, so that
the scenario hash stored in the file is the one in their messages.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from shapeform.commands.common import add_bus_args, bus_config_from_args, fleet_from_args
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.errors import ShapeformError
from shapeform.recorder.process import SENDER, RecordConfig, check, main

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "record",
        help="record every bus sample of a fleet into an MCAP file, until SIGINT/SIGTERM",
        description="Subscribe to shapeform/<fleet>/** (read only) and write every sample to "
        "an MCAP file: one channel per key, JSON messages with JSON schemas, the scenario "
        "stored in the file. Prints 'recording <fleet> to <path>' once subscribed.",
    )
    add_scenario_args(p, mode=True)
    p.add_argument(
        "--out", required=True, type=Path, metavar="RUN.mcap", help="the MCAP file to write"
    )
    p.add_argument(
        "--stop-after",
        dest="stop_after",
        type=float,
        metavar="SECONDS",
        help="stop by itself after this many wall-clock seconds (default: at SIGINT/SIGTERM)",
    )
    p.add_argument(
        "--no-positions",
        dest="positions",
        action="store_false",
        help="do not derive the Foxglove position channels from the States",
    )
    p.add_argument(
        "--check", action="store_true", help="validate the arguments and exit 0 without connecting"
    )
    add_bus_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    config = RecordConfig(
        scenario=scenario, out=args.out, bus=bus_config_from_args(args, default_user=SENDER),
        fleet=fleet_from_args(args, scenario_name=scenario.name), stop_after_s=args.stop_after,
        positions=args.positions,
    )  # fmt: skip
    description = check(config)
    if args.check:
        print(description)
        return 0
    try:
        return main(config)
    except (ShapeformError, OSError) as exc:
        return fail(f"record: {exc}", exc=exc)
