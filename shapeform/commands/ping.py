"""``shapeform ping``: is the router reachable, and are these processes alive? (healthchecks)

Opens a client session (``--connect``, ``SHAPEFORM_ZENOH_*``, credentials as for every
process) and, with ``--alive SENDER`` (repeatable), queries the liveliness tokens
``shapeform/<fleet>/alive/<sender>`` (DESIGN.md §2: presence uses liveliness tokens).
Exit 0: reachable and every named sender alive; 1: unreachable, refused, or a sender
missing (named on stderr); 2: bad arguments. docker-compose runs it as each Python
service's healthcheck.
"""

from __future__ import annotations

import argparse
import sys

from shapeform.commands.common import add_bus_args, bus_config_from_args
from shapeform.errors import UsageError
from shapeform.protocols.keys import validate_fleet, validate_sender
from shapeform.runtime.bus import alive_senders, open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.errors import BusOpenError

__all__ = ["register", "run", "main"]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "ping",
        help="check that the router answers and that processes are alive (healthchecks)",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "--alive",
        action="append",
        default=[],
        metavar="SENDER",
        help="a sender (agent-<i>, coordinator, localizer, bridge, recorder) that must be alive; "
        "repeatable (needs --fleet)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="liveliness query timeout (default 3 s)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="validate the arguments and bus options, print 'ok: ping <fleet>' and exit",
    )
    add_bus_args(parser)
    parser.set_defaults(func=run)


def main(cfg: BusConfig, *, fleet: str | None, senders: list[str], timeout: float) -> int:
    """Open a session; 0 if every sender in ``senders`` has a liveliness token, else 1."""
    try:
        with open_session(cfg) as session:
            alive = alive_senders(session, fleet, timeout=timeout) if fleet and senders else set()
    except BusOpenError as exc:
        print(f"shapeform ping: {exc}", file=sys.stderr)
        return 1
    missing = [s for s in senders if s not in alive]
    if missing:
        print(
            f"shapeform ping: not alive in fleet {fleet!r}: {', '.join(missing)}", file=sys.stderr
        )
        return 1
    print(f"alive: {', '.join(senders)}" if senders else f"router reachable ({cfg.describe()})")
    return 0


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise UsageError(f"--timeout must be > 0, found {args.timeout}")
    senders = [validate_sender(s) for s in args.alive]
    if senders and not args.fleet:
        raise UsageError("--alive needs --fleet (the scenario name, unless set otherwise)")
    fleet = validate_fleet(args.fleet) if args.fleet else None
    default_user = senders[0] if len(senders) == 1 else None
    cfg = bus_config_from_args(args, default_user=default_user)
    cfg.to_zenoh_config()
    if args.check:
        print(f"ok: ping {fleet or '-'}", flush=True)
        return 0
    return main(cfg, fleet=fleet, senders=senders, timeout=args.timeout)
