"""`read_run`: a shapeform MCAP file as the `analyze` and `replay` commands see it.

A file that ends with a valid footer is read through mcap's indexed reader
(`mcap.reader.make_reader` on a seekable file: summary, chunk indexes, CRCs checked); its
chunks are decompressed and CRC-checked once at open, since mcap checks them only while
iterating, where an error could not be reported as a skipped chunk. A file without a
footer (the recorder was killed), or whose summary or chunks are damaged, is read by
`recording.salvage`: every message of every good chunk, in log-time order, with
``truncated=True`` (no footer) and the number of unreadable bytes, or ``corrupt_chunks``;
`RunFile.cut_notice()` is the sentence to print. Bytes that are no MCAP at all raise
`NotAnMcapFileError`; anything else unreadable met later raises `CorruptRecordingError`
naming the file, never an mcap or zstd exception.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import msgspec
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from shapeform.protocols.keys import PREFIX, validate_fleet
from shapeform.recording import salvage
from shapeform.recording.errors import (
    CorruptRecordingError,
    FleetUnknownError,
    NotAnMcapFileError,
)
from shapeform.recording.gaps import GapReport
from shapeform.recording.names import (
    CHANNEL_META_DERIVED,
    META_GAPS,
    META_RUN,
    META_SCENARIO,
    SCENARIO_ATTACHMENT,
)

__all__ = [
    "read_run",
    "RunFile",
    "RunMessage",
    "ChannelInfo",
    "ScenarioInfo",
    "AttachmentInfo",
    "recorded_fleet",
]

_FOOTER_RECORD = 1 + 8 + 20  # opcode, length, summary_start u64, summary_offset_start u64, crc u32


class RunMessage(NamedTuple):
    """One recorded message."""

    topic: str
    schema_name: str | None  # None: channel without a schema
    log_time_ns: int  # receive time, ns since the Unix epoch
    publish_time_ns: int  # sender time, ns since the Unix epoch
    sequence: int  # sender's sequence number (mod 2**32)
    data: bytes  # the payload as received
    decoded: Any  # the payload as JSON, or None (not JSON, or decode=False)


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (one key expression, or a derived view)."""

    id: int
    topic: str
    schema_name: str | None
    schema_encoding: str | None
    message_encoding: str
    metadata: Mapping[str, str]
    message_count: int

    @property
    def derived(self) -> bool:
        """True for channels the recorder made (Foxglove views), not bus traffic."""
        return self.metadata.get(CHANNEL_META_DERIVED) == "true"


@dataclass(frozen=True)
class AttachmentInfo:
    name: str
    media_type: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class ScenarioInfo:
    """The scenario stored in the file."""

    name: str
    hash: str  # as the processes computed it
    toml_text: str | None  # None if the attachment is missing
    attachment_intact: bool  # attachment bytes match the recorded sha256
    overrides: Mapping[str, Any] | None = None  # command-line overrides; None: not stored
    fleet: str | None = None  # the key space recorded; None: not stored


