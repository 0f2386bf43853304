"""Time the distributed runtime on a real router (processes on localhost).

* Lockstep tick rate (no sleeping anywhere: every wait ends on a message) for n = 4, 10, 20
  agent processes on generated Henneberg scenarios, with the CPU every process of the run
  spent per tick and the rate that CPU allows on this machine's cores. Goal (issue 20):
  n = 4 at >= 1000 ticks/s.
* Realtime latency at 50 Hz with n = 10: from the State(k) an agent publishes (its header
  ``t_ns``) to the receipt of that agent's Command(k) by this benchmark's subscriber;
  p50 and p99. Goal: p99 <= 5 ms.

Usage: ``.venv/bin/python benchmarks/perf_distributed.py [--ticks N] [--seconds S] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import perf_common
import zenoh
from shapeform.formation import henneberg_graph
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

__all__ = [
    "GOAL_TICKS_PER_S_N4",
    "GOAL_P99_MS",
    "write_scenario",
    "lockstep_rate",
    "realtime_latency",
    "main",
]

GOAL_TICKS_PER_S_N4 = 1000.0  # issue 20 (500 before it)
GOAL_P99_MS = 5.0
SIZES = (4, 10, 20)
LATENCY_AGENTS = 10
RATE_HZ = 50
SEED = 2024
WARMUP_TICKS = 20


def write_scenario(
    directory: Path, n: int, *, duration: float, mode: str, seed: int = SEED
) -> Path:
    """A Henneberg scenario: shape = random points in a 4 m square, initial = shape + noise."""
    rng = np.random.default_rng(seed + n)
    edges = henneberg_graph(n, rng)
    shape = rng.uniform(-2.0, 2.0, (n, 2))
    initial = shape * 1.3 + rng.normal(0.0, 0.4, (n, 2))
    path = directory / f"bench-{mode}-{n}.toml"
    path.write_text(
        f'name = "bench-{mode}-{n}"\n[formation]\nagents = {n}\n'
        f"edges = {[[a + 1, b + 1] for a, b in edges]}\n"
        f"shape_points = {shape.tolist()}\ninitial = {initial.tolist()}\n"
        f'[control]\nscale = "varying"\nrate_hz = {RATE_HZ}\nmax_speed = 50.0\n'
        f"duration = {duration}\n"
        f'[bus]\nmode = "{mode}"\n',
        encoding="utf-8",
    )
    return path


def _free_endpoint() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def _start(
    procs: list[subprocess.Popen[bytes]],
    scenario: Path,
    endpoint: str,
    n: int,
    *,
    coordinator: bool = True,
    agents_per_process: int = 1,
) -> None:
    """The coordinator (unless ``coordinator=False``: consensus mode) and n agents, one
    process per agent or ``agents_per_process`` agents per process (``--id 1-K``, one Zenoh
    session each; issue 20)."""
    cmd = [sys.executable, "-m", "shapeform"]
    quiet: dict[str, Any] = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    bus = ["--connect", endpoint]
    if coordinator:
        procs.append(subprocess.Popen([*cmd, "coordinator", str(scenario), *bus], **quiet))
    k = max(1, agents_per_process)
    for first in range(1, n + 1, k):
        last = min(first + k - 1, n)
        ids = str(first) if last == first else f"{first}-{last}"
        procs.append(subprocess.Popen([*cmd, "agent", str(scenario), "--id", ids, *bus], **quiet))


class _Header(msgspec.Struct):
    tick: int
    t_ns: int


_HEADER = msgspec.json.Decoder(_Header)


@contextmanager
def _router(procs: list[subprocess.Popen[bytes]]) -> Iterator[str]:
    endpoint = _free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "shapeform", "router", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    procs.append(router)
    if router.stdout is None or not router.stdout.readline().startswith(b"router listening"):
        raise RuntimeError("the router did not come up")
    yield endpoint


@contextmanager
def _processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGKILL)
                p.wait()


def _wait_progress(
    done: threading.Event, seen: dict[int, int], *, what: str, stall_s: float = 60.0
) -> None:
    """Wait for ``done`` while ticks keep arriving in ``seen``: a slow run is measured, not
    failed (n = 50 runs at a few ticks/s on 2 cores); only a run that stalls for
    ``stall_s`` (start-up included) raises."""
    count, last = -1, time.monotonic()
    while not done.wait(1.0):
        if len(seen) != count:
            count, last = len(seen), time.monotonic()
        elif time.monotonic() - last > stall_s:
            raise RuntimeError(f"{what} stalled: no new tick for {stall_s:.0f} s ({count} seen)")


def lockstep_rate(
    directory: Path, n: int, *, ticks: int, agents_per_process: int = 1
) -> dict[str, Any]:
    """Ticks per second of a lockstep run of ``ticks`` ticks, from the Gains' send times;
    and the CPU every process of the run (router, coordinator, agents) spent per tick
    between the same two Gains, with the tick rate that CPU allows on this machine's
    cores (``cpu_ceiling_ticks_per_s``: the run is CPU-bound when it comes near it)."""
    scenario = write_scenario(directory, n, duration=ticks / RATE_HZ, mode="lockstep")
    sent: dict[int, int] = {}
    done = threading.Event()
    first, last = WARMUP_TICKS, ticks - 1
    pids: list[int] = []
    cpu: dict[int, dict[int, float]] = {}

    def on_gains(sample: zenoh.Sample) -> None:
        head = _HEADER.decode(sample.payload.to_bytes())
        if head.tick not in sent:
            sent[head.tick] = head.t_ns
            if head.tick in (first, last):
                cpu[head.tick] = perf_common.cpu_seconds(pids)
        if head.tick >= last:
            done.set()

    with (
        _processes() as procs,
        _router(procs) as endpoint,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        session.declare_subscriber(f"shapeform/bench-lockstep-{n}/coordinator/gains", on_gains)
        _start(procs, scenario, endpoint, n, agents_per_process=agents_per_process)
        pids.extend(p.pid for p in procs)
        _wait_progress(done, sent, what=f"n={n}: lockstep run")
    seconds = (sent[last] - sent[first]) / 1e9
    per_tick = {
        p: 1e3 * (cpu[last][p] - cpu[first][p]) / (last - first)
        for p in cpu[last]
        if p in cpu[first]
    }
    router, coordinator, agents = pids[0], pids[1], pids[2:]  # the order _start made them
    cpu_ms = sum(per_tick.values())
    return {
        "agents": n,
        "agents_per_process": agents_per_process,
        "ticks": last - first,
        "seconds": seconds,
        "ticks_per_s": (last - first) / seconds,
        "cpu_ms_per_tick": cpu_ms,
        "cpu_ms_router": per_tick.get(router, math.nan),
        "cpu_ms_coordinator": per_tick.get(coordinator, math.nan),
        "cpu_ms_agents": sum(per_tick.get(p, math.nan) for p in agents),
        "cpu_ceiling_ticks_per_s": 1e3 * (os.cpu_count() or 1) / cpu_ms,
    }


class LatencyRecorder:
    """State(k) publish -> Command(k) receipt per (agent, tick), from a client session; and
    where a tick's time goes (:meth:`chain_ms`), from the senders' stamps of State, Gains
    and Command (one machine, one clock)."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self.published: dict[tuple[int, int], int] = {}
        self.received: dict[tuple[int, int], int] = {}
        self.commanded: dict[tuple[int, int], int] = {}  # the Command's own stamp
        self.gains: dict[int, int] = {}
        self._lock = threading.Lock()
        session.declare_subscriber(f"shapeform/{fleet}/agent/*/state", self._on_sample)
        session.declare_subscriber(f"shapeform/{fleet}/agent/*/cmd", self._on_sample)
        session.declare_subscriber(f"shapeform/{fleet}/coordinator/gains", self._on_gains)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        key = str(sample.key_expr).split("/")
        head = _HEADER.decode(sample.payload.to_bytes())
        with self._lock:
            if key[-1] == "state":
                self.published.setdefault((int(key[-2]), head.tick), head.t_ns)
            else:
                self.received.setdefault((int(key[-2]), head.tick), now)
                self.commanded.setdefault((int(key[-2]), head.tick), head.t_ns)

    def _on_gains(self, sample: zenoh.Sample) -> None:
        head = _HEADER.decode(sample.payload.to_bytes())
        with self._lock:
            self.gains.setdefault(head.tick, head.t_ns)

    def latencies_ms(self, warmup_ticks: int) -> np.ndarray:
        """Every pair's latency in ms after ``warmup_ticks``; RuntimeError if there is none."""
        with self._lock:
            lat = [
                (self.received[k] - self.published[k]) / 1e6
                for k in self.received
                if k in self.published and k[1] >= warmup_ticks
            ]
        if not lat:
            raise RuntimeError("no State/Command pairs observed")
        return np.array(lat)

    def chain_ms(self, warmup_ticks: int, n: int) -> dict[str, Any]:
        """p50 / p99 over the complete ticks after ``warmup_ticks`` (all n States and
        Commands and the Gains seen) of the tick's three stretches: the first State to the
        last (every agent publishing), the last State to the Gains (the coordinator) and
        the Gains to the last Command (the agents' steps)."""
        states: dict[int, list[int]] = {}
        cmds: dict[int, list[int]] = {}
        with self._lock:
            for (_, tick), t in self.published.items():
                states.setdefault(tick, []).append(t)
            for (_, tick), t in self.commanded.items():
                cmds.setdefault(tick, []).append(t)
            gains = dict(self.gains)
        rows = [
            (
                max(states[k]) - min(states[k]),
                gains[k] - max(states[k]),
                max(cmds[k]) - gains[k],
            )
            for k in sorted(gains)
            if k >= warmup_ticks and len(states.get(k, ())) == n and len(cmds.get(k, ())) == n
        ]
        if not rows:
            return {}
        arr = np.array(rows) / 1e6
        names = ("states_spread", "last_state_to_gains", "gains_to_last_command")
        out: dict[str, Any] = {"ticks": len(rows)}
        for name, col in zip(names, arr.T, strict=True):
            out[name] = {"p50": float(np.percentile(col, 50)), "p99": float(np.percentile(col, 99))}
        return out


