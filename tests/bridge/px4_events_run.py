"""Boot a REAL PX4 (SITL with SIH), fetch its event texts over MAVLink FTP, decode its EVENTs.

Run by ``test_px4_events_sitl.py`` inside private network and mount namespaces
(``unshare -n``, loopback up, then ``tests.sitl.netns.private_tmp_prefix``): PX4 keeps a UNIX
socket and a lock at ``/tmp/px4-sock-N`` / ``/tmp/px4_lock-N`` whatever the network
namespace, so a second PX4 instance 0 on the machine would take the first one's start-up
commands. The test gives this script a /tmp of its own with the working directory, the
checkout, the PX4 folder and the interpreter mounted back at their own paths (a CI clone may
live under /tmp); the script refuses to run when its mount namespace is its parent's.
Builds a runtime copy of the PX4 folder under ``--workdir`` with the harness's
``Px4Runtime`` (a read-only copy of the folder whose links arrived as plain files works),
starts ``px4 -i 0`` in its own process group and kills it by PID at the end. Talks to its
offboard/API link (PX4 sends to UDP 14540, listens on 14580) with the bridge's pieces:
``MetadataFetch`` (component metadata + MAVLink FTP), ``EventReceiver`` and
``EventCatalog``. A failure is reported in the RESULT line with the path it concerned and
the traceback.

ARM is sent as soon as the vehicle is heard (and every 0.5 s, at most ``--arm-tries`` times,
until refused) to provoke a refusal; REQUEST_EVENT for the earliest events checks that PX4
takes our REQUEST_EVENT frames (a bad CRC would be dropped silently), and for one far ahead
that it answers with RESPONSE_EVENT_ERROR (checks that message's CRC against a real one);
the metadata message that did not answer the fetch (COMPONENT_INFORMATION, mostly) is
requested once too.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import socket
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from shapeform.bridge.component_metadata import MetadataFetch  # noqa: E402
from shapeform.bridge.event_receiver import EventReceiver  # noqa: E402
from shapeform.bridge.mavlink_extra import (  # noqa: E402
    MAVLINK_MSG_ID_COMPONENT_INFORMATION,
    MAVLINK_MSG_ID_COMPONENT_METADATA,
    MAVLink_request_event_message,
)
from shapeform.bridge.packets import PacketEncoder, mavlink  # noqa: E402
from shapeform.bridge.px4_events import EventCatalog  # noqa: E402

from tests.sitl.harness import Px4Runtime  # noqa: E402

PX4_SENDS_TO, PX4_LISTENS_ON = 14540, 14580  # instance 0's offboard/API link
SYSID, COMPID = 1, 1  # PX4 instance 0
HOME = {"PX4_HOME_LAT": "47.397742", "PX4_HOME_LON": "8.545594"}
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
UNAVAILABLE = 40_000  # an event sequence far ahead of any boot's


def require_private_mounts() -> None:
    """Refuse to start PX4 unless /tmp is this process's own (its mount namespace is not
    its parent's): the test's ``private_tmp_prefix`` made it so."""
    if os.readlink("/proc/self/ns/mnt") == os.readlink(f"/proc/{os.getppid()}/ns/mnt"):
        raise RuntimeError(
            "not in a private mount namespace (run under tests.sitl.netns.private_tmp_prefix):"
            " refusing to start PX4 with the machine's /tmp"
        )


def start_px4(binary: Path, runtime: Path, workdir: Path) -> subprocess.Popen[bytes]:
    inst = workdir / "inst0"
    inst.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim", **HOME}
    log = open(workdir / "px4.log", "wb")  # noqa: SIM115 (the child keeps it)
    return subprocess.Popen(
        [str(binary), "-i", "0", "-d", str(runtime / "etc")],
        cwd=inst,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


class Tally:
    """Every frame classified by msgid: parsed, bad CRC, unknown (a local robust parser)."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.parsed: collections.Counter[str] = collections.Counter()
        self.bad: collections.Counter[str] = collections.Counter()
        self.unknown: collections.Counter[int] = collections.Counter()

    def feed(self, data: bytes) -> list[Any]:
        out = []
        msg = self.mav.parse_char(data)
        while msg is not None:
            buf = bytes(msg.get_msgbuf()) if hasattr(msg, "get_msgbuf") else b""
            if isinstance(msg, mavlink.MAVLink_bad_data):
                raw = bytes(msg.data)
                mid = int.from_bytes(raw[7:10], "little") if raw[:1] == b"\xfd" else -1
                self.bad[f"{mid}: {str(msg.reason)[:40]}"] += 1
            elif isinstance(msg, mavlink.MAVLink_unknown):
                self.unknown[int.from_bytes(buf[7:10], "little")] += 1
            else:
                self.parsed[msg.get_type()] += 1
                out.append(msg)
            msg = self.mav.parse_char(b"")
        return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    workdir = Path(args.workdir)
    require_private_mounts()
    runtime = Px4Runtime(workdir / "runtime", source=Path(args.px4))
    px4 = start_px4(runtime.px4, runtime.root, workdir)
    try:
        return talk(args, px4)
    finally:
        os.killpg(px4.pid, signal.SIGKILL)
        px4.wait(timeout=10)


