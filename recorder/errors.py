"""Exceptions of the recorder and replay processes (file errors are ``recording``'s)."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = ["RecorderError"]


class RecorderError(ShapeformError):
    """Base class of every error raised by the `recorder` package."""
