"""Load scenario TOML files (DESIGN.md §3): the schema (``schema.py``) checks every key with
a message that names it; what needs mathematics is checked here, in ``geometry.py`` and in
``guidance.py``; the result is the typed ``Scenario`` (``model.py``).

Unknown keys are errors; ids are 1-based; every number must be finite. Command-line
overrides (``--scale``, ``--duration``, ...) beat the file and enter the scenario hash, so
processes started with different overrides refuse each other's messages.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any

from shapeform.formation import FormationError, LawSpec
from shapeform.scenario import limits, schema
from shapeform.scenario.errors import ScenarioError
from shapeform.scenario.geometry import formation_from
from shapeform.scenario.guidance import floor_for, mission_from, safety_from
from shapeform.scenario.kinds import parse_scale
from shapeform.scenario.model import (
    BusTable,
    ControlConfig,
    MavlinkTable,
    Scenario,
    TargetConfig,
    VehicleTable,
)

__all__ = [
    "load_scenario",
    "parse_scenario",
    "parse_scale",
    "read_document",
    "OVERRIDE_KEYS",
    "TABLES",
    "bundled_scenarios",
    "resolve_scenario",
    "scenario_hash",
]

OVERRIDE_KEYS = schema.OVERRIDE_KEYS
#: Each table's keys, in the schema's order (``shapeform.api`` edits by them).
TABLES: dict[str, tuple[str, ...]] = {t.name: tuple(k.name for k in t.keys) for t in schema.TABLES}

_BY_NAME = {t.name: t for t in schema.TABLES}


def _check_structure(doc: dict[str, Any]) -> None:
    """Unknown top-level keys, tables that are no table, unknown keys, a missing table."""
    top = [k.name for k in schema.NAME]
    for key, value in doc.items():
        if key in top:
            continue
        if key not in _BY_NAME:
            known = ", ".join([*top, *_BY_NAME])
            raise ScenarioError(f"unknown key {key!r} at top level; known: {known}")
        if not isinstance(value, dict):
            raise ScenarioError(f"[{key}]: expected a table, found {type(value).__name__}")
        names = [k.name for k in _BY_NAME[key].keys]
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ScenarioError(
                f"[{key}] unknown key {unknown[0]!r}; known: {', '.join(sorted(names))}"
            )
    for table in schema.TABLES:
        if table.presence == "required" and table.name not in doc:
            raise ScenarioError(f"[{table.name}]: required table, missing")


def _apply_overrides(doc: dict[str, Any], overrides: dict[str, Any]) -> None:
    """Put each override (None: none) into its table of ``doc``: it beats the file."""
    for key, value in overrides.items():
        if value is None:
            continue
        if key not in schema.OVERRIDES:
            raise ScenarioError(
                f"unknown override {key!r}; known: {', '.join(schema.OVERRIDE_KEYS)}"
            )
        doc.setdefault(schema.OVERRIDES[key], {})[key] = value


def _read_keys(
    keys: tuple[schema.Key, ...], raw: dict[str, Any], prefix: str, agents: int
) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for key in keys:
        where = f"{prefix}{key.name}"
        if key.name in raw:
            n = values.get("agents", agents)  # [formation] agents, read first
            values[key.name] = key.kind.check(raw[key.name], where, agents=n)
        elif key.default is schema.REQUIRED:
            raise ScenarioError(f"{where}: required, missing")
        else:
            values[key.name] = None if key.default is None else key.kind.from_default(key.default)
    return values


def read_document(
    doc: dict[str, Any], *, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The schema's walk alone (no mathematics): ``doc`` (parsed TOML, changed in place by
    the overrides) with every key checked against its kind and every missing one at its
    default, as ``{"name": ..., table: {key: value} or None}`` (None: an optional table the
    file leaves out). ScenarioError names the table and the key."""
    _check_structure(doc)
    _apply_overrides(doc, overrides or {})
    out = _read_keys(schema.NAME, doc, "", 0)
    agents = 0
    for table in schema.TABLES:
        if table.name not in doc and table.presence == "optional":
            out[table.name] = None
            continue
        raw = doc.get(table.name, {})
        out[table.name] = _read_keys(table.keys, raw, f"[{table.name}] ", agents)
        if table.one_of and sum(k in raw for k in table.one_of) != 1:
            raise ScenarioError(f"[{table.name}]: give exactly one of {' or '.join(table.one_of)}")
        agents = out[table.name].get("agents", agents)
    return out


def _control(tbl: dict[str, Any]) -> ControlConfig:
    mode, value = tbl["scale"]
    law = LawSpec(
        mode=mode,
        value=value,
        normalize=tbl["normalize"],
        gain=tbl["gain"],
        max_speed=tbl["max_speed"],
    )
    return ControlConfig(
        law=law,
        rate_hz=tbl["rate_hz"],
        duration=tbl["duration"],
        coordination=tbl["coordination"],
        consensus_rounds=tbl["consensus_rounds"],
        consensus_warmup_rounds=tbl["consensus_warmup_rounds"],
    )


