"""``shapeform up SCENARIO``: the router, the coordinator and n agents on localhost (DESIGN.md §2).

The flags are :class:`app.plan.UpOptions`; :func:`app.up.run_up` plans, starts, waits for
and stops the run; this command prints the vehicle problems first, then the metrics (one
JSON object with ``--json``) and exits with :func:`app.up.exit_code_of` (0, 1, 3, 130/143).
The run directory (default ``runs/<timestamp>``) holds each child's log, the merged log,
``metrics.json`` and ``trajectory.json`` (the observed samples). ``--arm-and-fly`` is
passed to the bridge; it is never the default.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shapeform.app.plan import UpOptions
from shapeform.app.report import format_metrics
from shapeform.app.up import exit_code_of, run_up
from shapeform.commands.scenario_args import add_scenario_args, fail, overrides_from_args
from shapeform.errors import ShapeformError

__all__ = ["register", "run", "options_from_args"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "up", help="run router, coordinator and agents as separate processes on localhost"
    )
    add_scenario_args(p, mode=True)
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument(
        "--secure", action="store_true", help="router with user/password auth and an ACL"
    )
    p.add_argument(
        "--tls",
        action="store_true",
        help="TLS links: a CA and router certificate made for this run (RUN_DIR/tls, "
        "needs openssl)",
    )
    p.add_argument("--fleet", help="key space shapeform/<fleet>/... (default: the scenario name)")
    p.add_argument(
        "--run-dir", dest="run_dir", type=Path, help="logs and results (default runs/<timestamp>)"
    )
    p.add_argument(
        "--router",
        metavar="ENDPOINT",
        help="router listen endpoint (default: a free loopback port)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        help="give up after this many seconds (default 60 + 5 x duration, "
        "+ [mavlink] ready_timeout with mavlink vehicles)",
    )
    p.add_argument(
        "--restart",
        choices=("no", "on-failure"),
        default="no",
        help="on-failure: start a child again when it exits non-zero or dies of a signal "
        "the launcher did not send (at most 5 times each; default no)",
    )
    p.add_argument(
        "--grace", type=float, default=5.0, help="seconds between SIGTERM and SIGKILL (default 5)"
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="RUN.mcap",
        help="also run the recorder: every bus sample into this MCAP file",
    )
    p.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        help="also run the live Foxglove view (shapeform view) serving this WebSocket "
        "endpoint (HOST defaults to 127.0.0.1)",
    )
    p.add_argument(
        "--mavlink",
        metavar="URL",
        help="also run the bridge to autopilots at this pymavlink URL (tlog in the run dir)",
    )
    p.add_argument(
        "--agents-per-process",
        dest="agents_per_process",
        type=int,
        default=1,
        metavar="K",
        help="host K agents in each agent process, on one Zenoh session (agents 1..K, K+1..2K, "
        "...; default 1: one process per agent, as deployed)",
    )
    p.add_argument(
        "--arm-and-fly",
        dest="arm_and_fly",
        action="store_true",
        help="the bridge sets GUIDED/OFFBOARD, arms and takes off to [mavlink] altitude "
        'first (never by default; needs --mavlink or [vehicle] model = "mavlink")',
    )
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> UpOptions:
    """``up``'s flags as the typed options the application layer takes."""
    return UpOptions(
        scenario=Path(args.scenario),
        overrides=overrides_from_args(args),
        fleet=args.fleet,
        run_dir=args.run_dir,
        router=args.router,
        timeout=args.timeout,
        restart=args.restart == "on-failure",
        grace=args.grace,
        record=args.record,
        foxglove=args.foxglove,
        mavlink=args.mavlink,
        agents_per_process=args.agents_per_process,
        arm_and_fly=args.arm_and_fly,
        secure=args.secure,
        tls=args.tls,
    )


def run(args: argparse.Namespace) -> int:
    try:
        outcome = run_up(options_from_args(args), terminal=sys.stderr)
    except ShapeformError as exc:  # bad options, a child that never got ready, no bus
        return fail(str(exc), exc=exc)
    metrics, run_dir = outcome.metrics, outcome.plan.run_dir
    for line in outcome.vehicle_problems:  # first, and on stderr too with --json
        print(
            f"shapeform up: VEHICLE PROBLEM: {line}", file=sys.stderr if args.json else sys.stdout
        )
    if outcome.problem:
        print(f"shapeform up: {outcome.problem} (logs in {run_dir})", file=sys.stderr)
    title = f"up {outcome.plan.scenario.name} ({metrics['mode']})"
    print(json.dumps(metrics) if args.json else format_metrics(metrics, title=title))
    return exit_code_of(outcome)
