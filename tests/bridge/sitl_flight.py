"""One flight of a REAL autopilot (ArduCopter SITL) through the bridge; prints one RESULT line.

Run by ``test_sitl.py`` (inside a private network namespace when ``unshare -n`` works):
starts ``arducopter`` (SERIAL0 on tcp:127.0.0.1:5760), runs the bridge with
``arm_and_fly`` (GUIDED, arm, take off), streams ``--vx/--vy`` for ``--fly`` s and then
zero, and prints ``RESULT {json}`` with the displacement, the speeds and the events.
SITL is started in its own process group and killed by PID at the end.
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
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from bridge.config import BridgeConfig  # noqa: E402
from bridge.core import BridgeCore  # noqa: E402
from bridge.geodetic import GeoPoint  # noqa: E402
from bridge.modes import Phase  # noqa: E402
from bridge.runner import RunnerHooks, run_bridge  # noqa: E402

HOME = GeoPoint(47.397742, 8.545594, 488.0)
SITL_PORT = 5760


def _wait_port(port: int, timeout: float, sitl: subprocess.Popen[bytes]) -> None:
    """Until something listens on 127.0.0.1:port (SITL's SERIAL0), or TimeoutError."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sitl.poll() is not None:
            raise RuntimeError(f"{sitl.args[0]} exited with code {sitl.returncode} (see sitl.log)")
        with socket.socket() as probe:
            probe.settimeout(0.5)
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.5)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout:.0f} s")


def _start_sitl(args: argparse.Namespace) -> subprocess.Popen[bytes]:
    cmd = [args.sitl, "--model", "quad", "--speedup", "1", "-I0",
           "--home", f"{HOME.lat_deg},{HOME.lon_deg},{HOME.alt_m},0"]
    if args.defaults:
        cmd += ["--defaults", args.defaults]
    log = open(Path(args.workdir) / "sitl.log", "wb")  # noqa: SIM115 (child keeps it)
    return subprocess.Popen(cmd, cwd=args.workdir, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _fly(args: argparse.Namespace) -> dict[str, object]:
    cfg = BridgeConfig.for_fleet(1, max_speed=3.0, origin=HOME, url=f"tcp:127.0.0.1:{SITL_PORT}",
                                 autopilot="ardupilot", arm_timeout=args.arm_timeout)
    core = BridgeCore(cfg, arm_and_fly=True)
    stop, reports, events = threading.Event(), [], []
    hooks = RunnerHooks(on_report=reports.append, on_event=lambda e: events.append(e.message))
    thread = threading.Thread(target=run_bridge, kwargs={
        "config": cfg, "stop": stop, "core": core, "hooks": hooks, "arm_and_fly": True,
        "tlog_path": Path(args.workdir) / "sitl.tlog"}, daemon=True)
    thread.start()
    deadline = time.monotonic() + args.arm_timeout + 60
    while time.monotonic() < deadline:
        seq = core.sequence(1)
        if seq is not None and seq.phase in (Phase.FLYING, Phase.FAILED):
            break
        time.sleep(0.2)
    seq = core.sequence(1)
    flying = seq is not None and seq.phase == Phase.FLYING
    start = reports[-1] if flying and reports else None
    t_end = time.monotonic() + (args.fly if flying else 0)
    while time.monotonic() < t_end:  # fresh commands at 10 Hz (stale after 0.5 s)
        core.set_command(1, args.vx, args.vy, time.monotonic())
        time.sleep(0.1)
    moved = reports[-1] if flying else None
    t_zero = time.monotonic() + 4.0
    while time.monotonic() < t_zero:
        core.set_command(1, 0.0, 0.0, time.monotonic())
        time.sleep(0.1)
    stop.set()
    thread.join(timeout=10)
    out: dict[str, object] = {"flying": flying, "events": events[-30:], "counters": core.counters()}
    if start is not None and moved is not None:
        dt = moved.t - start.t
        out.update(dx=moved.x - start.x, dy=moved.y - start.y, seconds=dt,
                   speed_flying=math.hypot(moved.vx, moved.vy),
                   speed_after_zero=math.hypot(reports[-1].vx, reports[-1].vy),
                   altitude=-reports[-1].z)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sitl", required=True, help="the arducopter SITL binary")
    parser.add_argument("--defaults", help="a copter.parm defaults file for SITL")
    parser.add_argument("--workdir", required=True)
    parser.add_argument("--vx", type=float, default=1.0)
    parser.add_argument("--vy", type=float, default=0.5)
    parser.add_argument("--fly", type=float, default=8.0, help="s of commanded velocity")
    parser.add_argument("--arm-timeout", dest="arm_timeout", type=float, default=120.0)
    args = parser.parse_args(argv)
    sitl = _start_sitl(args)
    try:
        _wait_port(SITL_PORT, timeout=60, sitl=sitl)
        result = _fly(args)
    except Exception as exc:  # reported, not raised: the test prints it
        result = {"flying": False, "error": repr(exc)}
    finally:
        os.killpg(sitl.pid, signal.SIGKILL)
        sitl.wait(timeout=10)
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
