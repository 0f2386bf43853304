"""The ``[formation]`` checks that need mathematics (DESIGN.md §1, §3), after the schema has
checked each key: the graph's rigidity, a realisable and non-collinear desired shape, its
infinitesimal rigidity, and non-collinear initial positions."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np
from shapeform.formation import FormationError, FormationGraph, build_graph
from shapeform.formation.rigid import check_consistent_shape, check_infinitesimally_rigid
from shapeform.formation.shapes import check_not_collinear, realize_shape, shape_from_points
from shapeform.scenario.errors import ScenarioError

__all__ = ["formation_from"]

T = TypeVar("T")


def _guard(fn: Callable[[], T]) -> T:
    """``fn()``, its FormationError as a ScenarioError naming ``[formation]``."""
    try:
        return fn()
    except FormationError as exc:
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith("[") else f"[formation] {msg}") from None


def _graph(tbl: Mapping[str, Any]) -> FormationGraph:
    edges = [[a - 1, b - 1] for a, b in tbl["edges"]]
    try:
        return build_graph(tbl["agents"], edges, rigidity=tbl["rigidity"])
    except FormationError as exc:
        raise ScenarioError(f"[formation] edges: {exc}") from None


def _desired(tbl: Mapping[str, Any], graph: FormationGraph) -> tuple[np.ndarray, np.ndarray]:
    """(Sbar (m,), desired positions (n, 2)): from shape_points, or realised from shape_sq
    (over redundant edges the lengths must also agree with each other: formation.rigid)."""
    points = tbl["shape_points"]
    if points is not None:
        _guard(lambda: check_not_collinear(points, what="[formation] shape_points"))
        return shape_from_points(points, graph.edges), points
    sq = tbl["shape_sq"]
    if len(sq) != graph.m:
        raise ScenarioError(
            f"[formation] shape_sq: expected {graph.m} squared lengths (one per edge), "
            f"found {len(sq)}"
        )
    sbar = np.array(sq, dtype=float)
    realize = realize_shape if graph.redundancy == 0 else check_consistent_shape
    realized = _guard(lambda: realize(sbar, graph.edges, graph.n))
    _guard(
        lambda: check_not_collinear(
            realized, what="[formation] shape_sq: the realised desired positions"
        )
    )
    return sbar, realized


def formation_from(
    tbl: Mapping[str, Any],
) -> tuple[FormationGraph, np.ndarray, np.ndarray | None, np.ndarray]:
    """(graph, Sbar, shape points or None, initial positions) of a checked ``[formation]``."""
    graph = _graph(tbl)
    sbar, desired = _desired(tbl, graph)
    _guard(lambda: check_infinitesimally_rigid(desired, graph.edges, what="the desired positions"))
    initial = tbl["initial"]
    _guard(lambda: check_not_collinear(initial, what="[formation] initial positions"))
    return graph, sbar, tbl["shape_points"], initial