@dataclass(frozen=True)
class RunFile:
    """A run file. Build it with `read_run`; iterating re-opens the file."""

    path: Path
    size_bytes: int
    truncated: bool
    readable_bytes: int
    channels: tuple[ChannelInfo, ...]
    metadata: Mapping[str, Mapping[str, str]]  # the last record of each name
    attachments: tuple[AttachmentInfo, ...]
    chunk_count: int  # readable chunks
    corrupt_chunks: int
    start_time_ns: int | None  # log-time range of the readable messages
    end_time_ns: int | None
    _salvage: salvage.Salvage | None = field(default=None, repr=False, compare=False)

    @property
    def unreadable_bytes(self) -> int:
        return self.size_bytes - self.readable_bytes

    @property
    def message_count(self) -> int:
        return sum(c.message_count for c in self.channels)

    def channel(self, topic: str) -> ChannelInfo | None:
        return next((c for c in self.channels if c.topic == topic), None)

    @property
    def scenario(self) -> ScenarioInfo | None:
        meta = self.metadata.get(META_SCENARIO)
        if meta is None:
            return None
        name = meta.get("attachment", SCENARIO_ATTACHMENT)
        found = next((a for a in self.attachments if a.name == name), None)
        intact = found is not None and hashlib.sha256(found.data).hexdigest() == meta.get(
            "attachment_sha256"
        )
        text = found.data.decode("utf-8", errors="replace") if found is not None else None
        return ScenarioInfo(
            meta.get("name", ""),
            meta.get("hash", ""),
            text,
            intact,
            overrides=_json_object(meta.get("overrides")),
            fleet=meta.get("fleet"),
        )

    @property
    def gaps(self) -> GapReport | None:
        """Sequence gaps written at close; None if the file was cut before."""
        meta = self.metadata.get(META_GAPS)
        return None if meta is None else GapReport.from_metadata(meta)

    @property
    def run(self) -> Mapping[str, str] | None:
        """``shapeform.run`` (written at close); None if the file was cut before."""
        return self.metadata.get(META_RUN)

    def cut_notice(self) -> str | None:
        """A sentence saying that (and where) the file was cut, or None if it is whole."""
        if not self.truncated and not self.corrupt_chunks:
            return None
        parts = []
        if self.truncated:
            parts.append(
                f"{self.path} was cut (no valid footer: the recorder did not close it): the "
                f"last {self.unreadable_bytes} of {self.size_bytes} bytes are not a complete "
                f"record; read {self.message_count} messages from "
                f"{self.chunk_count} complete chunks"
            )
            missing = [n for n in (META_GAPS, META_RUN) if n not in self.metadata]
            if missing:
                parts.append(f"closing metadata missing: {', '.join(missing)}")
        if self.corrupt_chunks:
            parts.append(f"{self.corrupt_chunks} corrupt chunk(s) skipped")
        return "; ".join(parts)

    def iter_messages(
        self, *, topics: Collection[str] | None = None, decode: bool = True
    ) -> Iterator[RunMessage]:
        """Messages in log-time order; `topics` limits them, `decode` parses the JSON."""
        decoder = msgspec.json.Decoder()
        for schema, channel, message in self._iter_raw(topics):
            decoded = None
            if decode:
                try:
                    decoded = decoder.decode(message.data)
                except msgspec.DecodeError:
                    decoded = None
            yield RunMessage(
                channel.topic,
                schema.name if schema is not None else None,
                message.log_time,
                message.publish_time,
                message.sequence,
                message.data,
                decoded,
            )

    def _iter_raw(
        self, topics: Collection[str] | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        try:
            yield from self._iter_unchecked(topics)
        except salvage.UNREADABLE as exc:  # e.g. the file changed after it was opened
            raise CorruptRecordingError(f"{self.path}: unreadable record: {exc}") from None

    def _iter_unchecked(
        self, topics: Collection[str] | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        if self._salvage is not None:
            yield from salvage.iter_messages(self.path, self._salvage, topics=topics)
            return
        with open(self.path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            wanted = None if topics is None else list(topics)
            yield from reader.iter_messages(topics=wanted, log_time_order=True)


def read_run(path: str | os.PathLike[str]) -> RunFile:
    """Opens a run file: indexed if it has a footer and every chunk is sound, salvaged
    (``truncated`` without a footer, ``corrupt_chunks`` counted) if not.

    Raises `NotAnMcapFileError` if ``path`` is a directory or does not start with the
    MCAP magic; ``OSError`` if it cannot be opened.
    """
    path = Path(path)
    if path.is_dir():
        raise NotAnMcapFileError(f"{path}: is a directory, not an MCAP file")
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        salvage.check_magic(f.read(len(salvage.MAGIC)), path)
        footer = _has_footer(f, size)
        if footer:
            try:
                return _read_indexed(path, f, size)
            except (*salvage.UNREADABLE, KeyError):
                pass  # a damaged summary or chunk: read it linearly instead
    return _read_salvaged(path, size, truncated=not footer)


def _has_footer(f: IO[bytes], size: int) -> bool:
    magic = len(salvage.MAGIC)
    if size < 2 * magic + _FOOTER_RECORD:
        return False
    f.seek(size - magic - _FOOTER_RECORD)
    tail = f.read(_FOOTER_RECORD + magic)
    opcode, length = struct.unpack_from("<BQ", tail)
    return tail[-magic:] == salvage.MAGIC and opcode == 0x02 and length == 20


def _read_indexed(path: Path, f: IO[bytes], size: int) -> RunFile:
    f.seek(0)
    reader = make_reader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None:
        raise McapError("footer without summary")
    counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}
    attachments = list(reader.iter_attachments())
    metadata = list(reader.iter_metadata())
    chunks = summary.chunk_indexes
    for index in chunks:  # raises McapError for a bad CRC or zstd frame
        salvage.chunk_records(salvage.read_chunk(f, index.chunk_start_offset))
    return RunFile(
        path=path,
        size_bytes=size,
        truncated=False,
        readable_bytes=size,
        channels=_channels(summary.schemas, summary.channels, counts),
        metadata=_metadata(metadata),
        attachments=_attachments(attachments),
        chunk_count=len(chunks),
        corrupt_chunks=0,
        start_time_ns=min((c.message_start_time for c in chunks), default=None),
        end_time_ns=max((c.message_end_time for c in chunks), default=None),
    )


def _read_salvaged(path: Path, size: int, *, truncated: bool) -> RunFile:
    found = salvage.scan(path)
    return RunFile(
        path=path,
        size_bytes=size,
        truncated=truncated,
        readable_bytes=found.readable_bytes,
        channels=_channels(found.schemas, found.channels, found.counts),
        metadata=_metadata(found.metadata),
        attachments=_attachments(found.attachments),
        chunk_count=len(found.chunks),
        corrupt_chunks=len(found.corrupt_chunks),
        start_time_ns=min((c.start_time for c in found.chunks), default=None),
        end_time_ns=max((c.end_time for c in found.chunks), default=None),
        _salvage=found,
    )


def _channels(
    schemas: Mapping[int, Schema], channels: Mapping[int, Channel], counts: Mapping[int, int]
) -> tuple[ChannelInfo, ...]:
    out = []
    for cid in sorted(channels):
        channel = channels[cid]
        schema = schemas.get(channel.schema_id)
        out.append(
            ChannelInfo(
                id=cid,
                topic=channel.topic,
                schema_name=schema.name if schema is not None else None,
                schema_encoding=schema.encoding if schema is not None else None,
                message_encoding=channel.message_encoding,
                metadata=dict(channel.metadata),
                message_count=counts.get(cid, 0),
            )
        )
    return tuple(out)


def _json_object(text: str | None) -> dict[str, Any] | None:
    """A JSON object stored as a metadata string; None if absent or not an object."""
    if text is None:
        return None
    try:
        value = json.loads(text)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def _metadata(records: list[Metadata]) -> dict[str, dict[str, str]]:
    return {m.name: dict(m.metadata) for m in records}


def _attachments(records: list[Attachment]) -> tuple[AttachmentInfo, ...]:
    return tuple(AttachmentInfo(a.name, a.media_type, a.log_time, a.data) for a in records)


def recorded_fleet(run: RunFile) -> str:
    """The fleet a file recorded: stored with the scenario, else the one fleet its topics
    share. Raises FleetUnknownError when neither says."""
    stored = run.scenario.fleet if run.scenario is not None else None
    if stored:
        return validate_fleet(stored)
    fleets = {
        parts[1]
        for c in run.channels
        if not c.derived and len(parts := c.topic.split("/")) > 2 and parts[0] == PREFIX
    }
    if len(fleets) != 1:
        raise FleetUnknownError(
            f"{run.path}: cannot tell the recorded fleet: no fleet stored with the scenario "
            f"and the topics name {len(fleets)} fleets ({', '.join(sorted(fleets)) or 'none'}), "
            "not one"
        )
    return validate_fleet(fleets.pop())
