"""Realtime capacity at 20 Hz: the largest n with zero missed ticks, and what each process costs.

For each n: a Henneberg scenario (``benchmarks/runtime.write_scenario``, rate 20 Hz,
realtime), a router, the coordinator and n agent processes (``perf_distributed._start``), and a
client in this process that records every ``State`` and ``Gains``. A tick counts as
*missed* when, after the first ``WARMUP_TICKS``, some agent published no State for it (it
overran and skipped ahead) or the coordinator's Gains for it name agents whose State came
after its deadline (``missing``). Midway through the run the suite samples every child's
CPU time twice (psutil) — cores used by the agents, the coordinator and the router — and
the agents' RSS.

``--coordination consensus`` (issue 17) runs the same scenarios with no coordinator: a tick
is missed when some agent published no State for it, or some agent's Command for it is
missing or a HOLD. Every run also reports that Command criterion (``command_missed_ticks``),
so both modes are compared on the same rule.

``--agents-per-process K`` (issue 20) hosts K agents in each agent process (``shapeform
agent --id 1-K``: one Zenoh session, one thread per agent), the layout of ``up
--agents-per-process``; CPU per agent tick is then the agent processes' CPU over n agents,
and the RSS is that of one agent process (holding K agents).

Usage: ``.venv/bin/python benchmarks/perf_realtime.py [--sizes 10,20,30,50] [--seconds 8]
[--coordination coordinator|consensus] [--agents-per-process K]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import perf_common
import zenoh
from perf_distributed import _HEADER, _processes, _router, _start, write_scenario
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

__all__ = ["RATE_HZ", "SIZES", "WARMUP_TICKS", "run_once", "max_agents", "main"]

RATE_HZ = 20
SIZES = (10, 20, 30, 50)
WARMUP_TICKS = 5


class _Gains(msgspec.Struct):
    tick: int
    missing: list[int]


_GAINS = msgspec.json.Decoder(_Gains)


class _Command(msgspec.Struct):
    tick: int
    hold: bool


_COMMAND = msgspec.json.Decoder(_Command)


def _scenario(directory: Path, n: int, seconds: float, coordination: str) -> Path:
    path = write_scenario(directory, n, duration=seconds, mode="realtime")
    text = path.read_text(encoding="utf-8").replace("rate_hz = 50\n", f"rate_hz = {RATE_HZ}\n")
    text = text.replace("[control]\n", f'[control]\ncoordination = "{coordination}"\n')
    path.write_text(text, encoding="utf-8")
    return path


def run_once(
    directory: Path,
    n: int,
    *,
    seconds: float,
    coordination: str = "coordinator",
    agents_per_process: int = 1,
) -> dict[str, Any]:
    """One realtime run of ``seconds`` at 20 Hz with n agents (``agents_per_process`` in each
    agent process): missed ticks, CPU, RSS."""
    scenario = _scenario(directory, n, seconds, coordination)
    ticks = int(round(seconds * RATE_HZ))
    states: dict[int, set[int]] = {a: set() for a in range(1, n + 1)}
    moved: dict[int, set[int]] = {a: set() for a in range(1, n + 1)}  # Commands without HOLD
    late: dict[int, int] = {}
    lock = threading.Lock()

    def on_command(sample: zenoh.Sample) -> None:
        c = _COMMAND.decode(sample.payload.to_bytes())
        agent = int(str(sample.key_expr).split("/")[-2])
        if not c.hold:
            with lock:
                moved[agent].add(c.tick)

    def on_state(sample: zenoh.Sample) -> None:
        head = _HEADER.decode(sample.payload.to_bytes())
        agent = int(str(sample.key_expr).split("/")[-2])
        with lock:
            states[agent].add(head.tick)

    def on_gains(sample: zenoh.Sample) -> None:
        g = _GAINS.decode(sample.payload.to_bytes())
        with lock:
            if g.missing:
                late[g.tick] = len(g.missing)

    name = f"bench-realtime-{n}"
    with (
        _processes() as procs,
        _router(procs) as endpoint,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        session.declare_subscriber(f"shapeform/{name}/agent/*/state", on_state)
        session.declare_subscriber(f"shapeform/{name}/coordinator/gains", on_gains)
        session.declare_subscriber(f"shapeform/{name}/agent/*/cmd", on_command)
        consensus = coordination == "consensus"
        _start(
            procs,
            scenario,
            endpoint,
            n,
            coordinator=not consensus,
            agents_per_process=agents_per_process,
        )
        cpu = _sample_cpu(
            procs,
            states,
            lock,
            coordinator=not consensus,
            first_tick=WARMUP_TICKS + 10,
            last_tick=ticks - 10,
        )
        for proc in procs[1:] if consensus else procs[1:2]:  # they end with the run
            proc.wait(timeout=seconds + 120)
    window = range(WARMUP_TICKS, ticks)
    with lock:
        skipped = {k: sum(1 for a in states if k not in states[a]) for k in window}
        unmoved = {k: sum(1 for a in moved if k not in moved[a]) for k in window}
        command_missed = [k for k in window if skipped[k] or unmoved[k]]
        missed_ticks = (
            command_missed if consensus else [k for k in window if skipped[k] or late.get(k)]
        )
        started = all(states.values())
    return {
        "agents": n,
        "agents_per_process": agents_per_process,
        "coordination": coordination,
        "rate_hz": RATE_HZ,
        "ticks": len(window),
        "missed_ticks": len(missed_ticks),
        "command_missed_ticks": len(command_missed),
        "commands_missing_or_held": sum(unmoved.values()),
        "skipped_states": sum(skipped.values()),
        "late_gains": sum(1 for k in window if late.get(k)),
        "all_started": started,
        "load1": perf_common.load1(),
        **cpu,
    }


def _tick_now(states: dict[int, set[int]], lock: threading.Lock) -> int:
    with lock:
        return max((max(s) for s in states.values() if s), default=-1)


def _wait_tick(
    states: dict[int, set[int]], lock: threading.Lock, tick: int, timeout: float
) -> float:
    deadline = time.monotonic() + timeout
    while _tick_now(states, lock) < tick and time.monotonic() < deadline:
        time.sleep(0.02)
    return time.perf_counter()


def _sample_cpu(
    procs: list[Any],
    states: dict[int, set[int]],
    lock: threading.Lock,
    *,
    coordinator: bool,
    first_tick: int,
    last_tick: int,
) -> dict[str, Any]:
    """Cores used by agents / coordinator / router between two ticks, and the agent
    processes' RSS (procs: router, [coordinator], agent processes)."""
    pids = {
        "router": [procs[0].pid],
        "coordinator": [procs[1].pid] if coordinator else [],
        "agents": [p.pid for p in procs[1 + coordinator :]],
    }
    every = [pid for group in pids.values() for pid in group]
    t0 = _wait_tick(states, lock, first_tick, 120)
    c0 = perf_common.cpu_seconds(every)
    t1 = _wait_tick(states, lock, max(first_tick + 1, last_tick), 120)
    c1 = perf_common.cpu_seconds(every)
    rss = perf_common.rss_mb(pids["agents"])
    wall = max(t1 - t0, 1e-9)

    def cores(group: str) -> float:
        return sum(c1[p] - c0[p] for p in pids[group] if p in c0 and p in c1) / wall

    n = len(states)  # agents, however many processes host them
    return {
        "cores": {g: round(cores(g), 3) for g in pids},
        "cpu_ms_per_agent_tick": 1e3 * cores("agents") / max(n, 1) / RATE_HZ,
        "cpu_ms_coordinator_tick": 1e3 * cores("coordinator") / RATE_HZ,
        "agent_rss_mb": perf_common.median(rss.values()) if rss else float("nan"),
    }


