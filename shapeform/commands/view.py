"""``shapeform view SCENARIO``: the live Foxglove view of a running fleet (``viewer.process``).

Give it the same scenario file and overrides as the fleet's processes (their scenario hash
is checked on every message). It binds 127.0.0.1:8765 unless ``--foxglove [HOST:]PORT``
says otherwise: the view has no authentication, so bind another interface knowingly.
"""

from __future__ import annotations

import argparse

from shapeform.commands.check import add_check_arg, run_check
from shapeform.commands.common import add_bus_args, bus_config_from_args, fleet_from_args
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.errors import ShapeformError
from shapeform.viewer.endpoint import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ, parse_endpoint

__all__ = ["register", "run", "add_foxglove_arg", "READER_USER"]

#: The bus user of the view in a secured fleet: a read-only reader (``shapeform.app.secure``).
READER_USER = "launcher"


def add_foxglove_arg(
    parser: argparse.ArgumentParser, *, default: str | None, frame_hz_help: str | None = None
) -> None:
    """``--foxglove [HOST:]PORT``, and ``--frame-hz`` when ``frame_hz_help`` says what it is."""
    parser.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        default=default,
        help="serve the Foxglove WebSocket protocol here (HOST defaults to 127.0.0.1; "
        "PORT 0: any free port)" + (f"; default {default}" if default else ""),
    )
    if frame_hz_help is not None:
        parser.add_argument(
            "--frame-hz",
            dest="frame_hz",
            type=float,
            default=DEFAULT_RATE_HZ,
            metavar="HZ",
            help=f"{frame_hz_help} (default {DEFAULT_RATE_HZ:g})",
        )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "view",
        help="serve the live Foxglove view of a running fleet (ws://127.0.0.1:8765)",
        description="Subscribe (read only) to the States, Commands, Gains, target Estimate "
        "and vehicle flight states of a fleet and serve them to Foxglove or Lichtblick over "
        "the Foxglove WebSocket protocol (foxglove-sdk): poses, graph and complement edges, "
        "the desired shape at the current scale, velocity arrows, HOLDs, scale / shape error "
        "/ 1/DOS, the target estimate and its 2-sigma ellipse. Import the shipped "
        "layout in the app (python -m shapeform.viewer.layout prints its path). Prints "
        "'view of <fleet> on ws://HOST:PORT' once serving.",
    )
    add_scenario_args(p, mode=True)
    add_foxglove_arg(
        p,
        default=f"{DEFAULT_HOST}:{DEFAULT_PORT}",
        frame_hz_help="view frames per second at most",
    )
    p.add_argument(
        "--stop-after",
        dest="stop_after",
        type=float,
        metavar="SECONDS",
        help="stop by itself after this many wall-clock seconds (default: at SIGINT/SIGTERM)",
    )
    add_check_arg(p)
    add_bus_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shapeform.viewer.process import ViewConfig, check, main  # the SDK: only to serve

    scenario = scenario_from_args(args)
    config = ViewConfig(
        scenario=scenario,
        bus=bus_config_from_args(args, default_user=READER_USER),
        endpoint=parse_endpoint(args.foxglove),
        fleet=fleet_from_args(args, scenario_name=scenario.name),
        rate_hz=args.frame_hz,
        stop_after_s=args.stop_after,
    )
    check(config)
    if args.check:
        return run_check(args, role="view", scenario=scenario, bus=config.bus)
    try:
        return main(config)
    except (ShapeformError, OSError) as exc:
        return fail(f"view: {exc}", exc=exc)
