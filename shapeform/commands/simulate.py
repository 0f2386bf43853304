"""`shapeform simulate` (in-process reference run) and `shapeform scan` (J over constant scales)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from shapeform.app.reference import (
    INTEGRATORS,
    parse_range,
    reference_run,
    scan_scales,
    startup_warning,
)
from shapeform.app.report import format_metrics
from shapeform.commands.scenario_args import add_scenario_args, scenario_from_args
from shapeform.errors import UsageError
from shapeform.scenario import Scenario, ScenarioError

__all__ = ["register", "run_simulate", "run_scan"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("simulate", help="run a scenario in-process (the reference)")
    add_scenario_args(p)
    p.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default="ode",
        help="adaptive ODE (default) or Euler at 1/rate_hz",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.set_defaults(func=run_simulate)

    q = sub.add_parser("scan", help="cost J_c for a range of constant scales, next to J_v and s_c*")
    add_scenario_args(q)
    q.add_argument(
        "--scales", default="0.1:0.9:0.1", help="START:STOP:STEP, inclusive (default 0.1:0.9:0.1)"
    )
    q.add_argument("--integrator", choices=INTEGRATORS, default="ode")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=run_scan)


def run_simulate(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    law, _, metrics = reference_run(scenario, integrator=args.integrator)
    warning = startup_warning(law, scenario)
    if warning is not None:
        print(f"shapeform: warning: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(metrics))
    else:
        print(format_metrics(metrics, title=f"simulate {scenario.name} ({args.integrator})"))
    return 0


def run_scan(args: argparse.Namespace) -> int:
    def scenario_at(scale: str | float) -> Scenario:
        given = scale if isinstance(scale, str) else repr(scale)  # as --scale would give it
        try:
            return scenario_from_args(argparse.Namespace(**{**vars(args), "scale": given}))
        except ScenarioError as exc:  # a scale of --scales is refused: say which flag asked
            if isinstance(scale, str):
                raise
            raise UsageError(f"--scales: scale {scale:g}: {exc}") from None

    result = scan_scales(scenario_at, parse_range(args.scales), integrator=args.integrator)
    print(json.dumps(result) if args.json else _scan_table(result))
    return 0


def _scan_table(res: dict[str, Any]) -> str:
    lines = [
        f"scan {res['scenario']}: constant scale s_c against cost J_c",
        f"{'s_c':>8} {'J_c':>12} {'route':>10}",
    ]
    for row in res["constant"]:
        mark = "  <- least" if row["scale"] == res["argmin_scan"] else ""
        lines.append(
            f"{row['scale']:>8.3f} {row['cost_J']:>12.6g} {row['total_route']:>10.4f}{mark}"
        )
    lines.append(
        f"s_c* = {res['optimal_constant_scale']:.6g}: J_c = {res['J_c_optimal']:.6g}, "
        f"route {res['route_c_optimal']:.4f}"
    )
    lines.append(
        f"varying scale: J_v = {res['J_v']:.6g}, route {res['route_v']:.4f}, "
        f"final scale {res['final_scale_v']:.6g}"
    )
    return "\n".join(lines)
