"""Exceptions of the process framework: one base class; bad input is also a ValueError."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = ["BusError", "BusConfigError", "CredentialsError", "BusOpenError", "TickError"]


class BusError(ShapeformError):
    """Base class of every error raised by `runtime` (sessions, config, credentials, ticks)."""


class BusConfigError(BusError, ValueError):
    """A Zenoh bus option (mode, endpoint, environment variable, file) is invalid."""


class CredentialsError(BusError, ValueError):
    """A credentials dictionary or password file is missing or malformed."""


class BusOpenError(BusError, ConnectionError):
    """No Zenoh session could be opened (router unreachable, or credentials refused)."""


class TickError(BusError, ValueError):
    """Runs that cannot tick together (hosted runs of different modes or shapes)."""
