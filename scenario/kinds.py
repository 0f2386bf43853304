"""The kinds of value a scenario key holds (DESIGN.md §3), for the schema in ``schema.py``
(the list kinds are in ``lists.py``).

Each kind checks one TOML value with a message that names the key (``where``, e.g.
``"[control] gain"``), says what was expected and what was found, returns the value as the
typed scenario holds it (floats, tuples, arrays), and describes itself as JSON Schema.
Bounds are the limits of ``scenario/limits.py``; one grammar for every number:

* ``expected a number, found str 'fast'``  (the type)
* ``must be finite, found nan``
* ``must be > 0, found 0`` / ``must be >= 10 (why), found 5``  (a lower bound)
* ``must be in [1e-12, 1e+14] m^2, found 3e-300``  (a range of the quantity itself)
* ``must be at most 1e+09, found 1e+300``  (a size limit, :func:`limits.at_most`)
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from shapeform.protocols.vocabulary import ScaleMode, quoted_choices
from shapeform.scenario import limits
from shapeform.scenario.errors import ScenarioError

__all__ = [
    "JSON",
    "Kind",
    "Number",
    "Integer",
    "Choice",
    "Flag",
    "Text",
    "Scale",
    "parse_scale",
    "show",
    "typed",
    "is_number",
    "is_int",
    "finite_numbers",
]

JSON = dict[str, Any]
#: Longest shown value in a message, characters (a list of 1000 points is not repeated).
SHOW_MAX = 100
#: A finite decimal that ``float()`` reads, without a sign (``scale = "0.4"``).
NUMERIC_STRING = r"^\s*\+?(\d(_?\d)*(\.(\d(_?\d)*)?)?|\.\d(_?\d)*)([eE][+-]?\d(_?\d)*)?\s*$"


def show(value: Any) -> str:
    """``repr(value)``, cut to :data:`SHOW_MAX` characters."""
    text = repr(value)
    return text if len(text) <= SHOW_MAX else text[: SHOW_MAX - 3] + "..."


def typed(value: Any) -> str:
    """``str 'fast'``: the type and the value, for "expected a number, found str 'fast'"."""
    return f"{type(value).__name__} {show(value)}"


def is_number(value: Any) -> bool:
    """An int or a float, not a bool (TOML's true is no number)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def is_int(value: Any) -> bool:
    """An int, not a bool (nor 3.0: TOML tells them apart)."""
    return isinstance(value, int) and not isinstance(value, bool)


def finite_numbers(values: Any, sizes: tuple[int, ...]) -> bool:
    """A list of ``sizes`` finite numbers (``[x, y]``, ``[x, y, hold_s]``)."""
    return (
        isinstance(values, list)
        and len(values) in sizes
        and all(is_number(c) and math.isfinite(c) for c in values)
    )


class Kind(ABC):
    """One kind of value: ``check`` it, and say what it is as JSON Schema."""

    @abstractmethod
    def check(self, value: Any, where: str, *, agents: int) -> Any:
        """``value`` as the scenario holds it; ScenarioError naming ``where`` otherwise.
        ``agents`` is ``[formation] agents`` (the schema reads it first)."""

    @abstractmethod
    def json_schema(self) -> JSON:
        """This kind as JSON Schema (draft 2020-12): what it can say without the agent count."""

    def from_default(self, value: Any) -> Any:
        """A model's field default as ``check`` would return it (most kinds: as it is)."""
        return value


@dataclass(frozen=True)
class Number(Kind):
    """A finite number, returned as float. ``above``: strictly greater; ``at_least`` (for
    ``why``); ``within``: the quantity's own range (``unit`` after it); ``limit``: a size
    limit of ``scenario/limits.py``."""

    above: float | None = None
    at_least: float | None = None
    within: tuple[float, float] | None = None
    limit: float | None = None
    unit: str = ""
    why: str = ""

    def check(self, value: Any, where: str, *, agents: int = 0) -> float:
        if not is_number(value):
            raise ScenarioError(f"{where}: expected a number, found {typed(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: must be finite, found {value}")
        if self.above is not None and not value > self.above:
            raise ScenarioError(f"{where}: must be > {self.above:g}, found {value}")
        if self.at_least is not None and value < self.at_least:
            why = f" ({self.why})" if self.why else ""
            raise ScenarioError(f"{where}: must be >= {self.at_least:g}{why}, found {value}")
        if self.within is not None and not self.within[0] <= value <= self.within[1]:
            low, high = self.within
            raise ScenarioError(
                f"{where}: must be in [{low:g}, {high:g}]{self.unit}, found {value}"
            )
        if self.limit is not None:
            limits.at_most(float(value), self.limit, where=where)
        return float(value)

    def json_schema(self) -> JSON:
        out: JSON = {"type": "number"}
        if self.above is not None:
            out["exclusiveMinimum"] = self.above
        if self.at_least is not None:
            out["minimum"] = self.at_least
        if self.within is not None:
            out["minimum"], out["maximum"] = self.within
        if self.limit is not None:
            out["maximum"] = self.limit
        return out


@dataclass(frozen=True)
class Integer(Kind):
    """An integer (not a bool, not 3.0) ``>= low``; ``high``: the range ``low..high``;
    ``limit``: a size limit; ``below``: why ``low`` (replaces the message for a smaller one)."""

    low: int = 0
    high: int | None = None
    limit: float | None = None
    below: str = ""

    def check(self, value: Any, where: str, *, agents: int = 0) -> int:
        whole = is_int(value)
        if self.high is not None and not (whole and self.low <= value <= self.high):
            raise ScenarioError(
                f"{where}: expected an integer in {self.low}..{self.high}, found {show(value)}"
            )
        if whole and value < self.low and self.below:
            raise ScenarioError(f"{where}: {self.below}, found {value}")
        if not whole or value < self.low:
            raise ScenarioError(f"{where}: expected an integer >= {self.low}, found {show(value)}")
        if self.limit is not None:
            limits.at_most(value, self.limit, where=where)
        return int(value)

    def json_schema(self) -> JSON:
        out: JSON = {"type": "integer", "minimum": self.low}
        top = self.high if self.high is not None else self.limit
        if top is not None:
            out["maximum"] = top
        return out


@dataclass(frozen=True)
class Choice(Kind):
    """One of ``values`` (a tuple of ``protocols/vocabulary.py``)."""

    values: tuple[str, ...]

    def check(self, value: Any, where: str, *, agents: int = 0) -> str:
        if not isinstance(value, str) or value not in self.values:
            raise ScenarioError(
                f"{where}: expected {quoted_choices(self.values)}, found {show(value)}"
            )
        return value

    def json_schema(self) -> JSON:
        return {"type": "string", "enum": list(self.values)}


@dataclass(frozen=True)
class Flag(Kind):
    """``true`` or ``false``."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, found {show(value)}")
        return value

    def json_schema(self) -> JSON:
        return {"type": "boolean"}


@dataclass(frozen=True)
class Text(Kind):
    """A non-empty string without the characters of ``forbid``; ``what`` it is."""

    what: str
    forbid: str = ""

    def check(self, value: Any, where: str, *, agents: int = 0) -> str:
        if not isinstance(value, str) or not value or any(c in value for c in self.forbid):
            raise ScenarioError(f"{where}: expected {self.what}, found {show(value)}")
        return value

    def json_schema(self) -> JSON:
        out: JSON = {"type": "string", "minLength": 1}
        if self.forbid:
            escaped = "".join("\\" + c if c in "\\]^-" else c for c in self.forbid)
            out["pattern"] = f"^[^{escaped}]+$"
        return out


def parse_scale(v: Any) -> tuple[ScaleMode, float | None]:
    """``scale`` value → (mode, value): "varying", "optimal-constant", a number, or {final = x}."""
    if isinstance(v, str):
        if v in ("varying", "optimal-constant"):
            return ("varying", None) if v == "varying" else ("optimal-constant", None)
        try:
            number = float(v)
        except ValueError:
            number = math.nan
        if math.isfinite(number):
            return parse_scale(number)
        raise ScenarioError(
            '[control] scale: expected "varying", "optimal-constant", a number or '
            f"{{ final = x }}, found {show(v)}"
        )
    if isinstance(v, dict):
        if set(v) != {"final"}:
            raise ScenarioError(
                f"[control] scale: a table must be {{ final = lambda }}, found keys {sorted(v)}"
            )
        f = v["final"]
        if not is_number(f) or not math.isfinite(f) or f <= 0:
            raise ScenarioError(
                f"[control] scale.final: must be a positive finite number, found {show(f)}"
            )
        return "final", limits.at_most(float(f), limits.MAX_SCALE, where="[control] scale.final")
    if not is_number(v):
        raise ScenarioError(
            f"[control] scale: expected a string, number or table, found {typed(v)}"
        )
    if not math.isfinite(v) or v <= 0:
        raise ScenarioError(
            f"[control] scale: a fixed scale must be positive and finite, found {v}"
        )
    return "fixed", limits.at_most(float(v), limits.MAX_SCALE, where="[control] scale")


@dataclass(frozen=True)
class Scale(Kind):
    """``[control] scale`` (:func:`parse_scale`), returned as (mode, value)."""

    def check(self, value: Any, where: str, *, agents: int = 0) -> tuple[ScaleMode, float | None]:
        return parse_scale(value)

    def from_default(self, value: Any) -> tuple[ScaleMode, float | None]:
        return parse_scale(value)

    def json_schema(self) -> JSON:
        number = {"type": "number", "exclusiveMinimum": 0, "maximum": limits.MAX_SCALE}
        final = {
            "type": "object",
            "properties": {"final": number},
            "required": ["final"],
            "additionalProperties": False,
        }
        words = {"type": "string", "enum": ["varying", "optimal-constant"]}
        return {"anyOf": [words, number, {"type": "string", "pattern": NUMERIC_STRING}, final]}
