"""CPU of one agent's lockstep tick in its own Python code, without the bus.

What an agent process does per lockstep tick, minus zenoh and the kernel: decode and
validate its ``G_tri`` neighbours' States and the Gains (``Receiver`` -> ``Inbox`` ->
``AgentRun._on_state`` / ``_on_gains``), publish its State (stamp, encode), the lockstep
wait (inputs already in), the law (``AgentCore.velocity``), publish its Command, move the
kinematic vehicle, prune, the periodic Status. The session is a stand-in whose publishers
only count (FAKE: no router, no other process), so the figure is the agent's own share of
the ~0.65 ms of CPU per tick that docs/RUNTIME.md measures with the real bus
(``time.process_time``; the least of ``--repeat`` passes is the figure, since a busy machine
only adds). The messages are made before timing.

``--coordinator`` measures the coordinator's lockstep tick the same way: n States in
(``Receiver`` -> ``Inbox`` -> ``CoordinatorRun._on_state``, with the snapshot store), the
weights (``CoordinatorCore.gains_fields``), Gains out, prune.

``--instructions`` counts instructions instead of CPU time, which no other process on the
machine changes: the same pass runs twice under ``valgrind --tool=cachegrind`` (every
process instruction, the interpreter's included), once only preparing the messages and
once also running the ticks; the difference divided by the ticks is the figure
(``PYTHONHASHSEED=0`` and one OpenBLAS thread in both: idle pool threads spin, and the
count would be theirs).

Usage: ``.venv/bin/python benchmarks/agent_tick.py [SCENARIO] [--ticks N] [--repeat R]
[--coordinator] [--instructions]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import perf_common
import zenoh
from shapeform.agent.process import AgentConfig
from shapeform.agent.run import AgentRun
from shapeform.coordinator.core import CoordinatorCore
from shapeform.coordinator.process import CoordinatorConfig
from shapeform.coordinator.run import CoordinatorRun
from shapeform.protocols.codec import Stamper, encode
from shapeform.protocols.keys import agent_sender, gains_key, state_key
from shapeform.protocols.messages import Gains, State
from shapeform.runtime.bus import Receiver
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario, load_scenario
from shapeform.scenario.law import law_for

__all__ = ["FakeSession", "tick_cpu_us", "coordinator_tick_cpu_us", "instructions_per_tick", "main"]


class _Declared:
    def undeclare(self) -> None:
        return None


class _Publisher(_Declared):
    def put(self, payload: bytes) -> None:
        return None


class FakeSession:
    """FAKE zenoh session: declarations that do nothing, publishers that drop."""

    def declare_subscriber(self, *_a: Any, **_k: Any) -> _Declared:
        return _Declared()

    def declare_publisher(self, *_a: Any, **_k: Any) -> _Publisher:
        return _Publisher()

    def declare_queryable(self, *_a: Any, **_k: Any) -> _Declared:
        return _Declared()

    def liveliness(self) -> FakeSession:
        return self

    def declare_token(self, *_a: Any, **_k: Any) -> _Declared:
        return _Declared()

    def get(self, *_a: Any, **_k: Any) -> list[Any]:
        return []


class _Sample:
    kind = zenoh.SampleKind.PUT

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self._payload = payload
        self.payload = self

    def to_bytes(self) -> bytes:
        return self._payload


def _messages(sc: Scenario, run: AgentRun, ticks: int) -> list[list[_Sample]]:
    """Every tick's neighbour States (at the initial positions) and Gains, encoded."""
    fleet = run.fleet
    fields = CoordinatorCore(law_for(sc)).gains_fields(sc.initial)
    coordinator = Stamper("coordinator", sc.hash)
    stampers = {j: Stamper(agent_sender(j), sc.hash) for j in run.core.neighbours}
    out = []
    for k in range(ticks):
        samples = []
        for j, stamper in stampers.items():
            key = state_key(fleet, j)
            x, y = (float(c) for c in sc.initial[j - 1])
            msg = stamper.make(
                State, key=key, tick=k, agent=j, x=x, y=y, vx=0.0, vy=0.0, hold=False
            )
            samples.append(_Sample(key, encode(msg)))
        key = gains_key(fleet)
        msg = coordinator.make(Gains, key=key, tick=k, hold=False, missing=[], **fields)
        samples.append(_Sample(key, encode(msg)))
        out.append(samples)
    return out


def tick_cpu_us(scenario: str, *, ticks: int, agent: int = 1, prepare_only: bool = False) -> float:
    """One pass: CPU µs per tick of agent ``agent`` over ``ticks`` lockstep ticks."""
    sc = load_scenario(scenario, overrides={"duration": ticks / 50, "rate_hz": 50})
    cfg = AgentConfig(scenario=sc, agent=agent, bus=BusConfig(), fleet=sc.name)
    run = AgentRun(cfg, FakeSession())  # type: ignore[arg-type]  # the FAKE session
    run.resume_from(None)
    prepared = _messages(sc, run, ticks)
    if prepare_only:
        return 0.0
    on_state, on_gains = Receiver(run.inbox, run._on_state), Receiver(run.inbox, run._on_gains)
    gains = gains_key(run.fleet)
    gc.collect()  # what earlier passes left, not this pass's own garbage
    started = time.process_time()
    for k, samples in enumerate(prepared):
        for sample in samples:
            (on_gains if sample.key_expr == gains else on_state)(sample)  # type: ignore[arg-type]
        run.tick = k
        run.publish_state(k)
        inputs = run.await_lockstep(k)
        if inputs is None:
            raise RuntimeError(f"tick {k}: the inputs were not complete")
        run.step(k, inputs)
        run.maybe_status()
    used = time.process_time() - started
    if run.inbox.counts():
        raise RuntimeError(f"the agent refused some of the messages: {run.inbox.counts()}")
    return 1e6 * used / ticks


