"""The list kinds of the scenario schema (``schema.py``): positions, edges, waypoints and
the per-agent lists, each checked element by element with its index in the message
(``[formation] initial[3]``), and the counts the agent number gives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from shapeform.formation.mission import Waypoint
from shapeform.scenario import limits
from shapeform.scenario.errors import ScenarioError
from shapeform.scenario.kinds import (
    JSON,
    Kind,
    Number,
    finite_numbers,
    is_int,
    show,
    typed,
)

__all__ = ["ListOf", "Points", "Point", "Vector", "OneOrPerAgent", "Edges", "Waypoints"]

COORDINATE: JSON = {"type": "number", "minimum": -limits.MAX_COORD_M, "maximum": limits.MAX_COORD_M}


@dataclass(frozen=True)
class ListOf(Kind):
    """A list of ``item`` (``what``: the items, plural), returned as a tuple; ``per_agent``:
    empty, or one entry per agent; ``distinct``: no entry twice."""

    item: Kind
    what: str
    per_agent: bool = False
    distinct: bool = False

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: expected a list of {self.what}, found {typed(value)}")
        items = tuple(
            self.item.check(v, f"{where}[{k}]", agents=agents) for k, v in enumerate(value)
        )
        if self.per_agent and items and len(items) != agents:
            raise ScenarioError(
                f"{where}: expected {agents} entries (one per agent), found {len(items)}"
            )
        if self.distinct and len(set(items)) != len(items):
            raise ScenarioError(f"{where}: must be distinct, found {show(value)}")
        return items

    def json_schema(self) -> JSON:
        out: JSON = {"type": "array", "items": self.item.json_schema()}
        if self.per_agent:
            out["maxItems"] = limits.MAX_AGENTS
        if self.distinct:
            out["uniqueItems"] = True
        return out


def _check_coordinates(point: Any, where: str) -> None:
    if max(abs(c) for c in point) > limits.MAX_COORD_M:
        raise ScenarioError(
            f"{where}: coordinates must be at most {limits.MAX_COORD_M:g} m in size, "
            f"found {[float(c) for c in point]}"
        )


@dataclass(frozen=True)
class Points(Kind):
    """``[[x, y], ...]`` m, one per agent, each coordinate within MAX_COORD_M, spanning at
    least MIN_EXTENT_M; returned as an (n, 2) float array."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> np.ndarray:
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: expected a list of [x, y] pairs, found {typed(value)}")
        for i, p in enumerate(value):
            if not isinstance(p, list) or len(p) != 2:
                raise ScenarioError(f"{where}[{i}]: expected an [x, y] pair, found {show(p)}")
            if not finite_numbers(p, (2,)):
                raise ScenarioError(f"{where}[{i}]: expected finite numbers, found {show(p)}")
        if len(value) != agents:
            raise ScenarioError(
                f"{where}: expected {agents} points (one per agent), found {len(value)}"
            )
        for i, p in enumerate(value):
            _check_coordinates(p, f"{where}[{i}]")
        arr = np.array(value, dtype=float)
        extent = float(np.max(np.ptp(arr, axis=0)))
        if extent < limits.MIN_EXTENT_M:
            raise ScenarioError(
                f"{where}: the points span {extent:g} m, less than the limit of "
                f"{limits.MIN_EXTENT_M:g} m"
            )
        return arr

    def json_schema(self) -> JSON:
        pair = {"type": "array", "items": COORDINATE, "minItems": 2, "maxItems": 2}
        return {"type": "array", "items": pair, "minItems": 3, "maxItems": limits.MAX_AGENTS}


