"""Reading an MCAP file without its summary: a recorder killed mid-run leaves the data
section cut anywhere, possibly inside a chunk.

`scan` walks the record framing (opcode u8, length u64) from the start and stops at the
first record that does not fit in the file: everything before it is complete records,
everything after is reported as unreadable. Complete chunks are decompressed and their
CRC checked (a corrupt one is skipped and reported, as is any other record that does
not parse); their schema and channel records, and the top-level attachments and metadata,
are collected. `iter_messages` then yields
the messages of every good chunk in log-time order, merging chunks by their start times
with a heap as mcap's own indexed reader does (memory: the overlapping chunks only).

Only mcap 1.6's public record classes are used (`mcap.records`, `mcap.stream_reader`).
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from shapeform.recording.errors import NotAnMcapFileError

__all__ = [
    "MAGIC",
    "MAX_CHUNK_BYTES",
    "Salvage",
    "ChunkRef",
    "scan",
    "iter_messages",
    "check_magic",
    "chunk_records",
    "read_chunk",
    "UNREADABLE",
]

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_HEAD = struct.Struct("<BQ")
#: The largest uncompressed chunk read (bytes): the recorder writes 1 MiB chunks, so a
#: larger claim is a damaged header, refused before zstd allocates it.
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: What mcap's record classes, zstd and the framing raise on bytes that do not parse.
UNREADABLE = (McapError, struct.error, ValueError, zstandard.ZstdError, EOFError, MemoryError)


@dataclass(frozen=True)
class ChunkRef:
    """A complete, readable chunk: file offset of its record and its log-time range."""

    offset: int
    start_time: int
    end_time: int


@dataclass
class Salvage:
    """What a linear scan found in a file."""

    size_bytes: int
    readable_bytes: int = 0  # end of the last complete record
    footer_found: bool = False
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    corrupt_chunks: list[tuple[int, str]] = field(default_factory=list)  # (offset, reason)
    orphan_messages: int = 0  # messages whose channel record was lost
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)

    @property
    def unreadable_bytes(self) -> int:
        return self.size_bytes - self.readable_bytes


def check_magic(head: bytes, path: str | os.PathLike[str]) -> None:
    """Raises `NotAnMcapFileError` unless `head` is the MCAP magic or a prefix of it."""
    if not MAGIC.startswith(head[: len(MAGIC)]):
        raise NotAnMcapFileError(
            f"{path}: not an MCAP file (expected magic {MAGIC!r}, found {head[:8]!r})"
        )


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records inside a chunk; raises `McapError` on a bad CRC or compression, or
    records that do not parse."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise McapError(
            f"chunk claims {chunk.uncompressed_size} bytes uncompressed, more than the "
            f"{MAX_CHUNK_BYTES} read"
        )
    if chunk.compression == "zstd":
        try:
            data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            raise McapError(f"zstd: {exc}") from exc
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    records: list[McapRecord] = []
    try:
        records.extend(StreamReader(io.BytesIO(data), skip_magic=True).records)
    except EndOfFile:
        pass
    except UNREADABLE as exc:  # a chunk written with CRC 0 (unchecked) and damaged since
        raise McapError(f"chunk records do not parse: {exc}") from exc
    return records


def scan(path: str | os.PathLike[str]) -> Salvage:
    """Scans `path` from the start; see the module docstring."""
    with open(Path(path), "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(len(MAGIC))
        check_magic(head, path)
        found = Salvage(size_bytes=size)
        if len(head) < len(MAGIC):
            return found
        pos = len(MAGIC)
        while pos + _HEAD.size <= size:
            f.seek(pos)
            opcode, length = _HEAD.unpack(f.read(_HEAD.size))
            end = pos + _HEAD.size + length
            if end > size:
                break
            if opcode == Opcode.FOOTER:
                found.footer_found = True
                break
            try:
                _take(found, f, pos, opcode, length)
            except UNREADABLE as exc:
                found.corrupt_chunks.append((pos, f"record opcode {opcode:#x}: {exc}"))
            pos = end
        found.readable_bytes = pos
        return found


def _take(found: Salvage, f: IO[bytes], pos: int, opcode: int, length: int) -> None:
    if opcode == Opcode.CHUNK:
        _take_chunk(found, f, pos)
    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.ATTACHMENT, Opcode.METADATA):
        body = ReadDataStream(io.BytesIO(f.read(length)))
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(body)
            found.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(body)
            found.channels[channel.id] = channel
        elif opcode == Opcode.ATTACHMENT:
            found.attachments.append(Attachment.read(body))
        else:
            found.metadata.append(Metadata.read(body))


def read_chunk(f: IO[bytes], offset: int) -> Chunk:
    """The chunk record at file offset ``offset`` (its opcode byte)."""
    f.seek(offset + _HEAD.size)
    return Chunk.read(ReadDataStream(f))


def _take_chunk(found: Salvage, f: IO[bytes], pos: int) -> None:
    try:
        chunk = read_chunk(f, pos)
        records = chunk_records(chunk)
    except UNREADABLE as exc:
        found.corrupt_chunks.append((pos, str(exc)))
        return
    for record in records:
        if isinstance(record, Message):
            if record.channel_id in found.channels:
                found.counts[record.channel_id] = found.counts.get(record.channel_id, 0) + 1
            else:
                found.orphan_messages += 1
        elif isinstance(record, Schema):
            found.schemas[record.id] = record
        elif isinstance(record, Channel):
            found.channels[record.id] = record
    times = [r.log_time for r in records if isinstance(r, Message)]  # the header's are not CRC'd
    start, end = (
        (min(times), max(times)) if times else (chunk.message_start_time, chunk.message_end_time)
    )
    found.chunks.append(ChunkRef(pos, start, end))


def iter_messages(
    path: str | os.PathLike[str],
    found: Salvage,
    *,
    topics: Collection[str] | None = None,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Messages of the good chunks `scan` found, in log-time order (ties: file order)."""
    heap: list[tuple[int, int, int, Message | None]] = [
        (c.start_time, c.offset, -1, None) for c in found.chunks
    ]
    heapq.heapify(heap)
    with open(Path(path), "rb") as f:
        while heap:
            _, offset, _, message = heapq.heappop(heap)
            if message is not None:
                channel = found.channels[message.channel_id]
                yield found.schemas.get(channel.schema_id), channel, message
                continue
            for i, record in enumerate(chunk_records(read_chunk(f, offset))):
                if not isinstance(record, Message) or record.channel_id not in found.channels:
                    continue
                if topics is None or found.channels[record.channel_id].topic in topics:
                    heapq.heappush(heap, (record.log_time, offset, i, record))
