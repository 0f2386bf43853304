"""Bus baselines and process costs: Zenoh round trip, bare-Zenoh RSS, ``up`` start-up.

* ``zenoh_roundtrip`` — in one process, two client sessions on a real router (a
  ``shapeform router`` process): session A puts a 300-byte payload, session B's callback
  receives it (one router hop pair, the floor under every State -> Gains -> Command hop).
* ``bare_zenoh_rss_mb`` — RSS of ``python -c "import zenoh; open a session; sleep"``:
  the baseline for an agent process's memory.
* ``startup_s`` — wall time from launching ``shapeform up`` (lockstep, n = 4) to the
  first ``State`` of tick 0 seen on the bus by a client of the same router.

Usage: ``.venv/bin/python benchmarks/perf_bus.py``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import perf_common
import zenoh
from perf_distributed import _free_endpoint, _processes, _router, write_scenario
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

__all__ = ["zenoh_roundtrip", "bare_zenoh_rss_mb", "startup_s", "main"]

PAYLOAD = b"x" * 300
_BARE = (
    "import sys, time, zenoh\n"
    "cfg = zenoh.Config()\n"
    "cfg.insert_json5('mode', '\"client\"')\n"
    "cfg.insert_json5('connect/endpoints', '[\"%s\"]')\n"
    "cfg.insert_json5('scouting/multicast/enabled', 'false')\n"
    "s = zenoh.open(cfg)\nprint('ready', flush=True)\nsys.stdin.read()\ns.close()\n"
)


def zenoh_roundtrip(*, samples: int = 2000) -> dict[str, float]:
    """p50/p99 (ms) of put -> callback between two sessions of this process via a router."""
    got = threading.Event()
    lat: list[float] = []
    t_put = [0]

    def on_sample(_s: zenoh.Sample) -> None:
        lat.append((time.perf_counter_ns() - t_put[0]) / 1e6)
        got.set()

    with _processes() as procs, _router(procs) as endpoint:
        bus = BusConfig(mode="client", connect=(endpoint,))
        with open_session(bus) as a, open_session(bus) as b:
            b.declare_subscriber("bench/rt", on_sample)
            pub = a.declare_publisher(
                "bench/rt", express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            deadline = time.monotonic() + 10
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            for i in range(samples + 50):
                got.clear()
                t_put[0] = time.perf_counter_ns()
                pub.put(PAYLOAD)
                if not got.wait(2.0):
                    raise RuntimeError(f"zenoh round trip: sample {i} not delivered in 2 s")
            pub.undeclare()
    arr = np.array(lat[50:])
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "samples": int(arr.size),
    }


def bare_zenoh_rss_mb() -> float:
    """RSS (MB) of a bare ``import zenoh`` process with an open client session."""
    with _processes() as procs, _router(procs) as endpoint:
        proc = subprocess.Popen(
            [sys.executable, "-c", _BARE % endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        procs.append(proc)
        assert proc.stdout is not None and proc.stdin is not None
        if not proc.stdout.readline().startswith(b"ready"):
            raise RuntimeError("the bare zenoh process did not open a session")
        time.sleep(0.5)
        rss = perf_common.rss_mb([proc.pid]).get(proc.pid, float("nan"))
        proc.stdin.close()
    return rss


def startup_s(*, repeats: int = 3, n: int = 4) -> dict[str, Any]:
    """Median wall time from ``shapeform up`` launch to the first State of tick 0 on the bus."""
    times = []
    with tempfile.TemporaryDirectory(prefix="shapeform-startup-") as tmp:
        scenario = write_scenario(Path(tmp), n, duration=0.5, mode="lockstep")
        for r in range(repeats):
            times.append(_one_startup(scenario, Path(tmp) / f"run{r}", n))
    return {"median": perf_common.median(times), "runs": times, "agents": n}


def _one_startup(scenario: Path, run_dir: Path, n: int) -> float:
    endpoint = _free_endpoint()
    seen = threading.Event()
    stamp = [0.0]

    def on_state(sample: zenoh.Sample) -> None:
        if not seen.is_set() and b'"tick":0,' in sample.payload.to_bytes():
            stamp[0] = time.perf_counter()
            seen.set()

    t0 = time.perf_counter()
    up = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shapeform",
            "up",
            str(scenario),
            "--router",
            endpoint,
            "--run-dir",
            str(run_dir),
            "--json",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        with open_session(BusConfig(mode="client", connect=(endpoint,)), retry_s=30) as session:
            session.declare_subscriber(f"shapeform/bench-lockstep-{n}/agent/*/state", on_state)
            if not seen.wait(60):
                raise RuntimeError("up: no State of tick 0 within 60 s")
        return stamp[0] - t0
    finally:
        try:
            up.wait(timeout=60)
        except subprocess.TimeoutExpired:
            up.send_signal(signal.SIGTERM)
            up.wait(timeout=15)


def main() -> int:
    print(
        json.dumps(
            {
                "zenoh_roundtrip_ms": zenoh_roundtrip(),
                "bare_zenoh_rss_mb": bare_zenoh_rss_mb(),
                "startup_s": startup_s(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
