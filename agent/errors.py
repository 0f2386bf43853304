"""Exceptions of the agent process: one base class, subclasses that are also ValueErrors."""

from __future__ import annotations

__all__ = ["AgentError", "AgentConfigError", "VehicleError"]


class AgentError(Exception):
    """Base class of every error raised by `agent`."""


class AgentConfigError(AgentError, ValueError):
    """An agent configuration is impossible (unknown id, bad timing, unknown vehicle model)."""


class VehicleError(AgentError, ValueError):
    """A vehicle was asked for something it cannot do (non-finite velocity, negative time)."""