@dataclass(frozen=True)
class Point(Kind):
    """``[x, y]`` m, each coordinate within MAX_COORD_M; returned as a tuple of floats."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[float, float]:
        if not finite_numbers(value, (2,)):
            raise ScenarioError(f"{where}: expected [x, y] finite numbers, found {show(value)}")
        _check_coordinates(value, where)
        return float(value[0]), float(value[1])

    def json_schema(self) -> JSON:
        return {"type": "array", "items": COORDINATE, "minItems": 2, "maxItems": 2}


@dataclass(frozen=True)
class Vector(Kind):
    """A fixed list, element ``k`` named ``names[k]`` and of kind ``items[k]``; a tuple."""

    names: tuple[str, ...]
    items: tuple[Number, ...]

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != len(self.names):
            raise ScenarioError(f"{where}: expected [{', '.join(self.names)}], found {show(value)}")
        return tuple(
            kind.check(v, f"{where}[{k}] ({name})")
            for k, (v, name, kind) in enumerate(zip(value, self.names, self.items, strict=True))
        )

    def json_schema(self) -> JSON:
        size = len(self.items)
        prefix = [kind.json_schema() for kind in self.items]
        return {"type": "array", "prefixItems": prefix, "minItems": size, "maxItems": size}


@dataclass(frozen=True)
class OneOrPerAgent(Kind):
    """One number of kind ``item``, or a list of one per agent (a tuple)."""

    item: Number

    def check(self, value: Any, where: str, *, agents: int = 0) -> float | tuple[float, ...]:
        if not isinstance(value, list):
            return self.item.check(value, where)
        if len(value) != agents:
            raise ScenarioError(
                f"{where}: expected one number or {agents} (one per vehicle), found {len(value)}"
            )
        return tuple(self.item.check(v, f"{where}[{k}]") for k, v in enumerate(value))

    def json_schema(self) -> JSON:
        one = self.item.json_schema()
        many = {"type": "array", "items": one, "minItems": 3, "maxItems": limits.MAX_AGENTS}
        return {"anyOf": [one, many]}


@dataclass(frozen=True)
class Edges(Kind):
    """``[[i, j], ...]``: pairs of 1-based agent ids, each in ``1..agents``; a tuple of pairs."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[tuple[int, int], ...]:
        if not isinstance(value, list):
            raise ScenarioError(
                f"{where}: expected a list of [i, j] pairs of 1-based agent ids, "
                f"found {typed(value)}"
            )
        for k, e in enumerate(value):
            if not (isinstance(e, list) and len(e) == 2 and all(is_int(x) for x in e)):
                raise ScenarioError(
                    f"{where}[{k}]: expected [i, j], a pair of 1-based agent ids, found {show(e)}"
                )
        for k, (a, b) in enumerate(value):
            for v in (a, b):
                if not 1 <= v <= agents:
                    raise ScenarioError(
                        f"{where}[{k}] joins agent {v}, but the scenario has {agents} agents"
                    )
        return tuple((a, b) for a, b in value)

    def json_schema(self) -> JSON:
        agent = {"type": "integer", "minimum": 1, "maximum": limits.MAX_AGENTS}
        return {
            "type": "array",
            "items": {"type": "array", "items": agent, "minItems": 2, "maxItems": 2},
        }


@dataclass(frozen=True)
class Waypoints(Kind):
    """``[[x, y], [x, y, hold_s], ...]``: m north/east and s to hold; a tuple of Waypoint."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[Waypoint, ...]:
        if not isinstance(value, list) or not value:
            raise ScenarioError(
                f"{where}: expected a non-empty list of [x, y] or [x, y, hold_s], "
                f"found {show(value)}"
            )
        if len(value) > limits.MAX_WAYPOINTS:
            raise ScenarioError(
                f"{where}: must be at most {limits.MAX_WAYPOINTS} waypoints, found {len(value)}"
            )
        return tuple(self._one(wp, f"{where}[{k}]") for k, wp in enumerate(value))

    @staticmethod
    def _one(wp: Any, where: str) -> Waypoint:
        if not finite_numbers(wp, (2, 3)) or (len(wp) == 3 and wp[2] < 0):
            raise ScenarioError(
                f"{where}: expected [x, y] or [x, y, hold_s >= 0] finite numbers, found {show(wp)}"
            )
        if max(abs(wp[0]), abs(wp[1])) > limits.MAX_COORD_M:
            raise ScenarioError(
                f"{where}: coordinates must be at most {limits.MAX_COORD_M:g} m in size, "
                f"found {show(wp)}"
            )
        hold = 0.0
        if len(wp) == 3:
            hold = limits.at_most(float(wp[2]), limits.MAX_SECONDS, where=f"{where} hold_s")
        return Waypoint(float(wp[0]), float(wp[1]), hold)

    def json_schema(self) -> JSON:
        hold = {"type": "number", "minimum": 0, "maximum": limits.MAX_SECONDS}
        one = {
            "type": "array",
            "prefixItems": [COORDINATE, COORDINATE, hold],
            "minItems": 2,
            "maxItems": 3,
        }
        return {"type": "array", "items": one, "minItems": 1, "maxItems": limits.MAX_WAYPOINTS}
