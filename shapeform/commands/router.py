"""``shapeform router``: a Zenoh router in Python router mode, until SIGTERM/SIGINT.

DESIGN.md §2. Prints ``router listening on <endpoints>`` once up (launchers and tests
wait for that line). With ``--credentials`` clients must log in (usrpwd dictionary);
with ``--acl-scenario`` the access-control list is generated from the scenario
(``runtime.security.acl_config``). ``--config FILE.json5`` is the same file
docker-compose hands to the official zenohd; flags given here override it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import zenoh

from shapeform.commands.check import add_check_arg, run_check
from shapeform.errors import UsageError
from shapeform.protocols.keys import validate_fleet
from shapeform.runtime.config import ENV_VARS, BusConfig
from shapeform.runtime.lifecycle import StopFlag, stop_on_signals
from shapeform.runtime.security import acl_config
from shapeform.scenario import load_scenario

__all__ = ["register", "run", "main", "router_config_from_args"]

#: Variables the router reads; SHAPEFORM_ZENOH_CONNECT/USER/MODE are meant for clients.
_ROUTER_ENV = ("listen", "config_file", "credentials_file", "multicast")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "router",
        help="run a Zenoh router (Python router mode) until SIGTERM/SIGINT",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default ${ENV_VARS['listen']}, "
        "else tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--config", metavar="FILE.json5", help="JSON5 zenoh config file used as the base"
    )
    parser.add_argument(
        "--credentials",
        metavar="FILE",
        help="usrpwd dictionary (user:password lines): clients must log in",
    )
    parser.add_argument(
        "--acl-scenario",
        dest="acl_scenario",
        metavar="SCENARIO",
        help="generate the access-control list from this scenario (needs --credentials)",
    )
    parser.add_argument(
        "--fleet", help="fleet name of the ACL key space (default: the scenario name)"
    )
    add_check_arg(parser)
    parser.set_defaults(func=run)


def router_config_from_args(args: argparse.Namespace, environ: Any = None) -> BusConfig:
    """The router's BusConfig; raises UsageError / ScenarioError (ValueErrors)."""
    env = os.environ if environ is None else environ
    router_env = {
        ENV_VARS[name]: env[ENV_VARS[name]] for name in _ROUTER_ENV if ENV_VARS[name] in env
    }
    acl = None
    if args.acl_scenario:
        scenario = load_scenario(args.acl_scenario)
        fleet = validate_fleet(args.fleet or scenario.name)
        acl = acl_config(fleet, scenario.n)
    elif args.fleet:
        raise UsageError("--fleet only names the ACL key space: give --acl-scenario too")
    credentials = args.credentials or router_env.get(ENV_VARS["credentials_file"])
    if acl is not None and not credentials:
        raise UsageError("--acl-scenario needs --credentials (the ACL names logged-in users)")
    if credentials and not os.path.isfile(credentials):
        raise UsageError(f"--credentials: no such file {credentials!r}")
    if args.config and not os.path.isfile(args.config):
        raise UsageError(f"--config: no such file {args.config!r}")
    return BusConfig.from_env(
        router_env,
        mode="router",
        listen=",".join(args.listen) if args.listen else None,
        config_file=args.config,
        credentials_file=credentials,
        acl=acl,
    )


def _listen_endpoints(cfg: BusConfig, zcfg: zenoh.Config) -> list[str]:
    if cfg.effective_listen():
        return list(cfg.effective_listen())
    try:
        value = json.loads(zcfg.get_json("listen/endpoints"))
    except (zenoh.ZError, ValueError, TypeError):
        return []
    if isinstance(value, dict):
        value = value.get("router", [])
    return [str(v) for v in value] if isinstance(value, list) else []


def main(cfg: BusConfig, *, stop: StopFlag | None = None) -> int:
    """Run the router until ``stop`` is set (or SIGTERM/SIGINT in the main thread)."""
    stop = stop or StopFlag()
    zcfg = cfg.to_zenoh_config()
    endpoints = _listen_endpoints(cfg, zcfg)
    with stop_on_signals(stop):
        try:
            session = zenoh.open(zcfg)
        except zenoh.ZError as exc:
            print(f"shapeform router: cannot start on {endpoints}: {exc}", file=sys.stderr)
            return 1
        try:
            if cfg.credentials_file:
                what = "user/password auth + ACL" if cfg.acl is not None else "user/password auth"
                print(f"shapeform router: {what} enabled", file=sys.stderr, flush=True)
            print(f"router listening on {','.join(endpoints)}", flush=True)
            while not stop.wait(0.5):
                pass
        finally:
            session.close()
    return 0


def run(args: argparse.Namespace) -> int:
    cfg = router_config_from_args(args)
    cfg.to_zenoh_config()
    if args.check:
        return run_check(args, role="router", bus=cfg)
    zenoh.try_init_log_from_env()
    return main(cfg)