class Session:
    """Our side of the link: heartbeats, ARM attempts, the metadata fetch, the event stream."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.enc = PacketEncoder(
            source_system=255, source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER
        )
        self.tally = Tally()
        self.fetch: MetadataFetch | None = None
        self.receiver = EventReceiver(SYSID, encoder=self.enc)
        self.events: list[Any] = []  # in order, once each (EventReceiver)
        self.receptions: collections.Counter[int] = collections.Counter()  # EVENTs by sequence
        self.acks: list[str] = []
        self.asked: dict[int, int] = {}  # sequence re-requested -> receptions before asking
        self.event_errors: list[dict[str, int]] = []
        self.statustexts: list[str] = []
        self.arm_tries, self.next_arm, self.next_hb, self.refused = 0, 0.0, 0.0, False
        self.disarmed = False

    def due(self, now: float) -> list[bytes]:
        out: list[bytes] = []
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            out.append(self.enc.heartbeat(mav_type=self.args.heartbeat_type))
        if self.fetch is None:
            return out
        out += self.fetch.step(now)
        if self.fetch.done and not self.asked and self.events:
            # re-ask the earliest events, and one PX4 cannot have (RESPONSE_EVENT_ERROR)
            for seq in sorted({0, self.events[0].sequence, UNAVAILABLE}):
                self.asked[seq] = self.receptions[seq]
                out.append(self.enc.pack(MAVLink_request_event_message(SYSID, COMPID, seq, seq)))
            other = (
                MAVLINK_MSG_ID_COMPONENT_INFORMATION
                if self.fetch.answered_by == "COMPONENT_METADATA"
                else MAVLINK_MSG_ID_COMPONENT_METADATA
            )
            out.append(self.enc.request_message(target_system=SYSID, message_id=other))
        if (
            not (self.refused or self.disarmed)
            and self.arm_tries < self.args.arm_tries
            and now >= self.next_arm
        ):
            self.arm_tries, self.next_arm = self.arm_tries + 1, now + 0.5
            out.append(self.enc.arm(target_system=SYSID))
        return out + self.receiver.step(now)

    def use(self, msg: Any, now: float) -> list[bytes]:
        if msg.get_srcSystem() != SYSID:
            return []
        kind = msg.get_type()
        if self.fetch is None and kind == "HEARTBEAT":
            self.fetch = MetadataFetch(SYSID, encoder=self.enc, now=now)
        if self.fetch is not None:
            self.fetch.on_message(msg, now)
        if kind == "EVENT":
            self.receptions[int(msg.sequence)] += 1
        elif kind == "STATUSTEXT":
            self.statustexts.append(f"{msg.severity}: {msg.text}")
        elif kind == "RESPONSE_EVENT_ERROR":
            self.event_errors.append(
                {
                    "sequence": msg.sequence,
                    "reason": msg.reason,
                    "oldest": msg.sequence_oldest_available,
                }
            )
        elif kind == "COMMAND_ACK" and msg.command == ARM and self.arm_tries and not self.disarmed:
            self.acks.append(mavlink.enums["MAV_RESULT"][msg.result].name)
            if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                self.refused = True
            else:  # armed: too late to be refused; disarm (once: its ACK is an ARM ACK too)
                self.disarmed = True
                return [self.enc.arm(target_system=SYSID, arm=False)]
        self.events += self.receiver.on_message(msg, now)
        return []

    def finished(self, elapsed: float) -> bool:
        return (
            self.fetch is not None
            and self.fetch.done
            and bool(self.asked)
            and (self.refused or self.disarmed or self.arm_tries >= self.args.arm_tries)
            and elapsed > self.args.min_seconds
        )


def talk(args: argparse.Namespace, px4: subprocess.Popen[bytes]) -> dict[str, Any]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", PX4_SENDS_TO))
    sock.settimeout(0.005)
    session = Session(args)
    t0 = time.monotonic()
    while time.monotonic() - t0 < args.seconds and px4.poll() is None:
        now = time.monotonic()
        for frame in session.due(now):
            sock.sendto(frame, ("127.0.0.1", PX4_LISTENS_ON))
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        for msg in session.tally.feed(data):
            for frame in session.use(msg, now):
                sock.sendto(frame, ("127.0.0.1", PX4_LISTENS_ON))
        if session.finished(now - t0):
            break
    sock.close()
    return summary(session, time.monotonic() - t0, px4.poll())


def summary(s: Session, seconds: float, px4_exit: int | None) -> dict[str, Any]:
    fetch = s.fetch
    catalog: EventCatalog | None = fetch.catalog if fetch is not None else None
    decoded = []
    for e in s.events if catalog is not None else []:
        d = catalog.decode(e)
        decoded.append(
            {
                "seq": d.sequence,
                "t_ms": d.time_boot_ms,
                "id": f"0x{d.event_id:08x}",
                "name": d.name,
                "level": d.external_level,
                "text": d.text,
            }
        )
    return {
        "seconds": round(seconds, 2),
        "px4_exit": px4_exit,
        "metadata": None
        if fetch is None
        else {
            "error": fetch.error,
            "answered_by": fetch.answered_by,
            "seconds": None if fetch.finished is None else round(fetch.finished - fetch.started, 3),
            "requests": fetch.requests_sent,
            "files": [vars(f) for f in fetch.files],
            "catalog_events": len(catalog) if catalog is not None else 0,
        },
        "events": decoded,
        "event_receptions": {str(q): n for q, n in sorted(s.receptions.items())},
        "catalog_counts": catalog.counts.as_dict() if catalog is not None else None,
        "receiver": s.receiver.counts.as_dict(),
        "arm_acks": s.acks,
        "asked": {str(q): {"before": n, "after": s.receptions[q] - n} for q, n in s.asked.items()},
        "event_errors": s.event_errors,
        "statustexts": s.statustexts,
        "parsed": dict(s.tally.parsed),
        "bad_frames": dict(s.tally.bad),
        "unknown_ids": {str(k): v for k, v in sorted(s.tally.unknown.items())},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--px4", required=True, help="the PX4 SITL folder (bin/, etc/, links.txt)")
    parser.add_argument("--workdir", required=True)
    parser.add_argument("--seconds", type=float, default=40.0, help="give up after this long")
    parser.add_argument(
        "--min-seconds",
        dest="min_seconds",
        type=float,
        default=8.0,
        help="listen at least this long (boot events)",
    )
    parser.add_argument("--arm-tries", dest="arm_tries", type=int, default=10)
    parser.add_argument(
        "--heartbeat-type",
        dest="heartbeat_type",
        type=int,
        default=mavlink.MAV_TYPE_GCS,
        help="MAV_TYPE of our heartbeat",
    )
    args = parser.parse_args(argv)
    try:
        result = run(args)
    except Exception as exc:  # reported, not raised: the test prints it
        result = {
            "error": repr(exc),
            "path": getattr(exc, "filename", None),
            "traceback": traceback.format_exc(),
        }
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
