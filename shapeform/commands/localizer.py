"""``shapeform localizer SCENARIO``: the bearing-only localizer process (DESIGN.md §2).

``--check`` validates the arguments, the scenario and the bus options, prints
``ok: localizer <scenario> <hash>`` and exits 0 without connecting
(:mod:`shapeform.commands.check`).
"""

from __future__ import annotations

import argparse
import math

from shapeform.commands.check import add_check_arg, run_check
from shapeform.commands.common import add_bus_args, bus_config_from_args, fleet_from_args
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.errors import ShapeformError
from shapeform.localizer.errors import LocalizerConfigError
from shapeform.localizer.estimator import DEFAULT_BLOCK
from shapeform.localizer.process import SENDER, LocalizerConfig, main

__all__ = ["register", "run", "config_from_args"]

_RULE = (
    "A tick's bearings are complete when every agent has sent one for that tick or a later "
    "one; otherwise the tick closes --grace seconds after its first bearing. Ticks close in "
    "order, so estimates leave in tick order; later bearings for a closed tick are dropped "
    "('late'). Each closed tick gives one Estimate: the tick's ML estimate (unobservable, with "
    "the reason, below 2 bearings or for a singular geometry) and the estimate fused over the run."
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``localizer`` subcommand."""
    p = sub.add_parser(
        "localizer",
        help="run the bearing-only localizer process on the bus",
        description="Subscribe to agent/*/bearing, publish localizer/estimate per tick. " + _RULE,
    )
    add_scenario_args(p, mode=True)  # up passes --mode to every child (it enters the hash)
    p.add_argument(
        "--grace",
        type=float,
        default=0.5,
        metavar="S",
        help="close an incomplete tick this many seconds after its first bearing (default 0.5)",
    )
    p.add_argument(
        "--block",
        type=int,
        default=DEFAULT_BLOCK,
        metavar="TICKS",
        help=f"ticks per fusion block (default {DEFAULT_BLOCK})",
    )
    p.add_argument(
        "--status-period",
        dest="status_period",
        type=float,
        default=1.0,
        metavar="S",
        help="publish a Status with reject counters this often (default 1 s)",
    )
    add_check_arg(p)
    add_bus_args(p)
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> LocalizerConfig:
    """The process config; raises ScenarioError, BusConfigError or LocalizerError (ValueErrors)."""
    for flag, value in (("--grace", args.grace), ("--status-period", args.status_period)):
        if not (math.isfinite(value) and value > 0):
            raise LocalizerConfigError(
                f"{flag} must be a finite number of seconds > 0, found {value!r}"
            )
    if args.block < 1:
        raise LocalizerConfigError(f"--block must be an integer >= 1 tick, found {args.block!r}")
    scenario = scenario_from_args(args)
    return LocalizerConfig(
        scenario=scenario,
        fleet=fleet_from_args(args, scenario_name=scenario.name),
        bus=bus_config_from_args(args, default_user=SENDER),
        grace_s=args.grace,
        block=args.block,
        status_period_s=args.status_period,
    )


def run(args: argparse.Namespace) -> int:
    """0 on a clean stop (or a passed ``--check``), 2 on bad arguments or scenario."""
    config = config_from_args(args)
    config.bus.to_zenoh_config()
    if args.check:
        return run_check(args, role=SENDER, scenario=config.scenario, bus=config.bus)
    try:
        return main(config)
    except ShapeformError as exc:
        return fail(f"localizer: {exc}", exc=exc)
