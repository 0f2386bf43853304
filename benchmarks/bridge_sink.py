"""The vehicles' end of the bridge benchmark: a UDP socket that hears every setpoint.

Run as its own process by ``bridge_gaps.py`` (so that it shares no interpreter lock with
the command publisher): binds ``udpin`` on 127.0.0.1 (an ephemeral port, printed as
``port P``), announces each sysid as an armed ArduCopter in GUIDED 10 m up (HEARTBEAT and
GLOBAL_POSITION_INT at 2 Hz, so that the bridge streams commands, not "not flying"
zeros), and records each datagram with the monotonic time it arrived. Parsing waits for
the end (pymavlink, CRC checked): then it writes, per sysid, the arrival times and the
``time_boot_ms`` of every SET_POSITION_TARGET_LOCAL_NED, as JSON to ``--out``.

Usage: ``python benchmarks/bridge_sink.py --sysids N --seconds S --out FILE``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["main"]

ANNOUNCE_S = 0.5


def _announcements(n: int) -> list[bytes]:
    out = []
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    for sysid in range(1, n + 1):
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        hb = mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            4,  # ArduCopter GUIDED
            mavlink.MAV_STATE_ACTIVE,
        )
        gpi = mav.global_position_int_encode(0, 473977420, 85455940, 498000, 10000, 0, 0, 0, 0)
        out += [hb.pack(mav), gpi.pack(mav)]
    return out


def _record(sock: socket.socket, n: int, seconds: float) -> list[tuple[float, bytes]]:
    heard: list[tuple[float, bytes]] = []
    announce, peer, next_announce = _announcements(n), None, 0.0
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    end = time.monotonic() + seconds
    sock.settimeout(0.02)
    while not stop[0] and time.monotonic() < end:
        now = time.monotonic()
        if peer is not None and now >= next_announce:
            next_announce = now + ANNOUNCE_S
            for frame in announce:
                sock.sendto(frame, peer)
        try:
            data, peer = sock.recvfrom(65536)
        except TimeoutError:
            continue
        heard.append((time.monotonic(), data))
    return heard


def _setpoints(heard: list[tuple[float, bytes]]) -> dict[str, list[tuple[float, int]]]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out: dict[str, list[tuple[float, int]]] = {}
    for t, data in heard:
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                out.setdefault(str(msg.target_system), []).append((t, int(msg.time_boot_ms)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sysids", type=int, required=True)
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        sock.bind(("127.0.0.1", 0))
        print(f"port {sock.getsockname()[1]}", flush=True)
        heard = _record(sock, args.sysids, args.seconds)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump({"datagrams": len(heard), "setpoints": _setpoints(heard)}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
