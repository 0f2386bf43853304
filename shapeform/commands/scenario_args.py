"""Scenario arguments shared by every subcommand that loads a scenario."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from shapeform.errors import exit_code
from shapeform.protocols.vocabulary import COORDINATIONS, NORMALIZATIONS, TICK_MODES
from shapeform.scenario import Scenario, ScenarioError, load_scenario, parse_scale

__all__ = ["add_scenario_args", "scenario_from_args", "overrides_from_args", "fail"]


def add_scenario_args(parser: argparse.ArgumentParser, *, mode: bool = False) -> None:
    """The positional SCENARIO and the overrides that beat the file (DESIGN.md §3)."""
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    parser.add_argument("--scale", help='"varying", "optimal-constant", a number, or final=LAMBDA')
    parser.add_argument(
        "--normalize",
        choices=NORMALIZATIONS,
        help='gain normalisation: "unit" (default), "paper" (literal s_D^2/2), '
        '"size-free" (gain in 1/s)',
    )
    parser.add_argument("--duration", type=float, help="seconds of simulated time")
    parser.add_argument("--rate-hz", dest="rate_hz", type=float, help="control rate, Hz")
    parser.add_argument("--gain", type=float, help="control gain k")
    parser.add_argument(
        "--max-speed", dest="max_speed", type=float, help="per-agent speed limit, m/s"
    )
    parser.add_argument(
        "--coordination",
        choices=COORDINATIONS,
        help='"coordinator" (default: a coordinator process computes the gains) or '
        '"consensus" (no coordinator: the agents track the global sums with their neighbours)',
    )
    if mode:
        parser.add_argument("--mode", choices=TICK_MODES, help="tick mode")


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The overrides given on the command line (None values dropped)."""
    out: dict[str, Any] = {}
    for key in ("normalize", "duration", "rate_hz", "gain", "max_speed", "mode", "coordination"):
        value = getattr(args, key, None)
        if value is not None:
            out[key] = value
    scale = getattr(args, "scale", None)
    if scale is not None:
        if scale.startswith("final="):
            text = scale.split("=", 1)[1]
            try:
                out["scale"] = {"final": float(text)}
            except ValueError:
                raise ScenarioError(f"final=LAMBDA needs a number, found {text!r}") from None
        else:
            kind, value = parse_scale(scale)
            out["scale"] = value if kind == "fixed" else kind
    return out


def fail(message: str, *, exc: BaseException | None = None) -> int:
    """Print a clear error (no traceback); return 2 (bad input), or ``exit_code(exc)``: 1
    when ``exc`` is a failed run (a bus that cannot be reached, a launch, a peer gone)."""
    print(f"shapeform: error: {message}", file=sys.stderr)
    return 2 if exc is None else exit_code(exc)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario with overrides; raises ScenarioError (callers turn it into exit 2)."""
    try:
        overrides = overrides_from_args(args)
    except ValueError as exc:
        raise ScenarioError(f"--scale: {exc}") from None
    return load_scenario(args.scenario, overrides=overrides)
