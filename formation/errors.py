"""Exceptions of the formation mathematics. Each also derives from ValueError."""

from __future__ import annotations

__all__ = [
    "FormationError",
    "GraphError",
    "NotMinimallyRigidError",
    "ShapeError",
    "CollinearError",
    "UnrealizableShapeError",
    "FinalScaleUnreachableError",
]


class FormationError(ValueError):
    """Base class: bad input to, or an impossible request of, the formation mathematics."""


class GraphError(FormationError):
    """The graph is malformed: wrong ids, self-loops, duplicate edges."""


class NotMinimallyRigidError(GraphError):
    """The graph is not minimally rigid (m != 2n-3, or the rigidity matrix is rank deficient)."""


class ShapeError(FormationError):
    """The desired shape is malformed (counts, signs, non-finite values)."""


class CollinearError(ShapeError):
    """Positions are collinear (the paper's Assumption 1 excludes this)."""


class UnrealizableShapeError(ShapeError):
    """No planar realisation has the requested squared edge lengths."""


class FinalScaleUnreachableError(FormationError):
    """No positive per-axis gains Pi found that steer the formation to the requested scale."""
