"""Exceptions of the recording contract (MCAP files). One base class; input errors also
derive from ValueError, misuse of a closed or unstarted object from RuntimeError."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = [
    "RecordingError",
    "ChannelError",
    "NotAnMcapFileError",
    "WriterStateError",
    "RecordConfigError",
    "CorruptRecordingError",
    "FleetUnknownError",
]


class RecordingError(ShapeformError):
    """Base class of every error raised by the `recording` package."""


class ChannelError(RecordingError, ValueError):
    """A topic is unknown to the writer, or re-registered with a different schema."""


class NotAnMcapFileError(RecordingError, ValueError):
    """A file given to the reader does not start with the MCAP magic."""


class WriterStateError(RecordingError, RuntimeError):
    """A writer or recorder was used after it was closed (or failed)."""


class RecordConfigError(RecordingError, ValueError):
    """A recorder or writer setting or argument that cannot work (the message names it)."""


class CorruptRecordingError(RecordingError, ValueError):
    """An MCAP file whose records cannot be read (bad CRC, bad compressed chunk, a record
    that does not parse): the message names the file and what is wrong."""


class FleetUnknownError(RecordingError, ValueError):
    """A recording that says neither with its scenario nor by its topics which fleet it holds."""
