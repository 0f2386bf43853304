"""The bridge's setpoint stream on a busy machine: its worst gap, as sent and as heard.

PX4 leaves OFFBOARD after ``COM_OF_LOSS_T`` (1 s) without setpoints and ArduPilot stops after
``GUID_TIMEOUT`` (3 s), so the figure that matters is the longest interval between two
setpoints to one vehicle. For each fleet size and load: a router, the real ``shapeform
bridge`` process (one MAVLink link for every sysid), a command publisher in this process
(each agent's Command at 20 Hz on ``agent/<i>/cmd``, as agents send them) and the vehicles'
end in a process of its own (``bridge_sink.py``: announces every sysid as flying, records
every datagram's arrival). Gaps are measured twice: on the bridge's own clock (each frame's
``time_boot_ms``: did the bridge stream evenly?) and on arrival (what a vehicle saw). The
bridge's own "loop-stall" lines (``bridge.loopwatch``) are counted and the first quoted.

Loads: ``quiet`` (nothing else), ``cpu`` (2 x cores busy-looping processes at the same
priority: the bridge's share of a core is ~1/5 on this machine), ``cpu-nice`` (the same
load at ``nice 10``, as a companion computer would run its other work below the bridge),
``stderr-unread`` (no CPU load; the bridge's stderr is a pipe nobody reads: a paused terminal,
a stalled SSH session).
Variants of the bridge, to compare in one run: ``--variant NAME=K=V,...`` runs it with those
environment variables, and ``PYTHON=/path/to/python`` runs it with another interpreter (a
venv of another checkout: the code before a change, measured beside the code after it).

Usage: ``.venv/bin/python benchmarks/bridge_gaps.py [--sizes 4,50,200] [--loads quiet,cpu]
[--seconds 20] [--variant base=] [--json] [--write]``; ``--write`` makes docs/BRIDGE_GAPS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import perf_common
import perf_distributed
from shapeform.protocols.codec import Stamper
from shapeform.protocols.keys import cmd_key
from shapeform.protocols.messages import Command
from shapeform.runtime.bus import Publisher, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario

__all__ = ["LOADS", "measure", "main"]

LOADS = ("quiet", "cpu", "cpu-nice", "stderr-unread")
COMMAND_HZ = 20.0
WARMUP_S = 3.0  # after "bridge ready": links open, vehicles announced, commands flowing
SINK = Path(__file__).with_name("bridge_sink.py")
BURN = "while True: pass"


@contextmanager
def _load(kind: str, procs: list[subprocess.Popen[bytes]]) -> Iterator[int]:
    """Start the load's busy processes (none for "quiet"); yields how many."""
    count = 2 * (os.cpu_count() or 1) if kind.startswith("cpu") else 0
    prefix = ["nice", "-n", "10"] if kind == "cpu-nice" else []
    for _ in range(count):
        procs.append(subprocess.Popen([*prefix, sys.executable, "-c", BURN]))
    yield count


def _publish_commands(endpoint: str, scenario: Any, stop: threading.Event, sent: list[int]) -> None:
    """Every agent's Command at COMMAND_HZ (a slow circle, never saturated) until ``stop``."""
    n, fleet = scenario.n, scenario.name
    stampers = {a: Stamper(f"agent-{a}", scenario.hash) for a in range(1, n + 1)}
    keys = {a: cmd_key(fleet, a) for a in stampers}
    with (
        open_session(BusConfig(connect=(endpoint,)), retry_s=10.0) as session,
        Publisher(session) as publisher,
    ):
        tick, due = 0, time.monotonic()
        while not stop.is_set():
            vx, vy = 0.5 * math.cos(tick / 40.0), 0.5 * math.sin(tick / 40.0)
            for a, stamper in stampers.items():
                cmd = stamper.make(
                    Command, key=keys[a], tick=tick, agent=a, vx=vx, vy=vy,
                    saturated=False, hold=False, gains_tick=tick,
                )  # fmt: skip
                publisher.put(keys[a], cmd)
            sent[0] += n
            tick += 1
            due += 1.0 / COMMAND_HZ
            stop.wait(max(0.0, due - time.monotonic()))


def _gaps(pairs: list[tuple[float, int]], since: float) -> tuple[list[float], list[float]]:
    """(as sent, as heard) intervals between consecutive setpoints arriving after ``since``."""
    kept = [(t, ms) for t, ms in pairs if t >= since]
    heard = [b[0] - a[0] for a, b in zip(kept, kept[1:], strict=False)]
    sent = [(b[1] - a[1]) / 1000.0 for a, b in zip(kept, kept[1:], strict=False)]
    return sent, heard


