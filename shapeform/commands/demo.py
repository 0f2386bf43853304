"""`shapeform demo`: the main job on the bundled default scenario (E1)."""

from __future__ import annotations

import argparse
from pathlib import Path

from scenario import ScenarioError, load_scenario
from shapeform.commands.scenario_args import fail
from shapeform.reference import reference_run
from shapeform.report import format_metrics

__all__ = ["register", "run", "DEFAULT_SCENARIO"]

#: The bundled default scenario: the paper's Table 1 set-up.
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper-e1.toml"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="run the bundled default scenario (paper E1) and print a summary")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario file (default: paper E1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario)
        varying = reference_run(scenario, integrator="ode")[2]
        constant = reference_run(load_scenario(args.scenario, overrides={"scale": "optimal-constant"}), integrator="ode")[2]
    except ScenarioError as exc:
        return fail(str(exc))
    print(format_metrics(varying, title=f"{scenario.name}: time-varying scale"))
    print()
    print(format_metrics(constant, title=f"{scenario.name}: optimal constant scale"))
    print()
    print(
        f"J_v = {varying['cost_J']:.4g} vs J_c(s_c*) = {constant['cost_J']:.4g}; "
        f"route {varying['total_route']:.3f} m vs {constant['total_route']:.3f} m"
    )
    return 0
