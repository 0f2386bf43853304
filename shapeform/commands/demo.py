"""`shapeform demo`: the main job on the bundled default scenario (paper E1), end to end.

The work is :func:`app.demo.run_demo` (run and record over Zenoh, analyse the recording,
plot, and the constant-scale reference); this command prints what it made.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shapeform.app.demo import DEFAULT_SCENARIO, run_demo
from shapeform.app.plan import default_run_dir
from shapeform.app.report import format_metrics
from shapeform.commands.scenario_args import fail
from shapeform.errors import ShapeformError
from shapeform.protocols.vocabulary import TICK_MODES
from shapeform.scenario import load_scenario

__all__ = ["register", "run", "DEFAULT_SCENARIO"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo", help="run the default scenario (paper E1) as processes, record, analyse, plot"
    )
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        help="scenario file or bundled name (default: paper-e1)",
    )
    p.add_argument(
        "--run-dir", dest="run_dir", type=Path, help="where the run goes (default runs/<timestamp>)"
    )
    p.add_argument(
        "--mode",
        choices=TICK_MODES,
        default="lockstep",
        help="tick mode (default lockstep)",
    )
    p.add_argument(
        "--duration", type=float, help="seconds of simulated time (default: the scenario's)"
    )
    p.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        help="also serve the live Foxglove view here (up --foxglove; watch it with --mode "
        "realtime, a lockstep run is over in seconds)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    run_dir = args.run_dir or default_run_dir()
    overrides = {} if args.duration is None else {"duration": args.duration}
    scenario = load_scenario(args.scenario, overrides=overrides)
    print(
        f"demo: {scenario.name}, {scenario.n} agent processes over Zenoh ({args.mode}), "
        f"recording to {run_dir}/run.mcap"
    )
    try:
        result = run_demo(args.scenario, run_dir=run_dir, mode=args.mode, duration=args.duration,
                          foxglove=args.foxglove, terminal=sys.stderr)  # fmt: skip
    except ShapeformError as exc:
        return fail(str(exc), exc=exc)
    if result.analysis is None or result.constant is None:
        problem = result.outcome.problem or "; ".join(result.outcome.vehicle_problems)
        print(f"shapeform demo: {problem} (logs in {run_dir})", file=sys.stderr)
        return result.exit_code
    m, constant = result.analysis.metrics, result.constant
    up = result.outcome.metrics
    print(format_metrics(up, title=f"up {scenario.name} ({up['mode']})"))
    print()
    print(format_metrics(m, title=f"analyze {result.recording} (from the recording)"))
    print()
    print(
        f"optimal constant scale s_c* = {constant['optimal_constant_scale']:.4g} "
        f"(in-process reference): J_c = {constant['cost_J']:.4g}, "
        f"route {constant['total_route']:.3f} m"
    )
    print(
        f"time-varying scale (the distributed run):      J_v = {m['cost_J']:.4g}, "
        f"route {m['total_route']:.3f} m"
    )
    print()
    print(f"recording {result.recording}")
    print(f"figure    {result.figure}")
    print(f"csv       {', '.join(str(p) for p in result.csv)}")
    print(f"logs      {run_dir}")
    return 0
