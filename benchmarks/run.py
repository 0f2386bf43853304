"""The performance suite: every figure of docs/PERFORMANCE.md in one command.

Usage: ``.venv/bin/python benchmarks/run.py [--quick] [--json] [--write | --no-write]
[--save FILE] [--report-from FILE]`` (``make bench``). Prints one JSON object with ``--json``
(else a table), saves it to ``--save`` (default ``runs/bench-<start>.json``), and rewrites
``docs/PERFORMANCE.md`` (not after ``--quick`` unless ``--write``) (each figure beside its
goal and its ratio to a baseline measured in the same run), keeping the hand-written
analysis between the markers of ``perf_report``. The machine is shared and noisy: figures
are medians over repeated runs, each with the 1-minute load average seen while it was
measured. ``--report-from FILE`` measures nothing: it rewrites the page from a saved run
(after a change to the report's layout or wording, not to what it measures).

It calls the existing benchmark modules (``w_eval``, ``perf_distributed``, ``recorder``,
``localizer``) and the suite's own ``perf_euler``, ``perf_bus``, ``perf_realtime``,
``perf_floor`` (an agent's and the coordinator's CPU per tick against the Python+Zenoh
floor, issue 20).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import perf_bus
import perf_common
import perf_distributed
import perf_euler
import perf_floor
import perf_realtime
import perf_report
import w_eval

__all__ = ["Plan", "FULL", "QUICK", "run_suite", "main"]


@dataclass(frozen=True)
class Plan:
    """How much of each figure to measure (``--quick`` is a smaller one)."""

    w_sizes: tuple[int, ...] = (10, 100, 1000)
    lockstep_sizes: tuple[int, ...] = (4, 10, 20, 50)
    lockstep_ticks: int = 1000
    lockstep_repeats: int = 3
    lockstep_hosted_sizes: tuple[int, ...] = (4, 20)  # every agent in one process
    euler_steps: int = 1000
    latency_seconds: float = 10.0
    latency_repeats: int = 3
    latency_hosted: int = 10  # agents per process in the hosted latency run (all of them)
    rt_sizes: tuple[int, ...] = (10, 20, 30, 50)
    rt_seconds: float = 8.0
    rt_consensus_sizes: tuple[int, ...] = (6, 10, 20)
    rt_grouped_sizes: tuple[int, ...] = (20, 30, 50)
    rt_agents_per_process: int = 5
    rt_hosted_sizes: tuple[int, ...] = (50, 100, 200)  # issue 20: 200 hosted agents
    rt_hosted_processes: int = 2
    recorder_rates: tuple[int, ...] = (10_000, 50_000, 80_000)
    recorder_seconds: float = 3.0
    localizer_repeats: int = 300
    startup_repeats: int = 3
    roundtrip_samples: int = 2000
    floor_sizes: tuple[int, ...] = (10, 20, 50)


FULL = Plan()
QUICK = Plan(
    w_sizes=(10, 100),
    lockstep_sizes=(4, 20),
    lockstep_ticks=300,
    lockstep_repeats=1,
    lockstep_hosted_sizes=(4,),
    euler_steps=200,
    latency_seconds=4.0,
    latency_repeats=1,
    rt_sizes=(10, 20),
    rt_consensus_sizes=(6,),
    rt_grouped_sizes=(20,),
    rt_hosted_sizes=(50,),
    rt_seconds=4.0,
    recorder_rates=(10_000, 50_000),
    recorder_seconds=1.5,
    localizer_repeats=50,
    startup_repeats=1,
    roundtrip_samples=300,
    floor_sizes=(10,),
)


def _lockstep(plan: Plan, tmp: Path, *, hosted: bool = False) -> dict[str, Any]:
    """Lockstep ticks/s at each n (median of repeats) and the CPU of every process per tick;
    ``hosted``: all n agents in ONE agent process (``agent --id 1-n``)."""
    out: dict[str, Any] = {}
    for n in plan.lockstep_hosted_sizes if hosted else plan.lockstep_sizes:
        ticks = (
            plan.lockstep_ticks if n <= 20 else max(150, plan.lockstep_ticks // 6)
        )  # n = 50: ~6 ticks/s
        k = n if hosted else 1
        try:
            runs, loads = perf_common.repeat(
                lambda n=n, t=ticks, k=k: perf_distributed.lockstep_rate(
                    tmp, n, ticks=t, agents_per_process=k
                ),
                plan.lockstep_repeats,
            )
        except RuntimeError as exc:  # one size failing must not lose the others
            out[str(n)] = {"error": str(exc), "ticks": ticks, "load1": [perf_common.load1()]}
            continue
        out[str(n)] = {
            "median": perf_common.median(r["ticks_per_s"] for r in runs),
            "runs": [r["ticks_per_s"] for r in runs],
            "ticks": ticks,
            "agents_per_process": k,
            **{
                key: perf_common.median(r[key] for r in runs)
                for key in (
                    "cpu_ms_per_tick",
                    "cpu_ms_agents",
                    "cpu_ms_coordinator",
                    "cpu_ms_router",
                    "cpu_ceiling_ticks_per_s",
                )
            },
            "load1": loads,
        }
    return out


def _latency(plan: Plan, tmp: Path, *, agents_per_process: int = 1) -> dict[str, Any]:
    runs, loads = perf_common.repeat(
        lambda: perf_distributed.realtime_latency(
            tmp,
            perf_distributed.LATENCY_AGENTS,
            seconds=plan.latency_seconds,
            agents_per_process=agents_per_process,
        ),
        plan.latency_repeats,
    )
    return {
        "p50": perf_common.median(r["p50_ms"] for r in runs),
        "p99": perf_common.median(r["p99_ms"] for r in runs),
        "agents_per_process": agents_per_process,
        "runs": runs,
        "load1": loads,
    }


def _sibling(name: str) -> Any:
    """``benchmarks/<name>.py`` as module ``<name>_bench``: ``recorder`` and ``localizer``
    are also the names of the project's packages, which a plain import would shadow."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"{name}_bench", perf_common.HERE / f"{name}.py")
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot load benchmarks/{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[f"{name}_bench"] = module
    spec.loader.exec_module(module)
    return module


def _recorder(plan: Plan, tmp: Path) -> dict[str, Any]:
    recorder_bench = _sibling("recorder")
    results = []
    with recorder_bench.ZenohSource(
        fleet=recorder_bench.FLEET, scenario_hash=recorder_bench.SCENARIO_HASH
    ) as src:
        for rate in plan.recorder_rates:
            res = recorder_bench.measure(
                src, rate, seconds=plan.recorder_seconds, agents=10, workdir=tmp
            )
            results.append({**asdict(res), "load1": perf_common.load1()})
    best = max(
        (r for r in results if r["zero_loss"]), key=lambda r: r["achieved_rate"], default=None
    )
    return {
        "zero_loss_msgs_per_s": 0.0 if best is None else best["achieved_rate"],
        "offered_rate": None if best is None else best["rate"],
        "baseline_msgs_per_s": None if best is None else best["baseline_rate"],
        "runs": results,
    }


def _localizer(plan: Plan) -> dict[str, Any]:
    rows = _sibling("localizer").measure(repeats=plan.localizer_repeats)
    return {
        "ms": {
            str(r["sensors"]): float(r["median_us"]) / 1e3
            for r in rows
            if r["case"] == "ml_estimate"
        },
        "rows": rows,
        "load1": perf_common.load1(),
    }


def _w_eval(plan: Plan) -> dict[str, Any]:
    rows = [w_eval.measure(n) for n in plan.w_sizes]
    return {
        "ms": {str(r["n"]): {"sparse": r["sparse_ms"], "dense": r["dense_ms"]} for r in rows},
        "rows": rows,
        "load1": perf_common.load1(),
    }


def _floor(plan: Plan, tmp: Path) -> dict[str, Any]:
    """perf_floor.measure at each n (lockstep): agent and coordinator against their floors."""
    return {str(n): perf_floor.measure(tmp, n, mode="lockstep") for n in plan.floor_sizes}


def _sections(plan: Plan, tmp: Path) -> dict[str, Callable[[], Any]]:
    return {
        "w_eval": lambda: _w_eval(plan),
        "euler": lambda: {
            "steps_per_s": perf_euler.measure(steps=plan.euler_steps),
            "load1": perf_common.load1(),
        },
        "lockstep": lambda: _lockstep(plan, tmp),
        "lockstep_hosted": lambda: _lockstep(plan, tmp, hosted=True),
        "latency": lambda: _latency(plan, tmp),
        "latency_hosted": lambda: _latency(plan, tmp, agents_per_process=plan.latency_hosted),
        "roundtrip": lambda: {
            **perf_bus.zenoh_roundtrip(samples=plan.roundtrip_samples),
            "load1": perf_common.load1(),
        },
        "floor": lambda: _floor(plan, tmp),
        "realtime20": lambda: perf_realtime.max_agents(plan.rt_sizes, seconds=plan.rt_seconds),
        "realtime20_consensus": lambda: perf_realtime.max_agents(
            plan.rt_consensus_sizes, seconds=plan.rt_seconds, coordination="consensus"
        ),
        "realtime20_grouped": lambda: perf_realtime.max_agents(
            plan.rt_grouped_sizes,
            seconds=plan.rt_seconds,
            agents_per_process=plan.rt_agents_per_process,
        ),
        "realtime20_hosted": lambda: perf_realtime.max_agents(
            plan.rt_hosted_sizes, seconds=plan.rt_seconds, processes=plan.rt_hosted_processes
        ),
        "recorder": lambda: _recorder(plan, tmp),
        "localizer": lambda: _localizer(plan),
        "bare_rss": lambda: {"mb": perf_bus.bare_zenoh_rss_mb(), "load1": perf_common.load1()},
        "startup": lambda: {
            **perf_bus.startup_s(repeats=plan.startup_repeats),
            "load1": perf_common.load1(),
        },
    }


def run_suite(plan: Plan, *, log: Callable[[str], None]) -> dict[str, Any]:
    """Every section (a failing one is recorded under ``errors``, the rest still run)."""
    details: dict[str, Any] = {}
    errors: dict[str, str] = {}
    seconds: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="shapeform-perf-") as tmp:
        for name, fn in _sections(plan, Path(tmp)).items():
            log(f"{name} (load {perf_common.load1()}) ...")
            t0 = time.perf_counter()
            try:
                details[name] = fn()
            except Exception as exc:  # a section failing must not lose the others
                errors[name] = f"{type(exc).__name__}: {exc}"
                log(traceback.format_exc())
            seconds[name] = round(time.perf_counter() - t0, 1)
            log(f"{name}: {seconds[name]} s")
    return {"details": details, "errors": errors, "section_seconds": seconds}


