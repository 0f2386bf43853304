"""`python -m studies.rigidity rigid|topology|page`: the two studies of issue 21 and their
page, docs/RIGIDITY.md (``make study-rigidity``, ``make study-rigidity-page``).

* ``rigid``: rigid graphs with redundant edges against minimal ones, and the loss of an edge
  or an agent mid-run (:mod:`studies.rigidity.rigid`).
* ``topology``: the paper's conjecture that fewer triangular complement edges cost less,
  over every minimally rigid graph (n <= 6) or a seeded sample
  (:mod:`studies.rigidity.topology`, :mod:`studies.rigidity.stats`).
* ``page``: docs/RIGIDITY.md and its figures from the data files alone.

Each study writes its data files to ``--out`` (default the repository's docs/rigidity),
then the page (``--page``, default docs/RIGIDITY.md). Runs are spread over ``--workers``
processes (default 2); the same seed gives the same data whatever the number of workers.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from shapeform.protocols.vocabulary import NORMALIZATIONS

from shapeform.errors import UsageError
from studies.command import run_command
from studies.rigidity.common import Settings
from studies.rigidity.data import load_snapshot

__all__ = [
    "PROG",
    "DEFAULT_OUT",
    "DEFAULT_PAGE",
    "build_parser",
    "main",
    "run_rigid_study",
    "run_topology_study",
    "run_page",
    "parse_sizes",
]

PROG = "python -m studies.rigidity"
_DOCS = Path(__file__).resolve().parents[2] / "docs"
#: The repository's data directory and page, wherever the study is started from.
DEFAULT_OUT = _DOCS / "rigidity"
DEFAULT_PAGE = _DOCS / "RIGIDITY.md"

MAX_AGENTS = 12
MAX_COUNT = 100_000
MAX_WORKERS = 64


def parse_sizes(text: str, *, flag: str, low: int = 3, high: int = MAX_COUNT) -> list[int]:
    """``"6,7,8"`` -> [6, 7, 8], each in ``[low, high]``; UsageError naming ``flag``."""
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise UsageError(f"{flag}: expected comma-separated integers, found {text!r}") from None
    if not values or any(not low <= v <= high for v in values):
        raise UsageError(f"{flag}: expected integers in {low}..{high}, found {text!r}")
    return values


def _per_size(text: str, sizes: list[int], *, flag: str) -> dict[int, int]:
    """``"16"`` (every size) or ``"16,12,12,6"`` (one per size, in order)."""
    counts = parse_sizes(text, flag=flag, low=1)
    if len(counts) == 1:
        counts = counts * len(sizes)
    if len(counts) != len(sizes):
        raise UsageError(
            f"{flag}: expected 1 or {len(sizes)} counts (one per size), found {text!r}"
        )
    return dict(zip(sizes, counts, strict=True))


def _paths(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="data directory (default the repository's docs/rigidity)",
    )
    p.add_argument(
        "--page",
        type=Path,
        default=DEFAULT_PAGE,
        help="page to regenerate (default the repository's docs/RIGIDITY.md)",
    )


def _common(p: argparse.ArgumentParser, *, duration: float) -> None:
    _paths(p)
    p.add_argument(
        "--seed", type=int, default=21, help="seed of every instance and graph sample (default 21)"
    )
    p.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    p.add_argument(
        "--normalize",
        choices=NORMALIZATIONS,
        default="unit",
        help='gain normalisation (default "unit")',
    )
    p.add_argument("--gain", type=float, default=1.0, help="gain k (default 1)")
    p.add_argument(
        "--max-step",
        dest="max_step",
        type=float,
        default=0.1,
        help="largest integration step, s (default 0.1)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=duration,
        help=f"simulated seconds per run (default {duration:g})",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser with its ``rigid``, ``topology`` and ``page`` subcommands (each sets
    ``func``)."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Issue 21 (docs/RIGIDITY.md): rigid graphs beyond minimal ones, and the "
        "topology conjecture.",
    )
    inner = p.add_subparsers(dest="study", required=True, metavar="{rigid,topology,page}")
    r = inner.add_parser(
        "rigid", help="redundant edges against minimal graphs; an edge or agent lost mid-run"
    )
    _common(r, duration=60.0)
    r.add_argument("--sizes", default="6,8,10", help="agent counts (default 6,8,10)")
    r.add_argument(
        "--extras",
        default="0,1,2,3,5",
        help="redundant edges k (default 0,1,2,3,5; 0 = the minimal graph)",
    )
    r.add_argument("--seeds", type=int, default=24, help="instances per size (default 24)")
    r.add_argument(
        "--loss-time",
        dest="loss_time",
        type=float,
        default=2.0,
        help="when the edge or agent is lost, s (default 2)",
    )
    r.set_defaults(func=run_rigid_study)
    t = inner.add_parser(
        "topology", help="J, time and route against |G'| over minimally rigid graphs"
    )
    _common(t, duration=60.0)
    t.add_argument(
        "--sizes", default="6,7,8,10", help="agent counts (default 6,7,8,10; all graphs up to 6)"
    )
    t.add_argument(
        "--instances",
        default="16,12,12,6",
        help="instances: one count, or one per size (default 16,12,12,6)",
    )
    t.add_argument(
        "--samples",
        default="1000",
        help="sampled graphs per size above 6: one count, or one per size (default 1000)",
    )
    t.set_defaults(func=run_topology_study)
    g = inner.add_parser(
        "page", help="regenerate docs/RIGIDITY.md and its figures from the data files"
    )
    _paths(g)
    g.set_defaults(func=run_page)
    return p


def _settings(args: argparse.Namespace) -> Settings:
    for flag, value, top in (
        ("--gain", args.gain, 1e6),
        ("--max-step", args.max_step, 10.0),
        ("--duration", args.duration, 3600.0),
    ):
        if not 0 < value <= top:
            raise UsageError(f"{flag}: expected a number in (0, {top:g}], found {value!r}")
    if not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f"--workers: expected 1..{MAX_WORKERS}, found {args.workers}")
    return Settings(
        normalize=args.normalize, gain=args.gain, max_step=args.max_step, duration=args.duration
    )


def _progress(label: str) -> Any:
    started = time.perf_counter()

    def report(done: int, total: int) -> None:
        print(
            f"study {label}: {done}/{total} tasks, {time.perf_counter() - started:.0f} s",
            file=sys.stderr,
        )

    return report


def _environment(before: dict[str, Any], started: float, workers: int) -> dict[str, Any]:
    return {
        "load_before": before,
        "load_after": load_snapshot(),
        "wall_seconds": round(time.perf_counter() - started, 1),
        "workers": workers,
    }


def run_rigid_study(args: argparse.Namespace) -> int:
    """Run the rigid-graph study, write rigid-runs.csv and rigid.json, then the page."""
    from studies.rigidity.report import rigid_summary, write_rigid
    from studies.rigidity.rigid import RigidPlan, run_rigid

    settings = _settings(args)
    extras = parse_sizes(args.extras, flag="--extras", low=0, high=20)
    if 0 not in extras:
        extras = [0, *extras]
    plan = RigidPlan(
        seed=args.seed,
        settings=settings,
        sizes=tuple(parse_sizes(args.sizes, flag="--sizes", low=6, high=MAX_AGENTS)),
        extras=tuple(sorted(set(extras))),
        seeds=parse_sizes(str(args.seeds), flag="--seeds", low=1, high=1000)[0],
        loss_time=args.loss_time,
    )
    if not 0 < plan.loss_time < settings.duration:
        raise UsageError(
            f"--loss-time: expected 0 < s < --duration ({settings.duration:g}), "
            f"found {plan.loss_time!r}"
        )
    before, started = load_snapshot(), time.perf_counter()
    rows, checks = run_rigid(plan, workers=args.workers, progress=_progress("rigid"))
    report = {
        "plan": plan.as_dict(),
        "environment": _environment(before, started, args.workers),
        "crosscheck": checks,
        "summary": rigid_summary(rows, list(plan.extras)),
    }
    paths = write_rigid(args.out, rows, report)
    return _finish(args, paths)


def run_topology_study(args: argparse.Namespace) -> int:
    """Run the topology study, write topology-runs.csv.gz, topology.json and the
    counterexamples' scenario files, then the page."""
    from studies.rigidity.report import topology_report, write_topology
    from studies.rigidity.topology import TopologyPlan, run_topology

    settings = _settings(args)
    sizes = parse_sizes(args.sizes, flag="--sizes", low=4, high=MAX_AGENTS)
    big = [n for n in sizes if n > 6]
    plan = TopologyPlan(
        seed=args.seed,
        settings=settings,
        instances=_per_size(args.instances, sizes, flag="--instances"),
        samples=_per_size(args.samples, big, flag="--samples") if big else {},
    )
    plan = replace(plan, instances={n: min(k, 1000) for n, k in plan.instances.items()})
    before, started = load_snapshot(), time.perf_counter()
    graphs, results = run_topology(plan, workers=args.workers, progress=_progress("topology"))
    env = _environment(before, started, args.workers)
    rows, report = topology_report(plan, graphs, results, environment=env)
    paths = write_topology(args.out, rows, report)
    return _finish(args, paths)


def _finish(args: argparse.Namespace, paths: list[Path]) -> int:
    from studies.rigidity.page import write_page

    paths += write_page(args.out, args.page)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def run_page(args: argparse.Namespace) -> int:
    """Regenerate the page and its figures from the data files."""
    if not (args.out / "topology.json").exists() and not (args.out / "rigid.json").exists():
        raise UsageError(
            f"--out: no topology.json or rigid.json in {args.out}; "
            f"run `{PROG} rigid|topology` first"
        )
    return _finish(args, [])


def main(argv: list[str] | None = None) -> int:
    """``python -m studies.rigidity ...``: the exit code (2 for bad input, one line on
    stderr)."""
    return run_command(build_parser(), argv)
