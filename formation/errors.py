"""Exceptions of the formation mathematics. Each also derives from ValueError.

``FormationError`` derives from the root ``shapeform.errors.ShapeformError``: a module
that imports nothing, so formation still depends on numpy, scipy and the standard library
only.
"""

from __future__ import annotations

from shapeform.errors import ShapeformError

__all__ = [
    "FormationError",
    "GraphError",
    "NotMinimallyRigidError",
    "NotRigidError",
    "ShapeError",
    "CollinearError",
    "UnrealizableShapeError",
    "FinalScaleUnreachableError",
    "IntegrationError",
    "DegenerateGeometryError",
    "BearingSensorError",
]


class FormationError(ShapeformError, ValueError):
    """Base class: bad input to, or an impossible request of, the formation mathematics."""


class GraphError(FormationError):
    """The graph is malformed: wrong ids, self-loops, duplicate edges."""


class NotMinimallyRigidError(GraphError):
    """The graph is not minimally rigid (m != 2n-3, or the rigidity matrix is rank deficient)."""


class NotRigidError(NotMinimallyRigidError):
    """The graph is not rigid at all (m < 2n-3, or rank deficient): refused even when a
    scenario accepts redundant edges (``rigidity="rigid"``, docs/RIGIDITY.md)."""


class ShapeError(FormationError):
    """The desired shape is malformed (counts, signs, non-finite values)."""


class CollinearError(ShapeError):
    """Positions are collinear (the paper's Assumption 1 excludes this)."""


class UnrealizableShapeError(ShapeError):
    """No planar realisation has the requested squared edge lengths."""


class FinalScaleUnreachableError(FormationError):
    """No positive per-axis gains Pi found that steer the formation to the requested scale."""


class IntegrationError(FormationError):
    """The ODE solver gave up on a formation (extreme sizes or gains make the law too stiff)."""


class DegenerateGeometryError(FormationError):
    """The law is undefined at these positions (every agent at one point: ``s_D = 0``)."""


class BearingSensorError(FormationError):
    """Bad sensor configuration or input: non-finite position, sigma <= 0, rate <= 0, or the
    vehicle on the target (no bearing exists)."""
