"""What the bridge sends, as a plain pymavlink endpoint hears it (not a fake autopilot).

``MavlinkSink`` opens ``mavutil.mavlink_connection("udpin:127.0.0.1:0")`` (an ephemeral
loopback port, so no port race) and records every message pymavlink decodes, with CRC
checks (robust parsing: garbage and bad CRCs come back as BAD_DATA and are counted), the
raw frame and the monotonic time it arrived. ``MAVLINK20=1`` is set before ``mavutil`` is
imported, as DESIGN.md §3 requires for MAVLink 2 parsing.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from types import TracebackType  # noqa: E402
from typing import Any  # noqa: E402

from pymavlink import mavutil  # noqa: E402

__all__ = ["Heard", "MavlinkSink", "max_gap", "rate"]


@dataclass(frozen=True)
class Heard:
    t: float  # s, time.monotonic() when pymavlink decoded it
    msg: Any  # the pymavlink message
    raw: bytes  # the frame as received


def max_gap(times: list[float]) -> float:
    """Longest interval between consecutive times (s); 0 for fewer than two."""
    return max((b - a for a, b in zip(times, times[1:], strict=False)), default=0.0)


def rate(times: list[float]) -> float:
    """Messages per second over the span of ``times``."""
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0


class MavlinkSink:
    """A pymavlink udpin endpoint on 127.0.0.1 recording in a thread; a ``with`` block."""

    def __init__(self, *, lifetime: float = 120.0) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250)
        self.port = int(self.conn.port.getsockname()[1])
        self.heard: list[Heard] = []
        self.bad_data = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._deadline = time.monotonic() + lifetime
        self._thread = threading.Thread(target=self._run, name="mavlink-sink", daemon=True)

    @property
    def bridge_url(self) -> str:
        """What the bridge is given as ``--mavlink``."""
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self) -> None:
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            msg = self.conn.recv_msg()
            if msg is None:
                self.conn.select(0.02)
                continue
            with self._lock:
                if msg.get_type() == "BAD_DATA":
                    self.bad_data += 1
                else:
                    self.heard.append(Heard(time.monotonic(), msg, bytes(msg.get_msgbuf())))

    def of(self, msg_type: str, *, target: int | None = None, since: float = 0.0) -> list[Heard]:
        """Messages of one type (and target_system), heard at or after ``since``."""
        with self._lock:
            return [h for h in self.heard if h.msg.get_type() == msg_type and h.t >= since
                    and (target is None or getattr(h.msg, "target_system", None) == target)]

    def __enter__(self) -> MavlinkSink:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.conn.close()
