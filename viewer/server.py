"""`ViewServer`: the Foxglove WebSocket server of the view (the Foxglove SDK's, protocol
subprotocol ``foxglove.sdk.v1``; the SDK 0.30 refuses the older ``foxglove.websocket.v1``
with HTTP 400), its channels and what it sends.

Slow clients never slow the view: the SDK queues at most ``backlog`` data messages per
client and drops the oldest when that queue is full (a client whose control queue fills is
disconnected); the view's loop only hands each frame to the SDK, which sends from its own
threads. Clients that connect, disconnect, send invalid JSON or subscribe to unknown
channels are the SDK's to refuse; the view never hears of them. Channels live in the
server's own ``foxglove.Context``, so that nothing else in the process logs to them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from types import TracebackType

import foxglove
from shapeform.recording import foxglove as fx
from shapeform.viewer import outputs as out
from shapeform.viewer.endpoint import Endpoint
from shapeform.viewer.errors import ViewConfigError

__all__ = [
    "SUBPROTOCOL",
    "DEFAULT_BACKLOG",
    "ViewServer",
]

#: The WebSocket subprotocol the SDK's server speaks (checked against foxglove-sdk 0.30.3).
SUBPROTOCOL = "foxglove.sdk.v1"
#: Data messages queued per client before the oldest is dropped (~6 frames of 9 channels).
DEFAULT_BACKLOG = 64


def _scene_schema() -> foxglove.Schema:
    s = fx.SCENE_UPDATE
    return foxglove.Schema(name=s.name, encoding=s.encoding, data=s.data)


def _poses_schema() -> foxglove.Schema:
    s = fx.POSES_IN_FRAME
    return foxglove.Schema(name=s.name, encoding=s.encoding, data=s.data)


class ViewServer:
    """The view's WebSocket server and its channels (a ``with`` block; stops the server)."""

    def __init__(
        self,
        endpoint: Endpoint,
        *,
        name: str,
        backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        if backlog < 1:
            raise ViewConfigError(f"backlog must be >= 1 message, found {backlog}")
        self.context = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}
        ctx = self.context
        self.channels[out.POSES_TOPIC] = foxglove.Channel(
            out.POSES_TOPIC, schema=_poses_schema(), message_encoding="protobuf", context=ctx
        )
        for topic in out.SCENE_TOPICS:
            self.channels[topic] = foxglove.Channel(
                topic, schema=_scene_schema(), message_encoding="protobuf", context=ctx
            )
        for topic, (schema_name, struct) in out.JSON_CHANNELS.items():
            schema = foxglove.Schema(
                name=schema_name,
                encoding="jsonschema",
                data=json.dumps(out.json_schema(struct, schema_name)).encode(),
            )
            self.channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=ctx
            )
        self.sent = 0
        try:
            self.server = foxglove.start_server(
                name=name,
                host=endpoint.host,
                port=endpoint.port,
                context=ctx,
                message_backlog_size=backlog,
            )
        except Exception as exc:  # the SDK raises its own error types (port taken, bad host)
            raise ViewConfigError(
                f"--foxglove {endpoint.host}:{endpoint.port}: cannot start the server: {exc}"
            ) from None
        self.endpoint = endpoint

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return self.endpoint.url(self.port)

    def watched(self) -> bool:
        """True while a client subscribes to at least one channel."""
        return any(ch.has_sinks() for ch in self.channels.values())

    def publish(self, messages: Sequence[tuple[str, bytes]], *, log_time_ns: int) -> None:
        """Hand one frame to the SDK (it drops for slow clients, never blocks)."""
        for topic, payload in messages:
            channel = self.channels[topic]
            if channel.has_sinks():
                channel.log(payload, log_time=log_time_ns)
                self.sent += 1

    def close(self) -> None:
        self.server.stop()
        for channel in self.channels.values():
            channel.close()

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
