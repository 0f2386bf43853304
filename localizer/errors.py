"""Exceptions of the localizer process: one base class; subclasses also derive from ValueError."""

from __future__ import annotations

__all__ = ["LocalizerError", "LocalizerConfigError"]


class LocalizerError(Exception):
    """Base class of every error raised by `localizer`."""


class LocalizerConfigError(LocalizerError, ValueError):
    """A localizer option or the scenario is unusable (the message names which and why)."""