def _states(sc: Scenario, ticks: int, fleet: str) -> list[list[_Sample]]:
    """Every agent's State of every tick (at the initial positions), encoded."""
    stampers = {j: Stamper(agent_sender(j), sc.hash) for j in range(1, sc.n + 1)}
    out = []
    for k in range(ticks):
        samples = []
        for j, stamper in stampers.items():
            key = state_key(fleet, j)
            x, y = (float(c) for c in sc.initial[j - 1])
            msg = stamper.make(
                State, key=key, tick=k, agent=j, x=x, y=y, vx=0.0, vy=0.0, hold=False
            )
            samples.append(_Sample(key, encode(msg)))
        out.append(samples)
    return out


def coordinator_tick_cpu_us(scenario: str, *, ticks: int, prepare_only: bool = False) -> float:
    """One pass: CPU µs per lockstep tick of the coordinator (the body of its ``lockstep``)."""
    sc = load_scenario(scenario, overrides={"duration": ticks / 50, "rate_hz": 50})
    cfg = CoordinatorConfig(scenario=sc, bus=BusConfig(), fleet=sc.name)
    run = CoordinatorRun(cfg, law_for(sc), FakeSession())  # type: ignore[arg-type]  # FAKE
    run._advice = object()  # type: ignore[assignment]  # no start-up advice thread here
    prepared = _states(sc, ticks, run.fleet)
    if prepare_only:
        return 0.0
    on_state = Receiver(run.inbox, run._on_state)
    gc.collect()
    started = time.process_time()
    for k, samples in enumerate(prepared):
        for sample in samples:
            on_state(sample)  # type: ignore[arg-type]
        found = run.await_lockstep(k)
        if found is None or found[0] != k:
            raise RuntimeError(f"tick {k}: the states were not complete")
        run.tick = k
        run.publish_gains(k, found[1], missing=[], hold=None)
        with run.cond:
            run.core.prune(k)
        run.maybe_status()
    used = time.process_time() - started
    if run.inbox.counts():
        raise RuntimeError(f"the coordinator refused some of the messages: {run.inbox.counts()}")
    return 1e6 * used / ticks


_IREFS = re.compile(rb"I\s+refs:\s+([\d,]+)")


def _irefs(argv: list[str]) -> int:
    """Instructions executed by ``python benchmarks/agent_tick.py ARGV`` under cachegrind."""
    with tempfile.TemporaryDirectory(prefix="shapeform-ir-") as tmp:
        out = subprocess.run(
            [
                "valgrind",
                "--tool=cachegrind",
                "--cache-sim=no",
                f"--cachegrind-out-file={Path(tmp) / 'out'}",
                sys.executable,
                str(Path(__file__).resolve()),
                *argv,
            ],
            capture_output=True,
            env={**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"},
            check=True,
        )
    found = _IREFS.search(out.stderr)
    if found is None:
        raise RuntimeError(f"no instruction count from valgrind: {out.stderr[-400:]!r}")
    return int(found.group(1).replace(b",", b""))


def instructions_per_tick(scenario: str, *, ticks: int, coordinator: bool = False) -> float:
    """Instructions per tick: (a pass with the ticks - a pass that only prepares) / ticks."""
    base = [scenario, "--ticks", str(ticks), "--repeat", "1", "--json-only"]
    if coordinator:
        base.append("--coordinator")
    full = _irefs(base)
    prep = _irefs([*base, "--prepare-only"])
    return (full - prep) / ticks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="hexagon-6")
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--coordinator", action="store_true", help="the coordinator's tick")
    parser.add_argument("--instructions", action="store_true", help="count instructions")
    parser.add_argument("--prepare-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    who = "coordinator" if args.coordinator else "agent"
    if args.instructions:
        per_tick = instructions_per_tick(
            args.scenario, ticks=args.ticks, coordinator=args.coordinator
        )
        print(
            json.dumps(
                {
                    "scenario": args.scenario,
                    "ticks": args.ticks,
                    f"{who}_instructions_per_tick": round(per_tick),
                }
            )
        )
        return 0
    fn = coordinator_tick_cpu_us if args.coordinator else tick_cpu_us
    runs, loads = perf_common.repeat(
        lambda: fn(args.scenario, ticks=args.ticks, prepare_only=args.prepare_only), args.repeat
    )
    if args.json_only:
        return 0
    result = {
        "scenario": args.scenario,
        "ticks": args.ticks,
        # the least is the figure: a busy machine (the other hyperthread, caches) only adds
        f"{who}_tick_cpu_us": round(min(runs), 1),
        "median_us": round(statistics.median(runs), 1),
        "runs_us": [round(r, 1) for r in runs],
        "load1": loads,
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
