"""``shapeform agent SCENARIO --id I``: one agent process (DESIGN.md §2); ``--id 1,2,3`` or
``--id 1-10`` hosts several agents in one process on one Zenoh session (issue 20)."""

from __future__ import annotations

import argparse
import re

from shapeform.agent.process import AgentConfig, main, main_hosted
from shapeform.commands.check import add_check_arg, run_check
from shapeform.commands.common import (
    add_bus_args,
    bus_config_from_args,
    fleet_from_args,
    startup_timeouts,
)
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.errors import ShapeformError, UsageError
from shapeform.protocols.keys import group_name

__all__ = ["register", "run", "parse_agent_ids"]

_ITEM = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


def parse_agent_ids(text: str, *, n: int, scenario: str) -> tuple[int, ...]:
    """The ids of ``--id``: ``3``, ``1,2,3``, ``1-10`` or a mix (``1-3,7``), each in
    ``1..n``, none twice; UsageError naming the flag otherwise."""
    ids: list[int] = []
    for item in text.split(","):
        m = _ITEM.match(item)
        if m is None:
            raise UsageError(
                f"--id {text}: expected an agent id (3), a list (1,2,3) or a range (1-10), "
                f"found {item.strip()!r}"
            )
        lo = int(m.group(1))
        hi = lo if m.group(2) is None else int(m.group(2))
        if hi < lo:
            raise UsageError(f"--id {text}: the range {lo}-{hi} is empty (lower id first)")
        for i in (lo, hi):
            if not 1 <= i <= n:
                raise UsageError(f"--id {text}: the scenario {scenario!r} has agents 1..{n}")
        for i in range(lo, hi + 1):
            if i in ids:
                raise UsageError(f"--id {text}: agent {i} is listed twice")
            ids.append(i)
    return tuple(ids)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("agent", help="run one agent process (or several agents in one) on the bus")
    add_scenario_args(p, mode=True)
    p.add_argument(
        "--id",
        dest="agent_id",
        required=True,
        metavar="I",
        help="1-based agent id; a list (1,2,3) or range (1-10) runs those agents in this one "
        "process on one Zenoh session, each its own sender, keys, HOLD state and liveliness",
    )
    add_bus_args(p)
    add_check_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    ids = parse_agent_ids(str(args.agent_id), n=scenario.n, scenario=scenario.name)
    sender = group_name(ids)
    config = AgentConfig(
        scenario=scenario,
        agent=ids[0],
        fleet=fleet_from_args(args, scenario_name=scenario.name),
        bus=bus_config_from_args(args, default_user=sender),
        **startup_timeouts(scenario, agent=True),
    )
    if len(ids) > 1 and config.bus.user is not None:
        raise UsageError(
            f"--id {args.agent_id}: agents in one process share one session and so one bus "
            f"user ({config.bus.user!r}), but an ACL gives each agent's user only its own "
            "keys: run one agent per process on a secured bus"
        )
    if args.check:
        return run_check(args, role=sender, scenario=config.scenario, bus=config.bus)
    try:
        return main(config) if len(ids) == 1 else main_hosted(config, ids)
    except ShapeformError as exc:
        return fail(f"{sender}: {exc}", exc=exc)
