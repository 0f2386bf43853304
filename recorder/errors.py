"""Exceptions of the recorder's MCAP layer. One base class; input errors also derive
from ValueError, misuse of a closed or unstarted object from RuntimeError."""

from __future__ import annotations

__all__ = [
    "RecorderError",
    "ChannelError",
    "NotAnMcapFileError",
    "WriterStateError",
]


class RecorderError(Exception):
    """Base class of every error raised by the `recorder` package."""


class ChannelError(RecorderError, ValueError):
    """A topic is unknown to the writer, or re-registered with a different schema."""


class NotAnMcapFileError(RecorderError, ValueError):
    """A file given to the reader does not start with the MCAP magic."""


class WriterStateError(RecorderError, RuntimeError):
    """A writer or recorder was used after it was closed (or failed)."""