def _stall_lines(log: Path) -> list[str]:
    return [line.strip() for line in log.read_text().splitlines() if "loop-stall" in line]


def measure(
    n: int,
    load: str,
    *,
    seconds: float,
    env: dict[str, str],
    workdir: Path,
) -> dict[str, Any]:
    """One run: the worst and p99 gaps over every sysid, the bridge's stalls and CPU."""
    stderr_blocked = load == "stderr-unread"
    scenario_path = perf_distributed.write_scenario(workdir, n, duration=seconds, mode="realtime")
    scenario = load_scenario(scenario_path)
    out_file, log_file = workdir / f"sink-{n}-{load}.json", workdir / f"bridge-{n}-{load}.log"
    stop, sent = threading.Event(), [0]
    with perf_distributed._processes() as procs, perf_distributed._router(procs) as endpoint:
        sink = subprocess.Popen(
            [sys.executable, str(SINK), "--sysids", str(n), "--seconds", str(seconds + 60)]
            + ["--out", str(out_file)],
            stdout=subprocess.PIPE,
        )
        procs.append(sink)
        assert sink.stdout is not None
        port = int(sink.stdout.readline().split()[1])
        with open(log_file, "w", encoding="utf-8") as log:
            python = env.get("PYTHON", sys.executable)
            bridge = subprocess.Popen(
                [python, "-m", "shapeform", "bridge", str(scenario_path)]
                + ["--mavlink", f"udpout:127.0.0.1:{port}", "--connect", endpoint],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE if stderr_blocked else log,
                env={**os.environ, **{k: v for k, v in env.items() if k != "PYTHON"}},
            )
        procs.append(bridge)
        assert bridge.stdout is not None
        if not bridge.stdout.readline().startswith(b"bridge ready"):
            raise RuntimeError(f"the bridge did not come up: {log_file.read_text()[-2000:]}")
        publisher = threading.Thread(
            target=_publish_commands, args=(endpoint, scenario, stop, sent), daemon=True
        )
        publisher.start()
        with _load(load, procs) as burners:
            time.sleep(WARMUP_S)
            since = time.monotonic()
            cpu0 = perf_common.cpu_seconds([bridge.pid])
            time.sleep(seconds)
            cpu1 = perf_common.cpu_seconds([bridge.pid])
            load1 = perf_common.load1()
        stop.set()
        publisher.join(timeout=10)
        bridge.send_signal(signal.SIGTERM)
        try:
            stop_code: int | None = bridge.wait(timeout=20)
        except subprocess.TimeoutExpired:  # blocked (a full stderr pipe): killed below
            stop_code = None
        sink.send_signal(signal.SIGTERM)
        sink.wait(timeout=60)
    result = json.loads(out_file.read_text())
    sent_gaps: list[float] = []
    heard_gaps: list[float] = []
    for pairs in result["setpoints"].values():
        s, h = _gaps([(float(t), int(ms)) for t, ms in pairs], since)
        sent_gaps += s
        heard_gaps += h
    stalls = None if stderr_blocked else _stall_lines(log_file)
    return {
        "n": n,
        "load": load,
        "burners": burners,
        "seconds": seconds,
        "load1": load1,
        "vehicles_heard": len(result["setpoints"]),
        "setpoints_per_s": round(len(heard_gaps) / seconds, 1),
        # None: fewer than two setpoints in the window, the gap is the whole window or more
        "worst_gap_sent_ms": _ms(max(sent_gaps, default=None)),
        "p99_gap_sent_ms": _ms(_quantile(sent_gaps, 0.99)),
        "worst_gap_heard_ms": _ms(max(heard_gaps, default=None)),
        "p99_gap_heard_ms": _ms(_quantile(heard_gaps, 0.99)),
        "gaps_over_500ms": sum(g > 0.5 for g in sent_gaps),
        "bridge_cpu_per_s": round(
            (cpu1.get(bridge.pid, 0.0) - cpu0.get(bridge.pid, 0.0)) / seconds, 3
        ),
        "commands_per_s": round(sent[0] / (seconds + WARMUP_S), 1),
        "stopped_on_sigterm": stop_code is not None,
        "loop_stalls": None if stalls is None else len(stalls),  # None: stderr not read
        "first_stall": stalls[0] if stalls else None,
    }


def _quantile(values: list[float], q: float) -> float | None:
    if len(values) < 2:
        return None
    return statistics.quantiles(values, n=1000)[int(q * 1000) - 1]


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(1e3 * seconds, 1)


