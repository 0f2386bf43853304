"""A JSON Schema (draft 2020-12) validator for the keywords ``scenario.schema.json_schema``
uses, and no others (``KEYWORDS``; the test checks that the schema uses nothing else), so
that the schema's agreement with the loader is tested without a new dependency.

Semantics as the specification gives them: ``integer`` is any number with no fraction (3.0
too), ``number`` and ``integer`` exclude booleans, ``pattern`` is searched (not anchored).
"""

from __future__ import annotations

import json
import re
from typing import Any

__all__ = ["KEYWORDS", "ANNOTATIONS", "errors", "keywords_used"]

KEYWORDS = frozenset({
    "type", "enum", "properties", "additionalProperties", "required", "items", "prefixItems",
    "minItems", "maxItems", "uniqueItems", "minimum", "maximum", "exclusiveMinimum",
    "minLength", "pattern", "anyOf", "oneOf",
})  # fmt: skip
ANNOTATIONS = frozenset({"$schema", "title", "description", "default"})


def _is_type(value: Any, name: str) -> bool:
    number = isinstance(value, int | float) and not isinstance(value, bool)
    return {
        "object": isinstance(value, dict),
        "array": isinstance(value, list),
        "string": isinstance(value, str),
        "boolean": isinstance(value, bool),
        "number": number,
        "integer": number and float(value).is_integer(),
    }[name]


def _canonical(value: Any) -> Any:
    """Equal JSON values (1 and 1.0 too) give equal strings, for uniqueItems."""

    def plain(v: Any) -> Any:
        if _is_type(v, "integer"):
            return int(v)
        if isinstance(v, list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return json.dumps(plain(value), sort_keys=True)


def _numbers(schema: dict[str, Any], value: Any, at: str) -> list[str]:
    if not _is_type(value, "number"):
        return []
    out = []
    if "minimum" in schema and value < schema["minimum"]:
        out.append(f"{at}: {value} < minimum {schema['minimum']}")
    if "maximum" in schema and value > schema["maximum"]:
        out.append(f"{at}: {value} > maximum {schema['maximum']}")
    if "exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"]:
        out.append(f"{at}: {value} <= exclusiveMinimum {schema['exclusiveMinimum']}")
    return out


def _arrays(schema: dict[str, Any], value: Any, at: str) -> list[str]:
    if not isinstance(value, list):
        return []
    out = []
    if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
        out.append(f"{at}: {len(value)} items")
    prefix = schema.get("prefixItems", [])
    for k, item in enumerate(value):
        sub = prefix[k] if k < len(prefix) else schema.get("items")
        if sub is not None:
            out += errors(sub, item, f"{at}[{k}]")
    if schema.get("uniqueItems") and len({_canonical(v) for v in value}) != len(value):
        out.append(f"{at}: items not unique")
    return out


def _objects(schema: dict[str, Any], value: Any, at: str) -> list[str]:
    if not isinstance(value, dict):
        return []
    props = schema.get("properties", {})
    out = [f"{at}: {k!r} required" for k in schema.get("required", []) if k not in value]
    for key, item in value.items():
        if key in props:
            out += errors(props[key], item, f"{at}.{key}")
        elif schema.get("additionalProperties", True) is False:
            out.append(f"{at}: {key!r} not allowed")
    return out


def errors(schema: dict[str, Any], value: Any, at: str = "$") -> list[str]:
    """What is wrong with ``value`` under ``schema`` (empty: valid)."""
    if "type" in schema and not _is_type(value, schema["type"]):
        return [f"{at}: not {schema['type']}"]
    out: list[str] = []
    if "enum" in schema and value not in schema["enum"]:
        out.append(f"{at}: not in enum")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            out.append(f"{at}: too short")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            out.append(f"{at}: does not match {schema['pattern']}")
    out += _numbers(schema, value, at) + _arrays(schema, value, at) + _objects(schema, value, at)
    if "anyOf" in schema and all(errors(s, value, at) for s in schema["anyOf"]):
        out.append(f"{at}: matches none of anyOf")
    if "oneOf" in schema and sum(not errors(s, value, at) for s in schema["oneOf"]) != 1:
        out.append(f"{at}: does not match exactly one of oneOf")
    return out


def keywords_used(schema: Any) -> set[str]:
    """Every keyword of ``schema`` (the names under ``properties`` are data, not keywords)."""
    found: set[str] = set()
    if isinstance(schema, list):
        for item in schema:
            found |= keywords_used(item)
    elif isinstance(schema, dict):
        for key, sub in schema.items():
            found.add(key)
            if key == "properties":
                for prop in sub.values():
                    found |= keywords_used(prop)
            elif key not in ("enum", "default", "required"):
                found |= keywords_used(sub)
    return found
