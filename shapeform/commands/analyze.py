"""``shapeform analyze RUN.mcap``: the metrics of a recorded run, as ``simulate``/``up`` print
them, from the scenario stored in the file (DESIGN.md §3); optional figure and CSV.

A cut file (the recorder was killed) is analysed up to the cut; the notice goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shapeform.app.analysis import analyze_run, check_recording_path, load_recording
from shapeform.app.analysis.export import check_csv_dir, write_csv
from shapeform.app.flights import VEHICLE_EXIT_CODE
from shapeform.app.report import format_metrics

__all__ = ["register", "run"]

#: Figures keys `format_metrics` does not show, printed below its table.
_BUS_ROWS = ("recorded_ticks", "missing_states", "truncated")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "analyze",
        help="metrics (as simulate/up print them), a figure and CSV of a recorded run",
        description="Rebuild the scenario stored in RUN.mcap, take the agents' States of each "
        "tick as z(k) and compute the same metrics as simulate and up.",
    )
    p.add_argument("run", metavar="RUN.mcap", type=Path, help="a file written by shapeform record")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="write the figure of the run (PNG)")
    p.add_argument(
        "--csv", type=Path, metavar="DIR", help="write the time series as CSV files into DIR"
    )
    p.set_defaults(func=run)


def _table(metrics: dict[str, object]) -> str:
    lines = [
        format_metrics(metrics, title=f"analyze {metrics['scenario']} ({metrics['recording']})")
    ]
    lines += [f"{key.replace('_', ' '):<32} {metrics[key]}" for key in _BUS_ROWS]
    gaps = metrics["gaps"]
    lines.append(f"{'sequence gaps, messages':<32} {gaps['missing']}")  # type: ignore[index]
    if metrics.get("dropped"):
        lines.append(f"{'dropped':<32} {metrics['dropped']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """0, or 3 for a vehicle problem; bad input (a file that is no recording, an output
    path that cannot be written) raises a ShapeformError, exit 2 in the CLI."""
    check_recording_path(args.run)
    if args.plot is not None:  # checked before any work, so nothing is written half-way
        from shapeform.app.analysis.plots import check_figure_path  # matplotlib only when asked for

        check_figure_path(args.plot)
    if args.csv is not None:
        check_csv_dir(args.csv)
    recording = load_recording(args.run)
    notice = recording.run.cut_notice()
    if notice:
        done = "analysed up to the cut" if recording.run.truncated else "analysed the rest"
        print(f"analyze: {notice}; {done}", file=sys.stderr)
    analysis = analyze_run(recording)
    if args.plot is not None:
        from shapeform.app.analysis.plots import plot_run

        print(f"analyze: figure {plot_run(analysis, args.plot)}", file=sys.stderr)
    if args.csv is not None:
        written = write_csv(analysis, args.csv)
        print(f"analyze: CSV {', '.join(str(p) for p in written)}", file=sys.stderr)
    trouble = analysis.metrics.get("vehicle_problems") or []
    for line in trouble:  # first, as up says it
        print(f"analyze: VEHICLE PROBLEM: {line}", file=sys.stderr if args.json else sys.stdout)
    print(json.dumps(analysis.metrics) if args.json else _table(analysis.metrics))
    return VEHICLE_EXIT_CODE if trouble else 0
