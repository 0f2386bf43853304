"""The ``[mission]`` and ``[safety]`` tables of a scenario (issue 16): once the schema has
checked each key, the checks between keys (the cruise leaves speed for the shape, the slow
radius holds the radius, the filter's range exceeds the separation) and the scale floor.

```toml
[mission]                      # the centroid through waypoints, the shape kept on the way
waypoints = [[0, 0], [100, 0, 5.0]]   # [x, y] m north/east, or [x, y, hold_s]
cruise = 2.0                   # m/s of the centroid, below [control] max_speed
radius = 1.0                   # m: a waypoint is reached within it
slow_radius = 5.0              # m: the speed falls linearly to zero inside it

[safety]
min_separation = 3.0           # m between any two agents: the scale floor, and the filter
filter = true                  # the per-agent safety filter during the transient
alpha = 1.0                    # 1/s: how fast the barrier may close
range = 50.0                   # m: the agents a filter considers (default: all)
```
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from shapeform.formation.errors import FormationError
from shapeform.formation.mission import Mission, Safety
from shapeform.formation.safety import scale_floor
from shapeform.scenario.errors import ScenarioError

__all__ = ["mission_from", "safety_from", "floor_for"]


def mission_from(tbl: Mapping[str, Any], *, max_speed: float) -> Mission:
    """A checked ``[mission]`` -> Mission; the cruise must leave speed for the shape
    (< max_speed); ``slow_radius`` defaults to Mission's, or to ``radius`` when larger."""
    cruise, radius = tbl["cruise"], tbl["radius"]
    if not cruise < max_speed:
        raise ScenarioError(
            f"[mission] cruise: {cruise:g} m/s leaves no speed for the shape: it "
            f"must be below [control] max_speed = {max_speed:g} m/s"
        )
    slow = tbl["slow_radius"]
    if slow is None:
        slow = max(Mission.slow_radius, radius)
    if slow < radius:
        raise ScenarioError(f"[mission] slow_radius: {slow:g} m is inside radius = {radius:g} m")
    return Mission(tbl["waypoints"], cruise=cruise, radius=radius, slow_radius=slow)


def safety_from(tbl: Mapping[str, Any]) -> tuple[float, Safety | None]:
    """A checked ``[safety]`` -> (min_separation m, the filter or None when ``filter = false``)."""
    d_min, reach = tbl["min_separation"], tbl["range"]
    if reach <= d_min:
        raise ScenarioError(f"[safety] range: {reach:g} m must exceed min_separation = {d_min:g} m")
    return d_min, (
        Safety(d_min, alpha=tbl["alpha"], sensing_range=reach) if tbl["filter"] else None
    )


def floor_for(points: np.ndarray | None, sbar: np.ndarray, d_min: float) -> float:
    """The scale floor for ``d_min``: over every pair of the desired ``points`` when the shape
    was given as points; from the edges alone (``|e_k|^2 = 2 s Sbar_k``) when it was given as
    squared lengths, whose realisations are ambiguous (E1's can put agents 2 and 4 on one
    point: a flip), so that only graph neighbours are covered there (the filter keeps the
    others apart during a run). ScenarioError when two desired points coincide."""
    if points is None:
        return d_min * d_min / (2.0 * float(np.min(sbar)))
    try:
        return scale_floor(points, d_min)
    except FormationError as exc:
        raise ScenarioError(f"[safety] min_separation: {exc}") from None
