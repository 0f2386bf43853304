"""Helpers of the recorder tests: State-like payloads, injected callables, a fake clock
and a small structural JSON Schema checker (no new dependencies)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

__all__ = [
    "STATE_SCHEMA",
    "FakeClock",
    "state_payload",
    "classify",
    "header",
    "position_of",
    "check_schema",
    "SCENARIO_TOML",
]

STATE_SCHEMA: dict[str, Any] = {
    "title": "shapeform.State",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer"},
        "seq": {"type": "integer"},
        "sender": {"type": "string"},
        "boot": {"type": "string"},
        "agent": {"type": "integer"},
        "x": {"type": "number"},
        "y": {"type": "number"},
    },
    "required": ["t_ns", "seq", "sender", "boot"],
}

SCENARIO_TOML = 'name = "paper-e1"\n[formation]\nagents = 4\n'


class FakeClock:
    """A monotonic clock in ns that moves only when told to."""

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self.now = start_ns

    def __call__(self) -> int:
        return self.now

    def advance(self, ns: int) -> None:
        self.now += ns


def state_payload(agent: int, seq: int, *, t_ns: int, boot: str = "boot-a", pad: int = 0) -> bytes:
    """A State-like JSON message (about 250 bytes with the default padding)."""
    body = {
        "t_ns": t_ns,
        "seq": seq,
        "sender": f"agent/{agent}",
        "boot": boot,
        "agent": agent,
        "x": 1.25 * agent,
        "y": -0.5 * agent,
        "note": "x" * pad,
    }
    return json.dumps(body, separators=(",", ":")).encode()


def classify(key: str) -> tuple[str, Mapping[str, Any]] | None:
    if key.endswith("/state"):
        return "shapeform.State", STATE_SCHEMA
    return None


def header(payload: bytes) -> tuple[int, int, str, str] | None:
    try:
        d = json.loads(payload)
        return int(d["t_ns"]), int(d["seq"]), str(d["sender"]), str(d["boot"])
    except (ValueError, KeyError, TypeError):
        return None


def position_of(key: str, payload: bytes) -> tuple[int, float, float] | None:
    decoded = json.loads(payload)
    if not isinstance(decoded, dict) or "agent" not in decoded:
        return None
    return int(decoded["agent"]), float(decoded["x"]), float(decoded["y"])


_TYPES = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
}


def check_schema(instance: Any, schema: Mapping[str, Any], path: str = "$") -> list[str]:
    """Structural check of `instance` against a JSON Schema subset (type, properties,
    required, items, oneOf/const, minimum, maximum). Also reports properties the schema
    does not name, to catch typos in builders. Returns the problems found."""
    problems: list[str] = []
    if "oneOf" in schema:
        if not any(not check_schema(instance, option, path) for option in schema["oneOf"]):
            problems.append(f"{path}: {instance!r} matches no oneOf option")
        return problems
    if "const" in schema and instance != schema["const"]:
        return [f"{path}: expected {schema['const']!r}, found {instance!r}"]
    kind = schema.get("type")
    if kind is not None and not _is_type(instance, kind):
        return [f"{path}: expected {kind}, found {type(instance).__name__}"]
    if kind in ("number", "integer"):
        if "minimum" in schema and instance < schema["minimum"]:
            problems.append(f"{path}: {instance} < minimum {schema['minimum']}")
        if "maximum" in schema and instance > schema["maximum"]:
            problems.append(f"{path}: {instance} > maximum {schema['maximum']}")
    if kind == "object":
        props = schema.get("properties", {})
        for name in schema.get("required", []):
            if name not in instance:
                problems.append(f"{path}: missing required {name!r}")
        for name, value in instance.items():
            if name not in props:
                problems.append(f"{path}: property {name!r} not in schema")
            else:
                problems += check_schema(value, props[name], f"{path}.{name}")
    if kind == "array" and "items" in schema:
        for i, item in enumerate(instance):
            problems += check_schema(item, schema["items"], f"{path}[{i}]")
    return problems


def _is_type(value: Any, kind: str) -> bool:
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _TYPES[kind])
