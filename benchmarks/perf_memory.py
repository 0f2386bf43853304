"""Where an agent process's memory goes: RSS, USS and its largest mappings (issue 20).

Starts a realtime run at 20 Hz (router, coordinator, n agents, one process per agent,
``benchmarks/perf_distributed.py``), waits ``--settle`` s, and reads agent 1's process: RSS, USS
(the pages only it maps) and its largest mappings by RSS, e.g. Zenoh's shared-memory pool
(``/dev/shm/*.zenoh``), which is counted in the RSS of every process that maps it.
``--shared-memory on`` runs every process with Zenoh's shared memory on (a JSON5 config
file in ``SHAPEFORM_ZENOH_CONFIG``; off is the default of ``runtime.config.BusConfig``).

Usage: ``.venv/bin/python benchmarks/perf_memory.py [--sizes 20,30] [--shared-memory on]``
(one JSON object per size).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import perf_common
import psutil
from perf_distributed import _processes, _router, _start, write_scenario

__all__ = ["measure", "main"]


def measure(n: int, *, settle_s: float = 10.0, top: int = 5) -> dict[str, Any]:
    """Agent 1's memory after ``settle_s`` s of a 20 Hz realtime run of n agents."""
    with tempfile.TemporaryDirectory(prefix="shapeform-memory-") as tmp:
        scenario = write_scenario(Path(tmp), n, duration=settle_s + 30.0, mode="realtime")
        scenario.write_text(scenario.read_text().replace("rate_hz = 50", "rate_hz = 20"))
        with _processes() as procs, _router(procs) as endpoint:
            _start(procs, scenario, endpoint, n)
            time.sleep(settle_s)
            agent = psutil.Process(procs[2].pid)  # router, coordinator, then agent 1
            info = agent.memory_full_info()
            maps = sorted(agent.memory_maps(grouped=True), key=lambda m: -m.rss)[:top]
    return {
        "agents": n,
        "rss_mb": info.rss / 1e6,
        "uss_mb": info.uss / 1e6,
        "largest_mappings_mb": {m.path or "[anon]": m.rss / 1e6 for m in maps},
        "shared_memory": os.environ.get("SHAPEFORM_ZENOH_CONFIG") is not None,
        "load1": perf_common.load1(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="20,30", help="agent counts, comma separated")
    parser.add_argument("--settle", type=float, default=10.0, help="seconds before reading")
    parser.add_argument("--shared-memory", choices=("on", "off"), default="off")
    args = parser.parse_args(argv)
    sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    with tempfile.TemporaryDirectory(prefix="shapeform-shm-") as tmp:
        if args.shared_memory == "on":
            cfg = Path(tmp) / "zenoh.json5"
            cfg.write_text(
                "{ transport: { shared_memory: { enabled: true } },\n"
                "  scouting: { multicast: { enabled: false } } }\n"
            )
            os.environ["SHAPEFORM_ZENOH_CONFIG"] = str(cfg)  # every process started below
        for n in sizes:
            print(json.dumps(measure(n, settle_s=args.settle)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