def realtime_latency(
    directory: Path, n: int, *, seconds: float, agents_per_process: int = 1
) -> dict[str, Any]:
    """p50/p99 of State(k) publish -> Command(k) receipt, per agent and tick, at 50 Hz
    (``agents_per_process`` agents hosted by each agent process)."""
    scenario = write_scenario(directory, n, duration=seconds, mode="realtime")
    with (
        _processes() as procs,
        _router(procs) as endpoint,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        recorder = LatencyRecorder(session, f"bench-realtime-{n}")
        _start(procs, scenario, endpoint, n, agents_per_process=agents_per_process)
        procs[1].wait(timeout=seconds + 90)  # the coordinator ends with the run
    arr = recorder.latencies_ms(WARMUP_TICKS)
    return {
        "agents": n,
        "agents_per_process": agents_per_process,
        "rate_hz": RATE_HZ,
        "samples": int(arr.size),
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "max_ms": float(arr.max()),
        "chain_ms": recorder.chain_ms(WARMUP_TICKS, n),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--ticks", type=int, default=1000, help="lockstep ticks per size (default 1000)"
    )
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="realtime run length (default 10 s)"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        rates = [lockstep_rate(Path(tmp), n, ticks=args.ticks) for n in SIZES]
        latency = realtime_latency(Path(tmp), LATENCY_AGENTS, seconds=args.seconds)
    result = {
        "lockstep": rates,
        "realtime": latency,
        "cpus": os.cpu_count(),
        "load_avg_1min": [
            load_before,
            os.getloadavg()[0],
        ],  # the machine may be shared: read with these
        "goals": {"lockstep_n4_ticks_per_s": GOAL_TICKS_PER_S_N4, "realtime_p99_ms": GOAL_P99_MS},
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print("lockstep tick rate (no sleeping)")
    for r in rates:
        print(
            f"  n = {r['agents']:>2}: {r['ticks_per_s']:8.1f} ticks/s "
            f"({r['ticks']} ticks in {r['seconds']:.2f} s)"
        )
    print(
        f"realtime latency State -> Command, {latency['agents']} agents at {latency['rate_hz']} Hz "
        f"({latency['samples']} samples)"
    )
    print(
        f"  p50 {latency['p50_ms']:.2f} ms, p99 {latency['p99_ms']:.2f} ms, "
        f"max {latency['max_ms']:.2f} ms"
    )
    print(f"goals: n=4 >= {GOAL_TICKS_PER_S_N4:.0f} ticks/s; p99 <= {GOAL_P99_MS:.0f} ms")
    print(
        f"{result['cpus']} CPUs, 1-min load average {load_before:.1f} before, "
        f"{os.getloadavg()[0]:.1f} after"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
