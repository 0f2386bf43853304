"""A Foxglove WebSocket client written against the protocol, not the server's code:
RFC 6455 framing over a plain socket (client frames masked), the Foxglove handshake
(subprotocol ``foxglove.sdk.v1``: the SDK 0.30 server refuses ``foxglove.websocket.v1``),
``serverInfo`` / ``advertise`` / ``subscribe`` JSON and binary Message Data (opcode 0x01,
uint32 subscription id, uint64 timestamp, payload; little-endian; docs/spec.md of
foxglove/ws-protocol). Messages are decoded with the schema each channel advertises:
protobuf through Google's protobuf runtime, JSON with ``json``.

Also the hostile clients of the tests: one that never reads, one that sends garbage.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from tests.recording.foxglove_decode import proto_decoder

__all__ = ["SUBPROTOCOL", "Received", "FoxgloveClient", "handshake", "send_frame"]

SUBPROTOCOL = "foxglove.sdk.v1"
_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


def send_frame(sock: socket.socket, opcode: int, data: bytes) -> None:
    """One masked client frame (FIN set)."""
    head = bytes([0x80 | opcode])
    n = len(data)
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 1 << 16:
        head += bytes([0x80 | 126]) + struct.pack(">H", n)
    else:
        head += bytes([0x80 | 127]) + struct.pack(">Q", n)
    mask = os.urandom(4)
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
    sock.sendall(head + mask + body)


def handshake(
    host: str, port: int, *, subprotocol: str | None = SUBPROTOCOL, timeout: float = 10.0
) -> tuple[socket.socket, int, dict[str, str], bytes]:
    """Open a WebSocket: (socket, HTTP status, response headers, bytes read past them)."""
    sock = socket.create_connection((host, port), timeout=timeout)
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [
        "GET / HTTP/1.1",
        f"Host: {host}:{port}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        f"Sec-WebSocket-Key: {key}",
        "Sec-WebSocket-Version: 13",
    ]
    if subprotocol is not None:
        lines.append(f"Sec-WebSocket-Protocol: {subprotocol}")
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = sock.recv(4096)
        if not chunk:
            break
        buf += chunk
    head, _, rest = buf.partition(b"\r\n\r\n")
    status_line, *header_lines = head.decode("latin-1").split("\r\n")
    status = int(status_line.split()[1])
    headers = {}
    for line in header_lines:
        name, _, value = line.partition(":")
        headers[name.strip().lower()] = value.strip()
    if status == 101:
        accept = base64.b64encode(hashlib.sha1(key.encode() + _GUID).digest()).decode()
        if headers.get("sec-websocket-accept") != accept:
            raise ConnectionError("bad Sec-WebSocket-Accept")
    return sock, status, headers, rest


@dataclass
class Received:
    topic: str
    log_time_ns: int  # the server's timestamp in the Message Data header
    recv_ns: int  # this client's wall clock when the frame was complete
    message: Any  # decoded: a protobuf message or a JSON object


@dataclass
class FoxgloveClient:
    """A reading client: handshake, then a thread that parses every server frame."""

    host: str
    port: int
    server_info: dict[str, Any] | None = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    received: list[Received] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    error: BaseException | None = None

    def __post_init__(self) -> None:
        self.sock, status, self.headers, self._buf = handshake(self.host, self.port)
        if status != 101 or self.headers.get("sec-websocket-protocol") != SUBPROTOCOL:
            raise ConnectionError(f"handshake refused: {status} {self.headers}")
        self._lock = threading.Lock()
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self._decoders: dict[int, Any] = {}
        self._changed = threading.Condition(self._lock)
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # -- framing ---------------------------------------------------------------------
    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> tuple[int, bytes]:
        b0, b1 = self._read(2)
        if b1 & 0x80:
            raise ConnectionError("server frames must not be masked")
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read(8))[0]
        return b0 & 0x0F, self._read(n)

    def _run(self) -> None:
        self.sock.settimeout(None)
        try:
            while not self._closed:
                opcode, data = self._frame()
                if opcode == 1:
                    self._on_json(json.loads(data))
                elif opcode == 2:
                    self._on_binary(data)
                elif opcode == 8:
                    return
                elif opcode == 9:
                    send_frame(self.sock, 10, data)
        except BaseException as exc:  # surfaced by the test
            if not self._closed:
                self.error = exc

    def _on_json(self, msg: dict[str, Any]) -> None:
        with self._changed:
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
            elif op == "unadvertise":
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)
            elif op == "status":
                self.statuses.append(msg)
            self._changed.notify_all()

    def _decoder(self, channel: dict[str, Any]) -> Any:
        if channel["encoding"] == "protobuf":
            return proto_decoder(channel["schemaName"], base64.b64decode(channel["schema"]))
        if channel["encoding"] == "json":
            return json.loads
        raise ValueError(f"unexpected encoding {channel['encoding']!r}")

    def _on_binary(self, data: bytes) -> None:
        recv_ns = time.time_ns()
        if data[0] != 0x01:
            return
        sub_id, log_ns = struct.unpack_from("<IQ", data, 1)
        with self._changed:
            cid = self._subs[sub_id]
            channel = self.channels[cid]
            decode = self._decoders.setdefault(cid, self._decoder(channel))
            self.received.append(Received(channel["topic"], log_ns, recv_ns, decode(data[13:])))
            self._changed.notify_all()

    # -- requests --------------------------------------------------------------------
    def wait_channels(self, topics: set[str], *, timeout: float) -> dict[str, dict[str, Any]]:
        """Wait until every topic is advertised; topic -> channel."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                by_topic = {c["topic"]: c for c in self.channels.values()}
                if topics <= set(by_topic):
                    return by_topic
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None:
                    raise TimeoutError(f"advertised {sorted(by_topic)}, not {sorted(topics)}")
                self._changed.wait(left)

    def subscribe(self, topics: set[str], *, timeout: float = 30.0) -> None:
        by_topic = self.wait_channels(topics, timeout=timeout)
        subs = []
        with self._lock:
            for topic in sorted(topics):
                sub_id = len(self._subs) + 1
                self._subs[sub_id] = by_topic[topic]["id"]
                subs.append({"id": sub_id, "channelId": by_topic[topic]["id"]})
        send_frame(self.sock, 1, json.dumps({"op": "subscribe", "subscriptions": subs}).encode())

    def messages(self, topic: str) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.topic == topic]

    def wait_messages(self, topic: str, count: int, *, timeout: float) -> list[Received]:
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                found = [r for r in self.received if r.topic == topic]
                if len(found) >= count:
                    return found
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None:
                    raise TimeoutError(f"{len(found)} messages on {topic}, wanted {count}")
                self._changed.wait(left)

    def close(self) -> None:
        self._closed = True
        try:
            send_frame(self.sock, 8, struct.pack(">H", 1000))
        except OSError:
            pass
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        self._thread.join(timeout=5)
