"""MAVLink links as byte pipes (pymavlink connection strings), and the ``.tlog`` writer.

A ``Link`` opens any pymavlink connection string (``udpin:``, ``udpout:``, ``tcp:``,
``tcpin:``, a serial device, ...) with ``mavutil.mavlink_connection`` but uses it only to
move bytes: parsing, counting and logging stay in the bridge, so that garbage and bad
CRCs are seen and counted rather than hidden. ``LinkSet`` waits on all links at once.

A tlog is a sequence of [8-byte big-endian microseconds since the Unix epoch][one raw
MAVLink packet], both directions interleaved, as QGroundControl and MAVProxy write it
and ``mavlogdump.py`` reads it.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType

from pymavlink import mavutil

from bridge.errors import BridgeError

__all__ = ["TlogWriter", "Link", "LinkSet", "LinkError"]

_READ_SIZE = 65536


class LinkError(BridgeError):
    """A MAVLink link could not be opened."""


class TlogWriter:
    """Appends timestamped raw packets to a ``.tlog`` file (thread-safe)."""

    def __init__(self, path: str | os.PathLike[str], *,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self._clock = wall_clock
        self._lock = threading.Lock()
        self._file = open(self.path, "wb")  # noqa: SIM115  (closed in close())
        self.packets = 0

    def write(self, packet: bytes, *, t: float | None = None) -> None:
        """One packet, stamped ``t`` (s since the epoch; default: the wall clock now)."""
        stamp = int(round((self._clock() if t is None else t) * 1e6))
        with self._lock:
            self._file.write(struct.pack(">Q", stamp) + bytes(packet))
            self.packets += 1

    def write_all(self, packets: Iterable[bytes]) -> None:
        t = self._clock()
        for packet in packets:
            self.write(packet, t=t)

    def flush(self) -> None:
        with self._lock:
            self._file.flush()

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class Link:
    """One pymavlink connection, used for raw bytes in and out.

    A TCP client link closed by its peer is reopened (one attempt per ``reopen_period``);
    a ``tcpin:`` link closed by its peer goes back to listening.
    """

    def __init__(self, url: str, *, source_system: int, source_component: int,
                 reopen_period: float = 1.0) -> None:
        self.url = url
        self.reopen_period = reopen_period
        self.reopens = 0
        self.closed_by_peer = False
        self._ids = (source_system, source_component)
        self._next_reopen = 0.0
        self.is_stream = url.startswith(("tcp:", "tcpin:"))
        self._conn = self._open()

    def _open(self) -> mavutil.mavfile:
        try:
            return mavutil.mavlink_connection(
                self.url, source_system=self._ids[0], source_component=self._ids[1],
                dialect="common", autoreconnect=False, retries=0, reconnect_delay=0,
            )
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open MAVLink link {self.url!r}: {exc}") from exc

    def fileno(self) -> int | None:
        fd = getattr(self._conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def read(self) -> bytes:
        """Whatever is waiting (non-blocking); b"" when nothing is."""
        if self.closed_by_peer:
            return b""
        try:
            data = self._conn.recv(_READ_SIZE)
        except OSError:
            data = b""
            self.peer_closed()
        if not data:
            return b""
        return data.encode("latin-1") if isinstance(data, str) else bytes(data)

    def write(self, data: bytes) -> None:
        if self.closed_by_peer:
            return
        try:
            self._conn.write(data)
        except OSError:
            self.peer_closed()

    def peer_closed(self) -> None:
        """The peer closed a stream link (readable with nothing to read, or an error)."""
        if self.url.startswith("tcpin:"):
            port = getattr(self._conn, "port", None)
            if port is not None:  # back to accepting a new client
                port.close()
                self._conn.port = None
                self._conn.fd = self._conn.listen.fileno()
        elif self.is_stream:
            self.closed_by_peer = True

    def maybe_reopen(self, now: float) -> None:
        if not self.closed_by_peer or now < self._next_reopen:
            return
        self._next_reopen = now + self.reopen_period
        try:
            conn = self._open()
        except LinkError:
            return
        self.close()
        self._conn = conn
        self.closed_by_peer = False
        self.reopens += 1

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass


class LinkSet:
    """The bridge's links, one per distinct connection string; a context manager."""

    def __init__(self, urls: Iterable[str], *, source_system: int, source_component: int) -> None:
        self.links: dict[str, Link] = {}
        try:
            for url in dict.fromkeys(urls):
                self.links[url] = Link(url, source_system=source_system,
                                       source_component=source_component)
        except LinkError:
            self.close()
            raise

    def write(self, url: str, data: bytes) -> None:
        self.links[url].write(data)

    def poll(self, timeout: float) -> list[tuple[str, bytes]]:
        """Wait up to ``timeout`` s for input on any link; return (url, bytes) pairs."""
        now = time.monotonic()
        for link in self.links.values():
            link.maybe_reopen(now)
        live = [link for link in self.links.values() if not link.closed_by_peer]
        by_fd = {fd: link for link in live if (fd := link.fileno()) is not None}
        others = [link for link in live if link.fileno() is None]
        if by_fd:
            ready, _, _ = select.select(list(by_fd), [], [], max(0.0, timeout))
            candidates = [by_fd[fd] for fd in ready]
        else:
            time.sleep(max(0.0, min(timeout, 0.01)))
            candidates = []
        out = []
        for link in candidates + others:
            data = link.read()
            if data:
                out.append((link.url, data))
            elif link.is_stream and link in candidates and link.fileno() in ready:
                # Readable with nothing to read: EOF. (A tcpin: link that has just
                # accepted a client has a new fd, not in ``ready``, and is left alone.)
                link.peer_closed()
        return out

    def close(self) -> None:
        for link in self.links.values():
            link.close()

    def __enter__(self) -> LinkSet:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
