"""`RunWriter`: one shapeform run as an MCAP file (DESIGN.md §3, "MCAP").

A thin layer over `mcap.writer.Writer` (mcap 1.6) that fixes the file's conventions:

* zstd-compressed chunks of at most `chunk_size` bytes, and a chunk closed at least every
  `flush_interval_ns` of the injected monotonic clock: `Writer.flush()` (public in mcap
  1.6) finalizes the open chunk, writes it with its message indexes and flushes the
  stream, so a killed recorder loses at most the open chunk;
* one channel per topic (the Zenoh key expression), message encoding ``json``, schema
  encoding ``jsonschema``; the derived Foxglove views are protobuf on the Foxglove SDK's
  schemas (`register_encoded_channel`);
* the scenario stored as the attachment ``scenario.toml`` plus the metadata
  ``shapeform.scenario``; ``shapeform.run`` and any registered close-time metadata
  (``shapeform.gaps``) written when the file is closed, also when closing on an exception.

Not thread-safe: one thread writes (the `Recorder`'s writer thread).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.writer import CompressionType, Writer
from shapeform.recording.errors import ChannelError, RecordConfigError, WriterStateError
from shapeform.recording.names import (
    MESSAGE_ENCODING,
    META_RUN,
    META_SCENARIO,
    PROFILE,
    SCENARIO_ATTACHMENT,
    SCENARIO_MEDIA_TYPE,
    SCHEMA_ENCODING,
)

__all__ = [
    "RunWriter",
    "MetadataProvider",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_INTERVAL_NS",
    "LIBRARY",
]

#: Uncompressed chunk size that closes a chunk early, bytes.
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: Longest time a chunk stays open, ns of the monotonic clock. Half a second, so that the
#: "at least once a second" promise holds with the recorder's idle wake-up added.
DEFAULT_FLUSH_INTERVAL_NS = 500_000_000
#: MCAP header `library` field.
LIBRARY = "shapeform-recorder"

_U64 = 1 << 64
_U32_MASK = 0xFFFFFFFF

#: Returns metadata (string to string) at close time.
MetadataProvider = Callable[[], Mapping[str, str]]


class RunWriter:
    """Writes one run. Use as a context manager, or call `start()` and `close()`.

    Args:
        output: a path (the file is created or truncated) or a binary stream (left open).
        chunk_size: uncompressed bytes after which a chunk is closed.
        flush_interval_ns: a chunk is closed at the first `write` or `flush_if_due` at least
            this long (monotonic clock) after the previous flush.
        clock: monotonic clock, ns (inject a fake one in tests).
        wall_clock: wall clock for the run's start/end and attachment times, ns since the
            Unix epoch.
        fsync: fsync the file at close (paths only).
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS,
        clock: Callable[[], int] = time.monotonic_ns,
        wall_clock: Callable[[], int] = time.time_ns,
        fsync: bool = True,
    ) -> None:
        if chunk_size <= 0:
            raise RecordConfigError(f"chunk_size must be > 0 bytes, found {chunk_size}")
        if not 0 < flush_interval_ns <= 1_000_000_000:
            raise RecordConfigError(
                f"flush_interval_ns must be in (0, 1e9] (a chunk closes at least once a "
                f"second), found {flush_interval_ns}"
            )
        self._output = output
        self._chunk_size = chunk_size
        self._interval = flush_interval_ns
        self._clock = clock
        self._wall_clock = wall_clock
        self._fsync = fsync
        self._stream: IO[bytes] | None = None
        self._owns_stream = False
        self._writer: Writer | None = None
        self._closed = False
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._topics: dict[str, tuple[int, str, bytes]] = {}
        self._counts: dict[int, int] = {}
        self._providers: list[tuple[str, MetadataProvider]] = []
        self._last_flush = 0
        self._flushes = 0
        self._start_wall = 0
        self._first_log = -1
        self._last_log = -1

    # -- lifecycle ---------------------------------------------------------------

    def __enter__(self) -> RunWriter:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> RunWriter:
        """Opens the output and writes the MCAP magic and header."""
        if self._writer is not None or self._closed:
            raise WriterStateError("RunWriter.start() called twice")
        if isinstance(self._output, (str, os.PathLike)):
            self._stream = open(Path(self._output), "wb")  # closed in close()
            self._owns_stream = True
        else:
            self._stream = self._output
        self._writer = Writer(
            self._stream,
            chunk_size=self._chunk_size,
            compression=CompressionType.ZSTD,
        )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._start_wall = self._wall_clock()
        self._last_flush = self._clock()
        return self

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def is_open(self) -> bool:
        """Started and not yet closed."""
        return self._writer is not None

    def close(self) -> None:
        """Writes the close-time metadata, the summary and footer; closes an owned file.

        Idempotent. A failing metadata provider does not stop the file from being
        finished: its error is recorded in ``shapeform.run`` under ``close_errors``.
        """
        if self._closed:
            return
        self._closed = True
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            errors = self._write_close_metadata(writer)
            writer.add_metadata(META_RUN, self._run_metadata(errors))
            writer.finish()
        finally:
            self._close_stream()

    def _close_stream(self) -> None:
        stream = self._stream
        if stream is None or not self._owns_stream:
            return
        try:
            stream.flush()
            if self._fsync:
                os.fsync(stream.fileno())
        finally:
            stream.close()

    # -- channels and messages -----------------------------------------------------

    def register_channel(
        self,
        topic: str,
        schema_name: str | None,
        schema: Mapping[str, Any] | None,
        *,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Returns the channel id of `topic`, registering it (and its schema) on first use.

        `schema_name` and `schema` (a JSON Schema as a dict) are both given, or both None
        for a channel without a schema. Registering a topic again with the same schema
        returns the cached id; with a different one raises `ChannelError`.
        """
        if (schema_name is None) != (schema is None):
            raise ChannelError(
                f"topic {topic!r}: give both schema_name and schema, or neither "
                f"(found schema_name={schema_name!r}, schema {'set' if schema else 'None'})"
            )
        data = b"" if schema is None else json.dumps(schema, sort_keys=True).encode()
        cached = self._topics.get(topic)
        if cached is not None:
            channel_id, cached_name, cached_data = cached
            if (cached_name, cached_data) != (schema_name or "", data):
                raise ChannelError(
                    f"topic {topic!r} is registered with schema {cached_name!r}; "
                    f"found a different schema {schema_name!r}"
                )
            return channel_id
        writer = self._require_writer()
        schema_id = 0 if schema_name is None else self._schema_id(writer, schema_name, data)
        channel_id = writer.register_channel(
            topic, MESSAGE_ENCODING, schema_id, dict(metadata or {})
        )
        self._topics[topic] = (channel_id, schema_name or "", data)
        self._counts[channel_id] = 0
        return channel_id

    def register_encoded_channel(
        self,
        topic: str,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """`register_channel` for a channel that is not JSON: the recorder's Foxglove views
        (protobuf on the Foxglove SDK's schemas, ``recording.foxglove``). Registering a topic
        again with the same schema returns the cached id; with another raises `ChannelError`."""
        data = bytes(schema_data)
        cached = self._topics.get(topic)
        if cached is not None:
            channel_id, cached_name, cached_data = cached
            if (cached_name, cached_data) != (schema_name, data):
                raise ChannelError(
                    f"topic {topic!r} is registered with schema {cached_name!r}; "
                    f"found a different schema {schema_name!r}"
                )
            return channel_id
        writer = self._require_writer()
        schema_id = self._schema_id(writer, schema_name, data, encoding=schema_encoding)
        channel_id = writer.register_channel(
            topic, message_encoding, schema_id, dict(metadata or {})
        )
        self._topics[topic] = (channel_id, schema_name, data)
        self._counts[channel_id] = 0
        return channel_id

    def _schema_id(
        self, writer: Writer, name: str, data: bytes, *, encoding: str = SCHEMA_ENCODING
    ) -> int:
        key = (name, data)
        schema_id = self._schemas.get(key)
        if schema_id is None:
            schema_id = writer.register_schema(name, encoding, data)
            self._schemas[key] = schema_id
        return schema_id

    def channel_id(self, topic: str) -> int | None:
        """The channel id of a registered topic, or None."""
        cached = self._topics.get(topic)
        return None if cached is None else cached[0]

    def write(
        self,
        topic: str,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int,
    ) -> None:
        """Adds one message to the registered channel of `topic`.

        Args:
            payload: the message bytes as received (JSON).
            log_time_ns: receive time, ns since the Unix epoch.
            publish_time_ns: the sender's time, ns since the Unix epoch.
            sequence: the sender's sequence number; stored modulo 2**32 (the MCAP field
                is a uint32).
        """
        cached = self._topics.get(topic)
        if cached is None:
            raise ChannelError(f"topic {topic!r} has no channel; call register_channel first")
        self.write_to(
            cached[0],
            payload,
            log_time_ns=log_time_ns,
            publish_time_ns=publish_time_ns,
            sequence=sequence,
        )

    def write_to(
        self,
        channel_id: int,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int,
    ) -> None:
        """`write` by channel id (the id `register_channel` returned)."""
        writer = self._require_writer()
        if not (0 <= log_time_ns < _U64 and 0 <= publish_time_ns < _U64):
            raise RecordConfigError(
                f"channel {channel_id}: times must be ns in [0, 2**64), found "
                f"log_time_ns={log_time_ns}, publish_time_ns={publish_time_ns}"
            )
        writer.add_message(
            channel_id,
            log_time=log_time_ns,
            data=payload,
            publish_time=publish_time_ns,
            sequence=sequence & _U32_MASK,
        )
        self._counts[channel_id] += 1
        if self._first_log < 0 or log_time_ns < self._first_log:
            self._first_log = log_time_ns
        if log_time_ns > self._last_log:
            self._last_log = log_time_ns
        self.flush_if_due()

    def flush_if_due(self, now_ns: int | None = None) -> bool:
        """Closes the open chunk if the flush interval has passed; returns whether it did."""
        now = self._clock() if now_ns is None else now_ns
        if now - self._last_flush < self._interval:
            return False
        self.flush(now_ns=now)
        return True

    def flush(self, *, now_ns: int | None = None) -> None:
        """Closes the open chunk (if it holds messages) and flushes the stream now."""
        self._require_writer().flush()
        self._last_flush = self._clock() if now_ns is None else now_ns
        self._flushes += 1

    # -- scenario and metadata ---------------------------------------------------------

    def add_scenario(
        self,
        toml_text: str,
        sha: str,
        *,
        name: str | None = None,
        overrides: Mapping[str, Any] | None = None,
        fleet: str | None = None,
    ) -> None:
        """Stores the scenario file as attachment ``scenario.toml`` (media type
        ``application/toml``) and metadata ``shapeform.scenario`` {name, hash, ...}.

        `sha` is the scenario hash the processes put in their messages (as computed by
        the scenario package from the text *and* the command-line overrides); `name`
        defaults to the TOML's top-level ``name``. `overrides` (JSON-able, stored as the
        JSON string ``overrides``) let a reader rebuild the scenario the run used, and
        check it against `sha`; `fleet` is the key space recorded (``fleet``).
        """
        data = toml_text.encode("utf-8")
        if name is None:
            name = str(tomllib.loads(toml_text).get("name", ""))
        extra: dict[str, str] = {}
        if overrides is not None:
            extra["overrides"] = json.dumps(dict(overrides), sort_keys=True)
        if fleet is not None:
            extra["fleet"] = fleet
        writer = self._require_writer()
        now = self._wall_clock()
        writer.add_attachment(
            create_time=now,
            log_time=now,
            name=SCENARIO_ATTACHMENT,
            media_type=SCENARIO_MEDIA_TYPE,
            data=data,
        )
        writer.add_metadata(
            META_SCENARIO,
            {
                "name": name,
                "hash": sha,
                "attachment": SCENARIO_ATTACHMENT,
                "attachment_sha256": hashlib.sha256(data).hexdigest(),
                **extra,
            },
        )
        self.flush()  # durable now: a recorder killed later still has its scenario

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Writes a metadata record now."""
        self._require_writer().add_metadata(name, dict(data))

    def add_close_metadata(self, name: str, provider: MetadataProvider) -> None:
        """Calls `provider` at close and writes its map as metadata `name`.

        Providers named ``shapeform.run`` are merged into the writer's own run record.
        """
        self._providers.append((name, provider))

    def _write_close_metadata(self, writer: Writer) -> list[str]:
        errors: list[str] = []
        for name, provider in self._providers:
            if name == META_RUN:
                continue
            try:
                data = {str(k): str(v) for k, v in provider().items()}
            except Exception as exc:  # finishing the file matters more
                errors.append(f"{name}: {exc!r}")
                continue
            writer.add_metadata(name, data)
        return errors

    def _run_metadata(self, errors: list[str]) -> dict[str, str]:
        run = {
            "start_wall_ns": str(self._start_wall),
            "end_wall_ns": str(self._wall_clock()),
            "first_log_time_ns": str(max(self._first_log, 0)),
            "last_log_time_ns": str(max(self._last_log, 0)),
            "message_count": str(sum(self._counts.values())),
            "channel_count": str(len(self._topics)),
            "flushes": str(self._flushes),
        }
        for name, provider in self._providers:
            if name != META_RUN:
                continue
            try:
                run.update({str(k): str(v) for k, v in provider().items()})
            except Exception as exc:
                errors.append(f"{name}: {exc!r}")
        if errors:
            run["close_errors"] = json.dumps(errors)
        return run

    # -- counters --------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def counts_by_topic(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {topic: self._counts[cid] for topic, (cid, _, _) in self._topics.items()}

    def _require_writer(self) -> Writer:
        if self._writer is None:
            state = "closed" if self._closed else "not started"
            raise WriterStateError(f"RunWriter is {state}")
        return self._writer
