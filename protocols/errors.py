"""Exceptions of the wire contract: one base class, subclasses that are also ValueErrors."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = ["ProtocolError", "KeyExprError", "MessageError"]


class ProtocolError(ShapeformError):
    """Base class of every error raised by `protocols`."""


class KeyExprError(ProtocolError, ValueError):
    """A key expression, fleet or sender name is not of the form DESIGN.md §2 fixes."""


class MessageError(ProtocolError, ValueError):
    """A message cannot be built or encoded (for example a non-finite float)."""