def _cell(ms: float | None, window_s: float) -> str:
    return f">= {window_s:g} s (none sent)" if ms is None else f"{ms:g} ms"


def _variant(text: str) -> tuple[str, dict[str, str]]:
    name, _, env = text.partition("=")
    pairs = [kv.split("=", 1) for kv in env.replace(";", ",").split(",") if kv]
    return name, {k: v for k, v in pairs}


def _commit(env: dict[str, str]) -> str:
    """The commit the variant's bridge runs (the checkout of its interpreter's venv)."""
    checkout = Path(env["PYTHON"]).parents[2] if "PYTHON" in env else perf_common.HERE.parent
    done = subprocess.run(
        ["git", "-C", str(checkout), "describe", "--always", "--dirty"],
        capture_output=True,
        text=True,
    )
    return done.stdout.strip() or "unknown"


def write_page(rows: list[dict[str, Any]], commits: dict[str, str], argv: list[str]) -> None:
    """docs/BRIDGE_GAPS.md (a table per fleet size) and docs/BRIDGE_GAPS.json."""
    docs = perf_common.HERE.parent / "docs"
    (docs / "BRIDGE_GAPS.json").write_text(
        json.dumps({"commits": commits, "rows": rows}, indent=1) + "\n", encoding="utf-8"
    )
    lines = [
        "# The bridge's setpoint stream on a busy machine",
        "",
        f"Generated by `benchmarks/bridge_gaps.py {' '.join(argv)}` on "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores; "
        "the 1-minute load average of each run is in its row. Do not edit by hand.",
        "",
        "A router, the real `shapeform bridge` (one MAVLink link for every sysid, 20 Hz),",
        "every agent's Command at 20 Hz from one publisher, and the vehicles' end in a process",
        "of its own. *As sent*: intervals between a vehicle's setpoints on the bridge's own",
        "clock (`time_boot_ms`); *as heard*: on arrival. PX4 leaves OFFBOARD after 1 s without",
        "setpoints, ArduPilot stops after 3 s. Loads: `quiet`; `cpu`, 2 x cores busy loops at",
        "the bridge's priority; `cpu-nice`, the same at nice 10; `stderr-unread`, the bridge's",
        "stderr a pipe nobody reads (a paused terminal). Variants: "
        + ", ".join(f"`{name}` = {commit}" for name, commit in commits.items())
        + ".",
        "",
    ]
    for n in sorted({r["n"] for r in rows}):
        lines += [
            f"## {n} vehicles ({20 * n} setpoints/s expected)",
            "",
            "| load | variant | setpoints/s | worst as sent | p99 as sent | worst as heard "
            "| gaps > 0.5 s | bridge CPU | stopped on SIGTERM | load1 |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in rows if r["n"] == n):
            lines.append(
                f"| {r['load']} | {r['variant']} | {r['setpoints_per_s']:g} "
                f"| {_cell(r['worst_gap_sent_ms'], r['seconds'])} "
                f"| {_cell(r['p99_gap_sent_ms'], r['seconds'])} "
                f"| {_cell(r['worst_gap_heard_ms'], r['seconds'])} | {r['gaps_over_500ms']} "
                f"| {r['bridge_cpu_per_s']:.2f} | {'yes' if r['stopped_on_sigterm'] else 'NO'} "
                f"| {r['load1']:g} |"
            )
        lines.append("")
    (docs / "BRIDGE_GAPS.md").write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="4,50,200")
    parser.add_argument("--loads", default="quiet,cpu,cpu-nice")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=K=V,...")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--write", action="store_true", help="write docs/BRIDGE_GAPS.md")
    args = parser.parse_args(argv)
    variants = [_variant(v) for v in args.variant] or [("base", {})]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bridge-gaps-") as tmp:
        for n in [int(x) for x in args.sizes.split(",")]:
            for load in args.loads.split(","):
                if load not in LOADS:
                    parser.error(f"--loads: {load!r} is not one of {', '.join(LOADS)}")
                for name, env in variants:
                    row = {"variant": name, **measure(n, load, seconds=args.seconds, env=env,
                                                      workdir=Path(tmp))}  # fmt: skip
                    rows.append(row)
                    if not args.json:
                        print(json.dumps(row), flush=True)
    if args.json:
        print(json.dumps(rows))
    if args.write:
        commits = {name: _commit(env) for name, env in variants}
        write_page(rows, commits, sys.argv[1:] if argv is None else argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
