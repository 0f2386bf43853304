"""``--check`` for every process subcommand: validate, print one line, exit without connecting.

docker-compose files are checked on machines without a Docker engine by running each
service's command with ``--check`` (tests/deploy). A command module needs two lines::

    add_check_arg(parser)                                   # in register()
    if args.check: return run_check(args, role="agent-3")   # first thing in its run()

``run_check`` loads the scenario with the command-line overrides, builds the BusConfig
from the bus flags and ``SHAPEFORM_ZENOH_*`` (reading a password file if one is named)
and the zenoh config from it, checks the fleet name, and prints
``ok: <role> <scenario name> <scenario hash>``. Errors exit 2 with a message naming the
file or flag. Give ``scenario`` / ``bus`` when the command has built them already (then
the command's own validation has run too).
"""

from __future__ import annotations

import argparse

from shapeform.commands.common import bus_config_from_args, fleet_from_args
from shapeform.commands.scenario_args import scenario_from_args
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario

__all__ = ["add_check_arg", "run_check"]


def add_check_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--check``."""
    parser.add_argument(
        "--check",
        action="store_true",
        help="validate the arguments, the scenario and the bus options, print "
        "'ok: <role> <scenario> <hash>' and exit without connecting",
    )


def run_check(
    args: argparse.Namespace,
    *,
    role: str,
    scenario: Scenario | None = None,
    bus: BusConfig | None = None,
    default_mode: str = "client",
) -> int:
    """Validate what the command would run with; 0 and one ``ok:`` line, or 2 and the error.

    A command without a SCENARIO argument (``router``) prints ``ok: <role> <bus summary>``.
    """
    has_scenario = scenario is not None or getattr(args, "scenario", None) is not None
    scen = scenario if scenario is not None else scenario_from_args(args) if has_scenario else None
    cfg = (
        bus
        if bus is not None
        else bus_config_from_args(args, default_mode=default_mode, default_user=role)
    )
    cfg.to_zenoh_config()
    if scen is not None:
        fleet_from_args(args, scenario_name=scen.name)
    print(
        f"ok: {role} {scen.name} {scen.hash}" if scen else f"ok: {role} {cfg.describe()}",
        flush=True,
    )
    return 0
