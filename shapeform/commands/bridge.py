"""``shapeform bridge SCENARIO``: the MAVLink bridge process (DESIGN.md §2, §3 "MAVLink").

The defaults come from the scenario's ``[mavlink]`` table; ``--mavlink URL`` beats its
``url`` and ``endpoints``. ``--check`` validates the arguments, the scenario, the bridge
configuration and the bus options, prints ``ok: bridge <scenario> <hash>`` and exits 0
without opening a link or a session. ``up``'s bridge child is ``app.plan.bridge_specs``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shapeform.bridge.process import BridgeProcessConfig, bridge_config_for, main
from shapeform.commands.check import add_check_arg, run_check
from shapeform.commands.common import add_bus_args, bus_config_from_args, fleet_from_args
from shapeform.commands.scenario_args import add_scenario_args, scenario_from_args
from shapeform.errors import ShapeformError

__all__ = ["register", "run", "config_from_args"]

_ABOUT = (
    "Subscribe to agent/*/cmd; stream each agent's newest command to its autopilot as "
    "SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, velocity only: type_mask 3527, "
    "vz = 0 but for the --arm-and-fly climb) at [mavlink] setpoint_hz, zero velocity when the "
    "command is missing or older than stale_after; heartbeats at 1 Hz; publish "
    "bridge/<i>/setpoint, agent/<i>/vehicle (local NED about [mavlink] origin) and bridge/status."
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``bridge`` subcommand."""
    p = sub.add_parser(
        "bridge", help="stream the agents' commands to autopilots over MAVLink", description=_ABOUT
    )
    add_scenario_args(p, mode=True)
    p.add_argument(
        "--mavlink",
        metavar="URL",
        help="pymavlink connection string for the whole fleet, e.g. "
        "udpout:127.0.0.1:14550, udpin:0.0.0.0:14550, tcp:127.0.0.1:5760 "
        "(beats [mavlink] url and endpoints)",
    )
    p.add_argument(
        "--arm-and-fly",
        dest="arm_and_fly",
        action="store_true",
        help="set GUIDED/OFFBOARD, arm and take off to [mavlink] altitude first",
    )
    p.add_argument(
        "--tlog",
        type=Path,
        metavar="PATH",
        help="record every MAVLink packet, both directions, as a .tlog",
    )
    p.add_argument(
        "--status-period",
        dest="status_period",
        type=float,
        default=1.0,
        metavar="S",
        help="publish a Status with the counters this often (default 1 s)",
    )
    add_check_arg(p)
    add_bus_args(p)
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> BridgeProcessConfig:
    """The process config; raises ScenarioError, BusConfigError or BridgeError (ValueErrors)."""
    scenario = scenario_from_args(args)
    return BridgeProcessConfig(
        scenario=scenario,
        fleet=fleet_from_args(args, scenario_name=scenario.name),
        bus=bus_config_from_args(args, default_user="bridge"),
        bridge=bridge_config_for(scenario, url=args.mavlink),
        arm_and_fly=args.arm_and_fly,
        tlog_path=args.tlog,
        status_period_s=args.status_period,
    )


def run(args: argparse.Namespace) -> int:
    """0 on a clean stop (or a passed ``--check``), 2 on bad arguments or a MAVLink
    connection string that can never work, 1 when the bus cannot be opened (a link that
    is refused, drops or does not resolve is retried inside the bridge, never an exit)."""
    config = config_from_args(args)
    config.bus.to_zenoh_config()
    if args.check:
        return run_check(args, role="bridge", scenario=config.scenario, bus=config.bus)
    try:
        return main(config)
    except (ShapeformError, OSError) as exc:
        print(f"shapeform: error: bridge: {exc}", file=sys.stderr, flush=True)
        return 1