def _check_consensus(values: dict[str, Any]) -> None:
    """What ``coordination = "consensus"`` cannot run (issue 17), refused with the reason.
    Every scale mode runs: ``s*`` from the agents' estimates of the sums, ``s_c*`` and
    ``Pi`` of ``{ final = x }`` planned from the scenario's initial geometry by each agent
    as the coordinator plans them, a fixed scale as it is."""
    why = {
        "mission": "the mission's guidance (the team's v0 from its centroid, the leg) is "
        "computed by the coordinator",
        "safety": "the safety filter needs every other agent's position (each pair)",
    }
    for table, reason in why.items():
        if values[table] is not None:
            raise ScenarioError(
                f'[control] coordination: "consensus" cannot run a scenario with [{table}]: '
                f'{reason}; use coordination = "coordinator"'
            )


def _with_floor(control: ControlConfig, floor: float, d_min: float) -> ControlConfig:
    try:
        law = dataclasses.replace(control.law, scale_floor=floor)
    except FormationError as exc:
        raise ScenarioError(f"[control] scale: {exc} (min_separation = {d_min:g} m)") from None
    return dataclasses.replace(control, law=law)


def _default_name(source: str) -> str:
    return Path(source).stem if source != "<string>" else "scenario"


def scenario_hash(text: str, overrides: dict[str, Any]) -> str:
    """16 hex digits of SHA-256 over the file text and the effective overrides."""
    clean = {k: v for k, v in sorted(overrides.items()) if v is not None}
    blob = text.encode() + b"\0" + json.dumps(clean, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def parse_scenario(
    text: str, *, source: str = "<string>", overrides: dict[str, Any] | None = None
) -> Scenario:
    """Parse and validate scenario TOML text; raise ScenarioError naming the key."""
    overrides = dict(overrides or {})
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}") from None
    values = read_document(doc, overrides=overrides)
    graph, sbar, points, initial = formation_from(values["formation"])
    control = _control(values["control"])
    if control.coordination == "consensus":
        _check_consensus(values)
    limits.check_run_size(rate_hz=control.rate_hz, duration=control.duration, agents=graph.n)
    mission = None
    if values["mission"] is not None:
        mission = mission_from(values["mission"], max_speed=control.law.max_speed)
    d_min, safety = (None, None) if values["safety"] is None else safety_from(values["safety"])
    if d_min is not None:  # the scale floor the desired shape implies (issue 16)
        control = _with_floor(control, floor_for(points, sbar, d_min), d_min)
    target = values["target"]
    return Scenario(
        name=values["name"] or _default_name(source),
        source=source,
        text=text,
        hash=scenario_hash(text, overrides),
        graph=graph,
        rigidity=values["formation"]["rigidity"],
        shape_sq=sbar,
        shape_points=points,
        initial=initial,
        control=control,
        target=None if target is None else TargetConfig(**target),
        bus=BusTable(**values["bus"]),
        vehicle=VehicleTable(**values["vehicle"]),
        mavlink=MavlinkTable(**values["mavlink"]),
        mission=mission,
        min_separation=d_min,
        safety=safety,
        overrides={k: v for k, v in overrides.items() if v is not None},
    )


def bundled_scenarios() -> dict[str, Path]:
    """The scenario files shipped with shapeform (``shapeform.scenarios``), by name."""
    from importlib.resources import files

    folder = files("shapeform.scenarios")
    return {
        entry.name.removesuffix(".toml"): Path(str(entry))
        for entry in folder.iterdir()
        if entry.name.endswith(".toml")
    }


def resolve_scenario(path: str | Path) -> Path:
    """``path`` when it names a file; else a bundled scenario of that name (``paper-e1`` or
    ``paper-e1.toml``, also ``scenarios/paper-e1.toml`` from outside a checkout); else
    ``path`` as given (loading it then says it does not exist)."""
    p = Path(path)
    if p.exists():
        return p
    name = p.name.removesuffix(".toml")
    if p.parent in (Path("."), Path("scenarios")):
        return bundled_scenarios().get(name, p)
    return p


def load_scenario(path: str | Path, *, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file (a path, or a bundled scenario's name:
    ``resolve_scenario``); ScenarioError names the file and the key."""
    p = resolve_scenario(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        known = ", ".join(sorted(bundled_scenarios()))
        raise ScenarioError(f"{p}: no such scenario file (bundled: {known})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    try:
        return parse_scenario(text, source=str(p), overrides=overrides)
    except ScenarioError as exc:
        raise ScenarioError(f"{p}: {exc}") from None
