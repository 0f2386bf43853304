"""`python -m studies.e4 [SCENARIO] [--out docs/e4]`: regenerate the E4 study (figures,
summary.json, table); ``make study-e4``.

Runs :func:`studies.e4.study.run_study` on the 3-agent scenario (default
``scenarios/paper-e4.toml``) with a near target (default: the scenario's ``[target]``) and a
far one, writes the PNGs of :mod:`studies.e4.plots` and ``summary.json`` to ``--out``
(default the repository's docs/e4), and prints the comparison table (or the summary with
``--json``). docs/E4.md quotes this output.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from shapeform.scenario import Scenario

from shapeform.api import load
from shapeform.errors import UsageError
from studies.command import run_command
from studies.e4.study import E4Case, default_cases, run_study

__all__ = [
    "PROG",
    "DEFAULT_SCENARIO",
    "DEFAULT_OUT",
    "DEFAULT_FAR",
    "build_parser",
    "main",
    "run",
    "format_table",
]

PROG = "python -m studies.e4"
DEFAULT_SCENARIO = "paper-e4"  # bundled (shapeform.api.load)
#: The repository's docs/e4, wherever the study is started from.
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "docs" / "e4"
#: The far target: about 23 m from the formation's centroid, ~7 formation sizes away.
DEFAULT_FAR = (20.0, 15.0)


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, found {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, found {text!r}")
    return x, y


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 3:
        raise argparse.ArgumentTypeError(f"expected an integer >= 3, found {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The study's parser (its ``func`` is :func:`run`)."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Regenerate the E4 study (docs/E4.md): DOS and det I, constant vs "
        "varying scale.",
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"3-agent scenario TOML (default {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="directory for the PNGs and summary.json (default the repository's docs/e4)",
    )
    p.add_argument(
        "--near",
        type=_point,
        metavar="X,Y",
        help="near target, m (default: the scenario's [target])",
    )
    p.add_argument(
        "--far",
        type=_point,
        metavar="X,Y",
        default=DEFAULT_FAR,
        help=f"far target, m (default {DEFAULT_FAR[0]:g},{DEFAULT_FAR[1]:g})",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=3.0,
        help="first simulation horizon, s, for the unit-speed laws (scaled for faster ones; "
        "default 3)",
    )
    p.add_argument(
        "--samples", type=_positive_int, default=2001, help="samples per run (default 2001)"
    )
    p.add_argument(
        "--max-doublings",
        dest="max_doublings",
        type=int,
        default=6,
        help="times the horizon may double until a run settles (default 6)",
    )
    p.add_argument(
        "--cases",
        metavar="SLUGS",
        help="comma-separated subset of unit-free, paper-free, unit-sat<v>, paper-sat<v> "
        "(<v> the scenario's max_speed; default: all four)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the summary JSON instead of the table"
    )
    p.set_defaults(func=run)
    return p


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def _pct(value: float) -> str:
    return "  n/a" if math.isnan(value) else f"{100.0 * value:5.1f}%"


def format_table(summary: dict[str, Any]) -> str:
    """The comparison table: per case J and, per axis, fractions where varying beats constant."""
    targets = list(summary["targets"])
    lines = [f"{'case':<12} {'J_v':>10} {'J_c':>10} {'t_conv v':>9} {'t_conv c':>9}"]
    for slug, case in summary["cases"].items():
        v, c = case["runs"]["varying"], case["runs"]["optimal-constant"]
        lines.append(
            f"{slug:<12} {v['cost_J']:>10.4g} {c['cost_J']:>10.4g} "
            f"{_num(v['t_conv']):>9} {_num(c['t_conv']):>9}"
        )
    head = " ".join(f"{'detI ' + t:>11}" for t in targets)
    lines += [
        "",
        f"{'case':<12} {'axis':<5} {'DOS_Th':>7} {'DOS*':>7} {'shape':>7} {head}  DOS_Th lost at",
    ]
    for comp in summary["comparisons"]:
        dets = " ".join(f"{_pct(comp['det_i'][t]):>11}" for t in targets)
        lost = comp["dos_theta_lost_at"]
        lines.append(
            f"{comp['case']:<12} {comp['axis']:<5} "
            f"{_pct(comp['dos_theta']):>7} {_pct(comp['dos_star']):>7} "
            f"{_pct(comp['shape_err']):>7} {dets}  {'never' if lost is None else f'{lost:.4g}'}"
        )
    lines.append(
        "(fractions of the axis where varying beats constant; 'shape': smaller size-free shape "
        "error)"
    )
    return "\n".join(lines)


def _cases(scenario: Scenario, text: str | None) -> list[E4Case] | None:
    """The cases named by ``--cases`` (None: all); UsageError naming the known slugs."""
    if text is None:
        return None
    known = {case.slug: case for case in default_cases(scenario)}
    wanted = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [slug for slug in wanted if slug not in known]
    if unknown or not wanted:
        raise UsageError(f"--cases: unknown case(s) {unknown or [text]}; known: {', '.join(known)}")
    return [known[slug] for slug in wanted]


def _display(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it (the summary names
    ``docs/e4``, not this machine's checkout)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def run(args: argparse.Namespace) -> int:
    """Run the study, write figures and summary.json; 0 on success. A bad scenario or flag
    raises a ShapeformError (:func:`main` prints it as one line, exit 2)."""
    from studies.e4.plots import write_figures

    scenario = load(args.scenario).scenario
    near = args.near or (scenario.target.position if scenario.target else None)
    if near is None:
        raise UsageError(f"{args.scenario} has no [target]; give --near X,Y")
    if args.duration <= 0 or not math.isfinite(args.duration):
        raise UsageError(f"--duration must be a positive number of seconds, found {args.duration}")
    study = run_study(
        scenario,
        {"near": tuple(near), "far": args.far},
        cases=_cases(scenario, args.cases),
        duration=args.duration,
        samples=args.samples,
        max_doublings=max(0, args.max_doublings),
    )
    summary = study.summary()
    summary["scenario"] = scenario.source
    summary["command"] = (
        PROG
        + " "
        + " ".join(
            [
                scenario.source,
                "--out",
                _display(args.out),
                "--far",
                f"{args.far[0]:g},{args.far[1]:g}",
            ]
        )
    )
    figures = write_figures(study, args.out)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_table(summary))
        print("wrote " + ", ".join(str(p) for p in [*figures, args.out / "summary.json"]))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m studies.e4 ...``: the exit code (2 for bad input, one line on stderr)."""
    return run_command(build_parser(), argv)
