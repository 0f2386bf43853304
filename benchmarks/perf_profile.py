"""Profile the runtime's processes with py-spy: where a tick's time goes, by function.

Starts a lockstep (or realtime) run of the Henneberg scenario of ``benchmarks/perf_distributed.py``
(router, coordinator, n agents), attaches ``py-spy record --gil`` (samples only the
thread holding the GIL, so idle waits do not count) to the coordinator and to agent 1 for
``--seconds``, and prints, per process, the share of wall time spent running Python and
the functions that used it (self and inclusive). py-spy is not a project dependency:
``.venv/bin/pip install py-spy`` to use this.

Usage: ``.venv/bin/python benchmarks/perf_profile.py [--agents 10] [--mode lockstep]
[--seconds 8] [--agents-per-process K]``.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import perf_common
from perf_distributed import _processes, _router, _start, write_scenario

__all__ = ["summarize", "profile", "main"]

RATE = 200  # py-spy samples per second


def summarize(raw: Path, *, seconds: float, top: int = 12) -> list[str]:
    """Lines: the GIL-holding share of wall time, then the top self and inclusive functions."""
    self_c: collections.Counter[str] = collections.Counter()
    incl: collections.Counter[str] = collections.Counter()
    total = 0
    for line in raw.read_text(encoding="utf-8").splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = [f for f in stack.split(";") if f and not f.startswith(("thread ", "process "))]
        total += int(count)
        if frames:
            self_c[frames[-1]] += int(count)
        for f in set(frames):
            incl[f] += int(count)
    share = total / (RATE * seconds)
    out = [
        f"holding the GIL {100 * share:.1f}% of wall time "
        f"({total} samples at {RATE}/s over {seconds:g} s)"
    ]
    out += [f"  self {100 * k / max(total, 1):5.1f}%  {f}" for f, k in self_c.most_common(top)]
    skip = ("<frozen", "threading.py", "__main__", "cli.py", "commands/")
    out += [
        f"  incl {100 * k / max(total, 1):5.1f}%  {f}"
        for f, k in incl.most_common(4 * top)
        if not any(s in f for s in skip)
    ][:top]
    return out


def profile(
    n: int, *, mode: str, seconds: float, agents_per_process: int = 1, rate_hz: int | None = None
) -> dict[str, list[str]]:
    """Profiles of the coordinator and of the first agent process (hosting agents
    1..``agents_per_process``)."""
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        raise SystemExit("py-spy is not installed (.venv/bin/pip install py-spy)")
    with tempfile.TemporaryDirectory(prefix="shapeform-prof-") as tmp:
        scenario = write_scenario(Path(tmp), n, duration=60.0 + 4 * seconds, mode=mode)
        if rate_hz is not None:  # e.g. perf_realtime's 20 Hz
            text = scenario.read_text(encoding="utf-8")
            scenario.write_text(re.sub(r"rate_hz = \d+", f"rate_hz = {rate_hz}", text))
        with _processes() as procs, _router(procs) as endpoint:
            _start(procs, scenario, endpoint, n, agents_per_process=agents_per_process)
            time.sleep(3.0 + 0.3 * n)  # past start-up (imports, liveliness)
            targets = {"coordinator": procs[1].pid, "agent-1": procs[2].pid}
            spies = {
                name: subprocess.Popen(
                    [
                        spy,
                        "record",
                        "-p",
                        str(pid),
                        "-d",
                        str(max(1, round(seconds))),
                        "-r",
                        str(RATE),
                        "--gil",
                        "--nonblocking",
                        "-f",
                        "raw",
                        "-o",
                        f"{tmp}/{name}.raw",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                for name, pid in targets.items()
            }
            load = perf_common.load1()
            for s in spies.values():
                s.wait(timeout=seconds + 30)
        return {
            f"{name} (n = {n}, {mode}, {rate_hz or 'scenario'} Hz, {agents_per_process} per "
            f"process, load {load})": summarize(Path(tmp) / f"{name}.raw", seconds=seconds)
            for name in targets
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=10)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--agents-per-process", type=int, default=1, metavar="K")
    parser.add_argument("--rate-hz", type=int, default=None, help="instead of the scenario's")
    args = parser.parse_args(argv)
    found = profile(
        args.agents,
        mode=args.mode,
        seconds=args.seconds,
        agents_per_process=args.agents_per_process,
        rate_hz=args.rate_hz,
    )
    for name, lines in found.items():
        print(f"{name}:")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
