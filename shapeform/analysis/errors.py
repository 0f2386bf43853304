"""Exceptions of the analysis package: one base, a ValueError (bad or unusable input)."""

from __future__ import annotations

__all__ = ["AnalysisError"]


class AnalysisError(ValueError):
    """A recording that cannot be analysed (the message names the file and what is missing)."""
