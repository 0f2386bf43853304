"""An agent's and the coordinator's CPU per tick against the Python+Zenoh floor, same run.

The floor (issue 20): a bare Python process with one Zenoh session (the agents' own
session configuration: client of the same router) that subscribes to **exactly the keys
an agent subscribes to** (its ``G_tri`` neighbours' States and the Gains), so that it
receives the same messages at the same moments, msgspec-decodes each into a plain struct
(every field, no checks), counts them per tick, notifies one ``threading.Condition`` when a
tick is complete, and then publishes a State and a Command of the agent's sizes (express,
congestion control BLOCK, as the agents). A second floor shadows the coordinator: every
agent's State in, one notify per complete tick, one Gains payload of the same length out.
Nobody subscribes to what the floors publish (``shapeform/<fleet>/floor/...``), as the
agents' States go to a handful of subscribers: the send side costs the same one write to
the router.

Both floors run **in the same run** as the agents: router, coordinator, n agents
(``benchmarks/perf_distributed.py``), the two floors, and an observer session in this process.
Between two ticks of agent 1 (after a warm-up), the CPU time of every process (user +
system, all threads: the sum of ``/proc/<pid>/task/*/schedstat``, in ns) is sampled twice;
the figure is CPU ms per tick of agent 1 against its floor, and of the coordinator against
its floor.
The ratio is what to read on a shared machine: load slows both alike, the ratio barely.

Usage: ``.venv/bin/python benchmarks/perf_floor.py [--sizes 10,20,50] [--mode lockstep]
[--zenoh-runtime SPEC] [--json]`` (``--json``: one object per line); ``--zenoh-runtime``
sets ``ZENOH_RUNTIME`` for the agents, the coordinator and both floors alike (never for the
router); without it the floors use the agents' default
(``runtime.process.TICK_ZENOH_RUNTIME``), as the agents do.
"""

from __future__ import annotations

import argparse
import json
import os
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
import perf_common
import zenoh
from perf_distributed import _HEADER, _processes, _router, write_scenario
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

__all__ = ["SIZES", "measure", "main"]

SIZES = (10, 20, 50)
RATE_HZ = 20  # realtime runs: the rate of the 20 Hz capacity figure
HERE = Path(__file__).resolve()


# -- the floor process ---------------------------------------------------------------------
class _State(msgspec.Struct):
    sender: str
    tick: int
    t_ns: int
    seq: int
    boot: int
    scenario: str
    agent: int
    x: float
    y: float
    vx: float
    vy: float
    hold: bool
    hold_reason: str | None = None
    source: str = "model"


class _Command(msgspec.Struct):
    sender: str
    tick: int
    t_ns: int
    seq: int
    boot: int
    scenario: str
    agent: int
    vx: float
    vy: float
    saturated: bool
    hold: bool
    reason: str | None = None
    gains_tick: int | None = None
    safety: bool = False


class _Gains(msgspec.Struct):
    sender: str
    tick: int
    t_ns: int
    seq: int
    boot: int
    scenario: str
    mode: str
    scale: float
    weights: list[float]
    axis_gains: list[float]
    hold: bool
    missing: list[int]
    normalize: str | None = None
    mismatch: float | None = None
    reason: str | None = None
    v0: list[float] | None = None
    shape_factor: float = 1.0
    leg: int | None = None


