"""What the live Foxglove view costs the control loop (issue 18), at n = 10 and 50 Hz.

Pairs of realtime runs of the same Henneberg scenario (``benchmarks/runtime.write_scenario``,
10 agents, 50 Hz), one without and one with ``shapeform view`` attached, in alternating
order so that both see the same machine: a router, the coordinator, the agents, and a
client in this process that records every State and Command (State(k) publish -> Command(k)
receipt, as ``benchmarks/runtime.realtime_latency``). With the view, a protocol client
(tests/viewer/fgclient.py) subscribes to every channel the view advertises and reads them,
as the Foxglove app would. Mid-run the CPU time of every child is sampled twice (psutil):
the view's share of a core, and the agents' and the coordinator's.

Writes docs/VIEW_COST.md and docs/VIEW_COST.json (every figure from this run, with the
1-minute load before and after each run).

    .venv/bin/python benchmarks/view_cost.py [--pairs 3] [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import perf_common  # noqa: E402
from perf_distributed import LatencyRecorder, _processes, _router, _start, write_scenario  # noqa: E402
from shapeform.runtime.bus import open_session  # noqa: E402
from shapeform.runtime.config import BusConfig  # noqa: E402
from shapeform.viewer import outputs  # noqa: E402

from tests.viewer.fgclient import FoxgloveClient  # noqa: E402

AGENTS = 10
RATE_HZ = 50  # write_scenario's rate
WARMUP_TICKS = 50
DOCS = Path(__file__).resolve().parents[1] / "docs"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _view(procs: list[subprocess.Popen[bytes]], scenario: Path, endpoint: str) -> tuple[int, int]:
    """Start ``shapeform view`` on a free port; (its pid, the port) once it serves."""
    port = _free_port()
    view = subprocess.Popen(
        [sys.executable, "-m", "shapeform", "view", str(scenario), "--connect", endpoint,
         "--foxglove", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    procs.append(view)
    assert view.stdout is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = view.stdout.readline()
        if not line:
            raise RuntimeError("the view exited before it served")
        if b" on ws://" in line:
            # drained, so that the view never blocks on its own log
            threading.Thread(target=view.stdout.read, daemon=True).start()
            return view.pid, port
    raise RuntimeError("the view did not come up within 60 s")


def one_run(directory: Path, *, seconds: float, with_view: bool) -> dict[str, Any]:
    scenario = write_scenario(directory, AGENTS, duration=seconds, mode="realtime")
    load_before = perf_common.load1()
    client = None
    view_pid = None
    with (
        _processes() as procs,
        _router(procs) as endpoint,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        latency = LatencyRecorder(session, f"bench-realtime-{AGENTS}")
        if with_view:
            view_pid, port = _view(procs, scenario, endpoint)
            client = FoxgloveClient("127.0.0.1", port)
            topics = {outputs.POSES_TOPIC, *outputs.SCENE_TOPICS, *outputs.JSON_CHANNELS}
            client.wait_channels(topics, timeout=30)
            client.subscribe(topics)
        first_child = len(procs)
        _start(procs, scenario, endpoint, AGENTS)
        coordinator, agents = procs[first_child], procs[first_child + 1 :]
        time.sleep(seconds / 3)
        watched = {"coordinator": [coordinator.pid], "agents": [p.pid for p in agents]}
        if view_pid is not None:
            watched["view"] = [view_pid]
        every = [pid for pids in watched.values() for pid in pids]
        t0, cpu0 = time.monotonic(), perf_common.cpu_seconds(every)
        time.sleep(seconds / 3)
        t1, cpu1 = time.monotonic(), perf_common.cpu_seconds(every)
        coordinator.wait(timeout=seconds + 90)  # the coordinator ends with the run
        frames = 0 if client is None else len(client.received)
        if client is not None:
            client.close()
    span = t1 - t0
    cores = {
        role: sum(cpu1.get(p, 0.0) - cpu0.get(p, 0.0) for p in pids) / span
        for role, pids in watched.items()
    }
    arr = latency.latencies_ms(WARMUP_TICKS)
    return {
        "with_view": with_view,
        "samples": int(arr.size),
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "cores": cores,  # CPU seconds per wall second over the middle third
        "view_messages_received": frames,
        "load1_before": load_before,
        "load1_after": perf_common.load1(),
    }


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    def med(rows: list[dict[str, Any]], pick: Any) -> float:
        return perf_common.median(pick(r) for r in rows)

    off = [r for r in runs if not r["with_view"]]
    on = [r for r in runs if r["with_view"]]
    return {
        "p50_ms": {
            "without": med(off, lambda r: r["p50_ms"]),
            "with": med(on, lambda r: r["p50_ms"]),
        },
        "p99_ms": {
            "without": med(off, lambda r: r["p99_ms"]),
            "with": med(on, lambda r: r["p99_ms"]),
        },
        "agents_cores": {
            "without": med(off, lambda r: r["cores"]["agents"]),
            "with": med(on, lambda r: r["cores"]["agents"]),
        },
        "view_cores": med(on, lambda r: r["cores"]["view"]),
        "view_ms_per_tick": 1e3 * med(on, lambda r: r["cores"]["view"]) / RATE_HZ,
        "view_messages_received": med(on, lambda r: r["view_messages_received"]),
    }


def write(result: dict[str, Any]) -> None:
    (DOCS / "VIEW_COST.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    s = result["summary"]
    loads = [r["load1_before"] for r in result["runs"]] + [r["load1_after"] for r in result["runs"]]
    lines = [
        "# What the live view costs",
        "",
        f"Generated by `benchmarks/view_cost.py` on {result['started']} ({result['pairs']} pairs "
        f"of {result['seconds']:g} s realtime runs, {AGENTS} agents at {RATE_HZ} Hz, without and "
        f"with `shapeform view` and one client reading every channel, alternating; 1-minute load "
        f"{min(loads):.2f}-{max(loads):.2f}; 2 cores). Medians over the pairs; raw figures in "
        "docs/VIEW_COST.json.",
        "",
        "| figure | without the view | with the view |",
        "|---|---|---|",
        f"| State -> Command p50, ms | {s['p50_ms']['without']:.2f} | {s['p50_ms']['with']:.2f} |",
        f"| State -> Command p99, ms | {s['p99_ms']['without']:.2f} | {s['p99_ms']['with']:.2f} |",
        f"| agents' CPU, cores | {s['agents_cores']['without']:.3f} "
        f"| {s['agents_cores']['with']:.3f} |",
        f"| the view's CPU, cores | - | {s['view_cores']:.3f} "
        f"({s['view_ms_per_tick']:.2f} ms per tick) |",
        "",
        "The view subscribes like the recorder, keeps the newest payload per key and builds at "
        "most 20 frames a second (viewer/); the client received "
        f"{s['view_messages_received']:.0f} messages in the median run "
        f"({s['view_messages_received'] / result['seconds']:.0f} per second of the run).",
        "",
    ]
    (DOCS / "VIEW_COST.md").write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--no-write", action="store_true", help="print, do not write docs/")
    args = parser.parse_args(argv)
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.pairs):
            for with_view in (k % 2 == 0, k % 2 != 0):  # alternate which goes first
                runs.append(one_run(Path(tmp), seconds=args.seconds, with_view=with_view))
                print(json.dumps(runs[-1]), flush=True)
    result = {"started": started, "pairs": args.pairs, "seconds": args.seconds,
              "runs": runs, "summary": _summary(runs)}  # fmt: skip
    print(json.dumps(result["summary"], indent=2))
    if not args.no_write:
        write(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