def _figures(details: dict[str, Any]) -> dict[str, Any]:
    """The issue's JSON keys from the sections' details (None when a section failed)."""

    def get(section: str, fn: Callable[[Any], Any]) -> Any:
        return fn(details[section]) if section in details else None

    rt = details.get("realtime20", {}).get("runs", [])
    # the goal holds at every n measured: judged on the largest agent RSS of any n (the
    # smallest n alone passed 55.8 MB while n = 30 measured 76.3 MB against 60 MB)
    rss = {r["agents"]: r["agent_rss_mb"] for r in rt if perf_report.finite(r.get("agent_rss_mb"))}
    worst_n = max(rss, key=lambda n: rss[n], default=None)
    return {
        "w_eval_ms": get("w_eval", lambda d: d["ms"]),
        "lockstep_ticks_per_s": get(
            "lockstep", lambda d: {n: v["median"] for n, v in d.items() if "median" in v}
        ),
        "lockstep_hosted_ticks_per_s": get(
            "lockstep_hosted", lambda d: {n: v["median"] for n, v in d.items() if "median" in v}
        ),
        "euler_steps_per_s": get("euler", lambda d: d["steps_per_s"]),
        "realtime_latency_ms": get("latency", lambda d: {"p50": d["p50"], "p99": d["p99"]}),
        "realtime_latency_hosted_ms": get(
            "latency_hosted", lambda d: {"p50": d["p50"], "p99": d["p99"]}
        ),
        "realtime_max_agents_20hz": get("realtime20", lambda d: d["max_agents"]),
        "realtime_max_agents_20hz_1pct": get("realtime20", perf_report.max_agents_1pct),
        "realtime_max_agents_20hz_consensus": get(
            "realtime20_consensus", lambda d: d["max_agents"]
        ),
        "realtime_max_agents_20hz_grouped": get("realtime20_grouped", lambda d: d["max_agents"]),
        "realtime_max_agents_20hz_hosted": get("realtime20_hosted", lambda d: d["max_agents"]),
        "realtime_max_agents_20hz_hosted_1pct": get(
            "realtime20_hosted", perf_report.max_agents_1pct
        ),
        "agent_over_floor": get(
            "floor", lambda d: {n: v.get("agent_over_floor") for n, v in d.items()}
        ),
        "coordinator_over_floor": get(
            "floor", lambda d: {n: v.get("coordinator_over_floor") for n, v in d.items()}
        ),
        "recorder_zero_loss_msgs_per_s": get("recorder", lambda d: d["zero_loss_msgs_per_s"]),
        "localizer_ms": get("localizer", lambda d: d["ms"]),
        "agent_rss_mb": None if worst_n is None else rss[worst_n],
        "agent_rss_n": worst_n,
        "agent_rss_by_n": {str(n): mb for n, mb in sorted(rss.items())},
        "startup_s": get("startup", lambda d: d["median"]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (about 2 minutes)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--write",
        dest="write",
        action="store_true",
        default=None,
        help="rewrite docs/PERFORMANCE.md (the default, except with --quick)",
    )
    parser.add_argument(
        "--no-write", dest="write", action="store_false", help="do not rewrite docs/PERFORMANCE.md"
    )
    parser.add_argument(
        "--out", type=Path, default=perf_common.HERE.parent / "docs" / "PERFORMANCE.md"
    )
    parser.add_argument("--save", type=Path, help="the result JSON (default runs/bench-*.json)")
    parser.add_argument(
        "--report-from", type=Path, help="rewrite the page from a saved result; measure nothing"
    )
    args = parser.parse_args(argv)
    if args.report_from is not None:
        return _report_from(args.report_from, args.out)
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    t0 = time.perf_counter()
    suite = run_suite(
        QUICK if args.quick else FULL, log=lambda line: print(line, file=sys.stderr, flush=True)
    )
    result = {
        **_figures(suite["details"]),
        "errors": suite["errors"],
        "meta": {
            "started": started,
            "quick": args.quick,
            "seconds": round(time.perf_counter() - t0, 1),
            "section_seconds": suite["section_seconds"],
            "cpus": perf_common.psutil.cpu_count(),
            "python": platform.python_version(),
            "load1_end": perf_common.load1(),
        },
        "details": suite["details"],
    }
    result["goals"] = perf_report.verdicts(result)
    save = args.save or (
        perf_common.HERE.parent / "runs" / f"bench-{started[:19].replace(' ', 'T')}.json"
    )
    saved = True
    try:  # a failed save must not lose the run's page and table
        save.parent.mkdir(parents=True, exist_ok=True)
        save.write_text(json.dumps(result, default=str) + "\n", encoding="utf-8")
        print(f"result saved to {save}", file=sys.stderr)
    except OSError as exc:
        saved = False
        print(f"error: --save {save}: {exc}", file=sys.stderr)
    if (
        args.write if args.write is not None else not args.quick
    ):  # a quick run keeps the full run's page
        perf_report.write(args.out, result)
    if args.json:
        print(json.dumps(result, default=str))
    else:
        print(perf_report.table(result))
    return 1 if suite["errors"] or not saved else 0


def _report_from(path: Path, out: Path) -> int:
    """``--report-from``: the page and the table of a saved result, its verdicts re-judged."""
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(result, dict) or "meta" not in result or "details" not in result:
            raise ValueError("no bench result (keys meta, details)")
    except (OSError, ValueError) as exc:
        print(f"error: --report-from {path}: {exc}", file=sys.stderr)
        return 2
    result["goals"] = perf_report.verdicts(result)
    perf_report.write(out, result)
    print(perf_report.table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
