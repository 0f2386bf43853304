"""Exceptions of the agent process: one base class, subclasses that are also ValueErrors."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = ["AgentError", "AgentConfigError", "VehicleError"]


class AgentError(ShapeformError):
    """Base class of every error raised by `agent`."""


class AgentConfigError(AgentError, ValueError):
    """An agent configuration is impossible (unknown id, bad timing, unknown vehicle model)."""


class VehicleError(AgentError, ValueError):
    """A vehicle was asked for something it cannot do (non-finite velocity, negative time)."""
