"""Bus arguments shared by every process command (DESIGN.md §2): one ``add_bus_args``.

Environment variables (``SHAPEFORM_ZENOH_*``, see ``runtime.config.ENV_VARS``) are the
defaults; flags override them. A password is never taken from the command line: use
``--password-file`` (or ``SHAPEFORM_ZENOH_PASSWORD[_FILE]`` in the environment).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping
from typing import Any

from shapeform.protocols.keys import validate_fleet
from shapeform.runtime.config import ENV_VARS, MODES, BusConfig
from shapeform.scenario import Scenario

__all__ = [
    "add_bus_args",
    "bus_config_from_args",
    "fleet_from_args",
    "startup_timeouts",
    "STARTUP_TIMEOUT_S",
]

#: s the coordinator and agents wait for each other to come up.
STARTUP_TIMEOUT_S = 120.0


class _RefusePassword(argparse.Action):
    """``--password`` exists only to refuse it (and to stop abbreviation to --password-file)."""

    def __call__(self, parser: argparse.ArgumentParser, *_args: object, **_kw: object) -> None:
        parser.error("--password is not accepted on the command line: use --password-file FILE")


def add_bus_args(parser: argparse.ArgumentParser, *, fleet: bool = True) -> None:
    """Add ``--connect``, ``--listen``, ``--zenoh-mode``, ``--user``, ``--password-file``,
    ``--zenoh-config`` and (with ``fleet``) ``--fleet`` to ``parser``.

    The Zenoh mode flag is ``--zenoh-mode`` because ``--mode`` is the tick mode
    (lockstep | realtime) of the scenario commands.
    """
    group = parser.add_argument_group("bus (Zenoh)")
    group.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable or comma separated "
        f"(default ${ENV_VARS['connect']} or tcp/127.0.0.1:7447)",
    )
    group.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default ${ENV_VARS['listen']})",
    )
    group.add_argument(
        "--zenoh-mode",
        dest="zenoh_mode",
        choices=MODES,
        help=f"Zenoh node mode (default ${ENV_VARS['mode']} or client)",
    )
    group.add_argument(
        "--user", help=f"Zenoh user name (default ${ENV_VARS['user']}, else the process's name)"
    )
    group.add_argument(
        "--password-file",
        dest="password_file",
        metavar="FILE",
        help="file holding the password, or a usrpwd dictionary with a 'user:password' line",
    )
    group.add_argument("--password", nargs="?", action=_RefusePassword, help=argparse.SUPPRESS)
    group.add_argument(
        "--zenoh-config",
        dest="zenoh_config",
        metavar="FILE",
        help=f"JSON5 Zenoh config file used as the base (default ${ENV_VARS['config_file']})",
    )
    if fleet:
        group.add_argument(
            "--fleet", help="key space shapeform/<fleet>/... (default: the scenario name)"
        )


def _joined(values: list[str] | None) -> str | None:
    return ",".join(values) if values else None


def bus_config_from_args(
    args: argparse.Namespace,
    *,
    default_mode: str = "client",
    default_user: str | None = None,
    environ: Mapping[str, str] | None = None,
) -> BusConfig:
    """The process's BusConfig: flags over ``SHAPEFORM_ZENOH_*`` over defaults.

    ``default_user`` (the process's sender name, e.g. ``"agent-3"``) is the user when a
    password is given without a user. Raises ``runtime.errors.BusConfigError`` or
    ``CredentialsError`` (ValueErrors) on bad values; the CLI turns them into exit 2.
    """
    env = os.environ if environ is None else environ
    user = getattr(args, "user", None) or env.get(ENV_VARS["user"]) or None
    password_file = getattr(args, "password_file", None)
    has_password = bool(
        password_file or env.get(ENV_VARS["password"]) or env.get(ENV_VARS["password_file"])
    )
    if user is None and has_password:
        user = default_user
    return BusConfig.from_env(
        env,
        default_mode=default_mode,
        mode=getattr(args, "zenoh_mode", None),
        connect=_joined(getattr(args, "connect", None)),
        listen=_joined(getattr(args, "listen", None)),
        user=user,
        password_file=password_file,
        config_file=getattr(args, "zenoh_config", None),
    )


def fleet_from_args(args: argparse.Namespace, *, scenario_name: str) -> str:
    """``--fleet`` if given, else the scenario name; validated (KeyExprError otherwise)."""
    return validate_fleet(getattr(args, "fleet", None) or scenario_name)


def startup_timeouts(scenario: Scenario, *, agent: bool = False) -> dict[str, Any]:
    """``startup_timeout_s`` (with ``agent`` also ``vehicle_ready_timeout_s``) of a fleet:
    a mavlink fleet comes up only once every vehicle flies (``[mavlink] ready_timeout``:
    arm-and-fly on ArduPilot needs ~40 s of EKF before it may arm, then the take-off), so
    its processes also wait that much longer for each other."""
    if scenario.vehicle.model != "mavlink":
        return {"startup_timeout_s": STARTUP_TIMEOUT_S}
    ready = scenario.mavlink.ready_timeout
    out = {"startup_timeout_s": STARTUP_TIMEOUT_S + ready}
    if agent:
        out["vehicle_ready_timeout_s"] = ready
    return out