def floor_main(spec: dict[str, Any]) -> int:
    """One floor process (``--child SPEC``): subscribe, decode, one notify per tick, publish."""
    decoders = {"state": msgspec.json.Decoder(_State), "gains": msgspec.json.Decoder(_Gains)}
    encoder = msgspec.json.Encoder()
    expect = int(spec["expect"])
    cond = threading.Condition()
    counts: dict[int, int] = {}
    ready: list[int] = []

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decoders["gains" if key.endswith("/gains") else "state"].decode(
            sample.payload.to_bytes()
        )
        with cond:
            got = counts.get(msg.tick, 0) + 1
            counts[msg.tick] = got
            if got == expect:  # one notify per complete tick
                ready.append(msg.tick)
                cond.notify()

    try:  # the agents' own runtime pools (a tree before issue 20 has none)
        from shapeform.runtime.process import TICK_ZENOH_RUNTIME

        os.environ.setdefault("ZENOH_RUNTIME", TICK_ZENOH_RUNTIME)
    except ImportError:
        pass
    bus = BusConfig(mode="client", connect=(spec["endpoint"],))
    head = {"sender": "floor", "t_ns": 0, "boot": 1, "scenario": "ab" * 8}
    with open_session(bus, retry_s=30) as session:
        subs = [session.declare_subscriber(k, on_sample) for k in spec["subscribe"]]
        pubs = [
            session.declare_publisher(
                k, express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for k in spec["publish"]
        ]
        print("ready", flush=True)
        seq = 0
        stop = threading.Event()
        threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
        while not stop.is_set():
            with cond:
                if not ready and not cond.wait(0.2):
                    continue
                tick = ready.pop(0)
                for old in [t for t in counts if t < tick - 8]:
                    del counts[old]
            seq += 1
            h = {**head, "tick": tick, "t_ns": time.time_ns(), "seq": seq}
            if spec["role"] == "agent":
                msgs: list[Any] = [
                    _State(**h, agent=1, x=1.25, y=-0.5, vx=0.125, vy=0.25, hold=False),
                    _Command(**h, agent=1, vx=0.125, vy=0.25, saturated=False, hold=False),
                ]
            else:
                n, m = int(spec["agents"]), int(spec["weights"])
                msgs = [
                    _Gains(
                        **h,
                        mode="varying",
                        scale=0.5,
                        weights=[0.123456789012345] * m,
                        axis_gains=[1.0] * (2 * n),
                        hold=False,
                        missing=[],
                        normalize="unit",
                        mismatch=0.25,
                    )
                ]
            for pub, msg in zip(pubs, msgs, strict=True):
                pub.put(encoder.encode(msg))
        for p in pubs:
            p.undeclare()
        for s in subs:
            s.undeclare()
    return 0


# -- the measurement -----------------------------------------------------------------------
@contextmanager
def _env(**values: str | None) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    for k, v in values.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def cpu_ns(pids: list[int]) -> dict[int, int]:
    """CPU ns of each live PID, all its threads: the sum of ``/proc/<pid>/task/*/schedstat``
    (ns resolution; ``/proc/<pid>/stat`` counts 10 ms clock ticks, too coarse for a
    window of a few hundred sub-millisecond ticks). A thread that exits takes its share."""
    out = {}
    for pid in pids:
        try:
            total = 0
            for task in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{task}/schedstat", encoding="ascii") as fh:
                    total += int(fh.read().split()[0])
            out[pid] = total
        except (OSError, ValueError, IndexError):
            pass
    return out


def _start_floor(procs: list[Any], spec: dict[str, Any]) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, str(HERE), "--child", json.dumps(spec)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    procs.append(proc)
    if proc.stdout is None or not proc.stdout.readline().startswith(b"ready"):
        raise RuntimeError(f"the {spec['role']} floor did not come up")
    return proc


def _start(
    procs: list[Any], scenario: Path, endpoint: str, n: int, logs: Path
) -> list[subprocess.Popen[bytes]]:
    """The coordinator and n agents (as ``perf_distributed._start``), each logging to ``logs/``."""
    cmd = [sys.executable, "-m", "shapeform"]
    bus = ["--connect", endpoint]
    logs.mkdir(parents=True, exist_ok=True)
    started = []
    for name, args in [
        ("coordinator", ["coordinator"]),
        *((f"agent-{i}", ["agent", "--id", str(i)]) for i in range(1, n + 1)),
    ]:
        with open(logs / f"{name}.log", "wb") as log:
            argv = [*cmd, args[0], str(scenario), *args[1:], *bus]
            started.append(
                subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log)  # noqa: SIM115
            )
    procs.extend(started)
    return started


def _tail(path: Path, lines: int = 5) -> str:
    try:
        return " | ".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def _scenario(directory: Path, n: int, *, mode: str, ticks: int) -> Path:
    if mode == "lockstep":
        return write_scenario(directory, n, duration=ticks / 50, mode="lockstep")
    path = write_scenario(directory, n, duration=ticks / RATE_HZ, mode="realtime")
    text = path.read_text(encoding="utf-8").replace("rate_hz = 50\n", f"rate_hz = {RATE_HZ}\n")
    path.write_text(text, encoding="utf-8")
    return path


def _default_ticks(n: int, mode: str) -> int:
    if mode == "realtime":
        return 200  # 10 s at 20 Hz
    return 400 if n <= 20 else 160  # lockstep n = 50 runs at ~5-10 ticks/s on this machine


