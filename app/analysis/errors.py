"""Exceptions of the analysis package: one base, a ValueError (bad or unusable input)."""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = ["AnalysisError"]


class AnalysisError(ShapeformError, ValueError):
    """A recording that cannot be analysed (the message names the file and what is missing)."""
