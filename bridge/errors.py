"""The bridge's exceptions: one base, subclasses that are also ``ValueError`` for bad input."""

from __future__ import annotations

__all__ = ["BridgeError", "BridgeConfigError", "ArmAndFlyError"]


class BridgeError(Exception):
    """Base class of every error the bridge raises."""


class BridgeConfigError(BridgeError, ValueError):
    """A bridge configuration (scenario ``[mavlink]`` table or CLI option) is invalid."""


class ArmAndFlyError(BridgeError):
    """An arm-and-fly sequence failed: a refusal, a timeout or a vehicle that went away."""