def measure(
    directory: Path,
    n: int,
    *,
    mode: str = "lockstep",
    ticks: int | None = None,
    zenoh_runtime: str | None = None,
    compare_runtime: str | None = None,
) -> dict[str, Any]:
    """One run with n agents and both floors: CPU ms per tick of each, and the ratios."""
    from shapeform.scenario import load_scenario

    ticks = ticks or _default_ticks(n, mode)
    path = _scenario(directory, n, mode=mode, ticks=ticks)
    sc = load_scenario(path)
    fleet = sc.name
    neighbours = [j + 1 for j in sc.graph.tri_neighbours(0)]
    prefix = f"shapeform/{fleet}"
    logs = directory / f"logs-{mode}-{n}-{time.monotonic_ns()}"
    seen = [-1]
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        tick = _HEADER.decode(sample.payload.to_bytes()).tick
        with lock:
            seen[0] = max(seen[0], tick)

    def wait_tick(tick: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with lock:
                if seen[0] >= tick:
                    return
            time.sleep(0.005)
        raise RuntimeError(
            f"n={n}: agent 1 did not reach tick {tick} in {timeout:.0f} s (seen {seen[0]}); "
            f"coordinator: {_tail(logs / 'coordinator.log')}; agent-1: "
            f"{_tail(logs / 'agent-1.log')}"
        )

    load_before = perf_common.load1()
    with (
        _processes() as procs,
        _router(procs) as endpoint,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        session.declare_subscriber(f"{prefix}/agent/1/state", on_state)
        with _env(ZENOH_RUNTIME=zenoh_runtime):
            agent_spec = {
                "role": "agent",
                "endpoint": endpoint,
                "expect": len(neighbours) + 1,
                "subscribe": [
                    *(f"{prefix}/agent/{j}/state" for j in neighbours),
                    f"{prefix}/coordinator/gains",
                ],
                "publish": [f"{prefix}/floor/1/state", f"{prefix}/floor/1/cmd"],
            }
            agent_floor = _start_floor(procs, agent_spec)
        variant = None
        if compare_runtime is not None:  # the same floor under another ZENOH_RUNTIME
            with _env(ZENOH_RUNTIME=compare_runtime):
                variant = _start_floor(
                    procs, {**agent_spec, "publish": [f"{prefix}/floor/1v/{t}" for t in "sc"]}
                )
        with _env(ZENOH_RUNTIME=zenoh_runtime):
            coord_floor = _start_floor(
                procs,
                {
                    "role": "coordinator",
                    "endpoint": endpoint,
                    "expect": n,
                    "agents": n,
                    "weights": sc.graph.n_tri,
                    "subscribe": [f"{prefix}/agent/*/state"],
                    "publish": [f"{prefix}/floor/coordinator/gains"],
                },
            )
            coordinator, *agents = _start(procs, path, endpoint, n, logs)
        pids = {
            "agent": agents[0].pid,
            "agent_floor": agent_floor.pid,
            "coordinator": coordinator.pid,
            "coordinator_floor": coord_floor.pid,
        }
        if variant is not None:
            pids["agent_floor_variant"] = variant.pid
        every = [*pids.values(), *(p.pid for p in agents[1:])]
        warm, end = max(10, ticks // 10), ticks - max(5, ticks // 20)
        wait_tick(warm, 120 + 6 * n)  # 50 agents compiling their imports on 2 cores: minutes
        with lock:
            k0 = seen[0]
        c0, t0 = cpu_ns(every), time.perf_counter()
        wait_tick(end, 60 + 2 * ticks)
        with lock:
            k1 = seen[0]
        c1, t1 = cpu_ns(every), time.perf_counter()
        coordinator.wait(timeout=120)  # the coordinator ends with the run
    span = max(k1 - k0, 1)

    def ms(pid: int) -> float:
        return (c1[pid] - c0[pid]) / 1e6 / span

    per = {name: ms(pid) for name, pid in pids.items()}
    all_agents = [ms(p.pid) for p in agents if p.pid in c0 and p.pid in c1]
    return {
        "agents": n,
        "mode": mode,
        "zenoh_runtime": zenoh_runtime,
        "neighbours_of_agent_1": len(neighbours),
        "g_tri_edges": sc.graph.n_tri,
        "ticks": span,
        "wall_s": round(t1 - t0, 2),
        "cpu_ms_per_tick": {k: round(v, 4) for k, v in per.items()},
        "cpu_ms_per_tick_agents_median": round(perf_common.median(all_agents), 4),
        "agent_over_floor": round(per["agent"] / per["agent_floor"], 3),
        "coordinator_over_floor": round(per["coordinator"] / per["coordinator_floor"], 3),
        "load1": [load_before, perf_common.load1()],
    } | (
        {}
        if variant is None
        else {
            "compare_runtime": compare_runtime,
            "floor_variant_over_floor": round(per["agent_floor_variant"] / per["agent_floor"], 3),
        }
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--ticks", type=int, default=None)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--zenoh-runtime", default=None)
    parser.add_argument(
        "--compare-runtime",
        default=None,
        help="also run agent 1's floor under this ZENOH_RUNTIME (a third floor, same run)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.child:
        return floor_main(json.loads(args.child))
    rows = []
    with tempfile.TemporaryDirectory(prefix="shapeform-floor-") as tmp:
        for n in (int(s) for s in args.sizes.split(",")):
            for _ in range(args.repeat):
                try:
                    row = measure(
                        Path(tmp),
                        n,
                        mode=args.mode,
                        ticks=args.ticks,
                        zenoh_runtime=args.zenoh_runtime,
                        compare_runtime=args.compare_runtime,
                    )
                except RuntimeError as exc:  # one size failing must not lose the others
                    row = {"agents": n, "mode": args.mode, "error": str(exc)}
                rows.append(row)
                if args.json:
                    print(json.dumps(row), flush=True)
                elif "error" in row:
                    print(f"n={n:>3} {args.mode}: {row['error']}", flush=True)
                else:
                    c = row["cpu_ms_per_tick"]
                    print(
                        f"n={n:>3} {args.mode}: agent {c['agent']:.3f} ms/tick, floor "
                        f"{c['agent_floor']:.3f} -> x{row['agent_over_floor']:.2f}; coordinator "
                        f"{c['coordinator']:.3f}, floor {c['coordinator_floor']:.3f} -> "
                        f"x{row['coordinator_over_floor']:.2f} ({row['ticks']} ticks, "
                        f"load {row['load1']})",
                        flush=True,
                    )
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