def max_agents(
    sizes: tuple[int, ...] = SIZES,
    *,
    seconds: float = 8.0,
    coordination: str = "coordinator",
    agents_per_process: int = 1,
    processes: int | None = None,
) -> dict[str, Any]:
    """Every size's run and the largest n with zero missed ticks (0 when none).
    ``processes``: instead of ``agents_per_process``, the fleet in that many agent
    processes (n / processes agents each, rounded up)."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="shapeform-rt20-") as tmp:
        for n in sizes:
            k = agents_per_process if processes is None else -(-n // processes)
            runs.append(
                run_once(
                    Path(tmp),
                    n,
                    seconds=seconds,
                    coordination=coordination,
                    agents_per_process=k,
                )
            )
    ok = [r["agents"] for r in runs if r["missed_ticks"] == 0 and r["all_started"]]
    return {"max_agents": max(ok, default=0), "runs": runs}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument(
        "--coordination", choices=("coordinator", "consensus"), default="coordinator"
    )
    parser.add_argument(
        "--agents-per-process",
        dest="agents_per_process",
        type=int,
        default=1,
        metavar="K",
        help="agents hosted by each agent process (default 1: one process per agent)",
    )
    parser.add_argument(
        "--processes",
        type=int,
        default=None,
        metavar="P",
        help="instead of K: the fleet in P agent processes (n / P agents each)",
    )
    args = parser.parse_args(argv)
    if args.agents_per_process < 1:
        parser.error("--agents-per-process must be >= 1")
    if args.processes is not None and args.processes < 1:
        parser.error("--processes must be >= 1")
    sizes = tuple(int(s) for s in args.sizes.split(","))
    result = max_agents(
        sizes,
        seconds=args.seconds,
        coordination=args.coordination,
        agents_per_process=args.agents_per_process,
        processes=args.processes,
    )
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
