"""The scenario schema (``scenario/schema.py``, issue 25.2): every key declared once with the
typed scenario's defaults, every message naming the table and the key, and a JSON Schema
that agrees with the loader on valid and invalid files."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import random
import re
import subprocess
import sys
import tomllib
from typing import Any

import pytest
from shapeform.formation import LawSpec
from shapeform.formation.mission import Mission, Safety
from shapeform.scenario import ScenarioError, parse_scenario, read_document, schema
from shapeform.scenario.model import (
    BusTable,
    ControlConfig,
    MavlinkTable,
    TargetConfig,
    VehicleTable,
)

from tests.helpers import REPO
from tests.scenario import jsonschema_subset as js
from tests.scenario.test_limits import BOUNDED
from tests.scenario.test_loader import BAD, GOOD
from tests.shapeform.cli_fuzz import mutate_scenario

JSON_SCHEMA = schema.json_schema()
MODELS: dict[str, type] = {"control": ControlConfig, "target": TargetConfig, "bus": BusTable,
                           "vehicle": VehicleTable, "mavlink": MavlinkTable}  # fmt: skip
#: What the keys of a table need besides the one a test changes (the required ones).
FILLING = {"target": {"position": [2.3, 0.5]}, "mission": {"waypoints": [[5, 0]], "cruise": 0.5},
           "safety": {"min_separation": 0.1}}  # fmt: skip
#: The loader's messages for what the JSON Schema cannot say (its module docstring).
GAPS = (
    r"\(one per agent\)|\(one per vehicle\)",  # counts given by [formation] agents
    r"joins agent \d+, but the scenario has \d+ agents",
    r"the points span .* less than the limit",
    r"expected an integer[^,]*, found -?(\d+\.0|[\d.]+e\+\d+)$",  # 3.0, 1e300: JSON's integers
    r"^\[control\] scale: (a fixed scale must be positive|must be at most)",  # scale = "-1"
)
FILES = sorted(REPO.glob("scenarios/*.toml")) + sorted(REPO.glob("docs/**/*.toml"))


def _good() -> dict[str, Any]:
    return tomllib.loads(GOOD)


def _walk(doc: dict[str, Any]) -> str | None:
    """The loader's schema walk: None when every key passes, else its message."""
    try:
        read_document(copy.deepcopy(doc))
    except ScenarioError as exc:
        return str(exc)
    return None


def _json_representable(doc: dict[str, Any]) -> bool:
    try:
        json.dumps(doc, allow_nan=False)
    except (TypeError, ValueError):  # nan, inf, TOML dates: no JSON for them
        return False
    return True


def _location(message: str) -> str:
    """Where the JSON Schema validator reports what the loader's ``message`` names."""
    for pattern, where in (
        (r"^unknown key '(.+?)' at top level", "$: '{0}' not allowed"),
        (r"^\[(\w+)\] unknown key '(.+?)'; known", "$.{0}: '{1}' not allowed"),
        (r"^\[(\w+)\]: required table", "$: '{0}' required"),
        (r"^\[(\w+)\] (\w+): required, missing", "$.{0}: '{1}' required"),
        (r"^\[(\w+)\]: expected a table", "$.{0}: not object"),
        (r"^\[(\w+)\]: give exactly one", "$.{0}: does not match exactly one"),
        (r"^\[(\w+)\] (\w+)", "$.{0}.{1}"),
        (r"^(\w+):", "$.{0}"),
    ):
        found = re.match(pattern, message)
        if found:
            return where.format(*found.groups())
    raise AssertionError(f"a message that names nothing: {message}")


def _check_agreement(doc: dict[str, Any]) -> str:
    """``both accept``, ``both refuse`` (the JSON Schema at the key the loader names) or
    ``a gap`` (what only the loader can say); fails when they disagree otherwise."""
    message, found = _walk(doc), js.errors(JSON_SCHEMA, doc)
    if message is None:
        assert found == [], ("the JSON Schema refuses what the loader takes", found, doc)
        return "both accept"
    if any(e.startswith(_location(message)) for e in found):
        return "both refuse"
    assert any(re.search(gap, message) for gap in GAPS), ("they disagree", message, found)
    return "a gap"


def test_each_model_field_is_a_key_with_the_models_default() -> None:
    for name, model in MODELS.items():
        keys = {k.name: k for k in next(t for t in schema.TABLES if t.name == name).keys}
        for f in dataclasses.fields(model):
            if f.name == "law":
                continue
            assert f.name in keys, (name, f.name)
            expected = schema.REQUIRED if f.default is dataclasses.MISSING else f.default
            assert keys[f.name].default == expected or keys[f.name].default is expected
    control = {k.name: k.default for k in schema.CONTROL.keys}
    assert control["scale"] == LawSpec.mode and control["gain"] == LawSpec.gain
    assert (control["normalize"], control["max_speed"]) == (LawSpec.normalize, LawSpec.max_speed)


def test_a_file_that_gives_only_what_is_required_has_the_models_defaults() -> None:
    sc = parse_scenario(
        "[formation]\nagents = 4\nedges = [[1,2],[2,3],[3,4],[1,3],[4,1]]\n"
        "shape_sq = [3,3,3,2,3]\ninitial = [[0,0],[1,0],[1,2],[0,2]]\n"
        "[target]\nposition = [2.3, 0.5]\n[mission]\nwaypoints = [[5, 0]]\ncruise = 0.5\n"
        "[safety]\nmin_separation = 0.1\n"
    )
    assert sc.control == dataclasses.replace(ControlConfig(law=LawSpec()), law=sc.control.law)
    assert dataclasses.replace(sc.control.law, scale_floor=None) == LawSpec()
    assert (sc.bus, sc.vehicle, sc.mavlink) == (BusTable(), VehicleTable(), MavlinkTable())
    assert sc.target == TargetConfig(position=(2.3, 0.5))
    assert sc.mission == Mission(sc.mission.waypoints, cruise=0.5)
    assert sc.safety == Safety(0.1) and sc.rigidity == "minimal" and sc.name == "scenario"


def _probe_doc(table: str, key: str, value: Any) -> dict[str, Any]:
    doc = _good()
    if table == "":
        doc[key] = value
    else:
        doc.setdefault(table, {}).update(FILLING.get(table, {}))
        doc[table][key] = value
    return doc


KEYS = [("", k.name) for k in schema.NAME] + [
    (t.name, k.name) for t in schema.TABLES for k in t.keys
]


@pytest.mark.parametrize(("table", "key"), KEYS, ids=[f"{t}.{k}" for t, k in KEYS])
def test_a_wrong_value_of_any_key_names_the_table_and_key(table: str, key: str) -> None:
    where = f"[{table}] {key}" if table else key
    message = _walk(_probe_doc(table, key, {"bogus": 1}))
    assert message is not None and message.startswith(f"{where}: "), message
    assert "found" in message and ("expected" in message or "must be" in message), message
    assert "$." not in message and "Expected `" not in message  # no library's wording
    assert _check_agreement(_probe_doc(table, key, {"bogus": 1})) == "both refuse"


REQUIRED = [(t.name, k.name) for t in schema.TABLES for k in t.keys if k.default is schema.REQUIRED]


@pytest.mark.parametrize(("table", "key"), REQUIRED, ids=[f"{t}.{k}" for t, k in REQUIRED])
def test_a_missing_required_key_is_named(table: str, key: str) -> None:
    doc = _probe_doc(table, key, None)
    del doc[table][key]
    assert _walk(doc) == f"[{table}] {key}: required, missing"
    assert _check_agreement(doc) == "both refuse"


@pytest.mark.parametrize("table", schema.TABLES, ids=[t.name for t in schema.TABLES])
def test_an_unknown_key_of_any_table_is_refused_with_the_known_ones(table: schema.Table) -> None:
    doc = _probe_doc(table.name, "bogus_key", 1)
    known = ", ".join(sorted(k.name for k in table.keys))
    assert _walk(doc) == f"[{table.name}] unknown key 'bogus_key'; known: {known}"
    assert _check_agreement(doc) == "both refuse"


#: Messages the schema gives more precisely than the hand-written loader did (issue 25.2).
PRECISE = [
    ("formation", "edges", [[1, 2], [2, 3], [3], [1, 3], [4, 1]],
     r"^\[formation\] edges\[2\]: expected \[i, j\], a pair of 1-based agent ids, found \[3\]$"),
    ("formation", "initial", [[0, 0], [1, 0], [1, 2, 3], [0, 2]],
     r"^\[formation\] initial\[2\]: expected an \[x, y\] pair, found \[1, 2, 3\]$"),
    ("formation", "agents", "four",
     r"^\[formation\] agents: expected an integer >= 3, found 'four'$"),
    ("formation", "shape_sq", 5,
     r"^\[formation\] shape_sq: expected a list of squared edge lengths, m\^2, found int 5$"),
    ("mavlink", "sysids", [1, 2, 0, 4],
     r"^\[mavlink\] sysids\[2\]: expected an integer in 1\.\.254"),
    ("mavlink", "endpoints", ["udpin:0:1", ""], r"^\[mavlink\] endpoints\[1\]: expected a conn"),
    ("mavlink", "origin", [91, 8.5, 488], r"^\[mavlink\] origin\[0\] \(lat_deg\): must be in "
     r"\[-90, 90\] deg, found 91$"),
    ("mavlink", "origin", [47, 8.5, 2e5], r"^\[mavlink\] origin\[2\] \(alt_m\): must be in "
     r"\[-100000, 100000\] m, found 200000\.0$"),
    ("target", "seed", -1, r"^\[target\] seed: expected an integer >= 0, found -1$"),
    ("mission", "waypoints", [[0, 0]] * 10_001,
     r"^\[mission\] waypoints: must be at most 10000 waypoints, found 10001$"),
    ("mission", "cruise", "fast", r"^\[mission\] cruise: expected a number, found str 'fast'$"),
    ("safety", "alpha", math.inf, r"^\[safety\] alpha: must be finite, found inf$"),
    ("mavlink", "setpoint_hz", 0, r"^\[mavlink\] setpoint_hz: must be >= 10 \(PX4 and ArduPilot"),
]  # fmt: skip


@pytest.mark.parametrize(("table", "key", "value", "match"), PRECISE, ids=[p[1] for p in PRECISE])
def test_the_messages_name_the_element_and_what_was_found(table, key, value, match) -> None:
    message = _walk(_probe_doc(table, key, value))
    assert message is not None and re.search(match, message), message


def test_a_long_value_is_cut_in_the_message() -> None:
    message = _walk(_probe_doc("mavlink", "origin", list(range(500))))
    assert message is not None and message.endswith("...") and len(message) < 200


def test_the_json_schema_uses_only_the_keywords_the_validator_knows() -> None:
    assert js.keywords_used(JSON_SCHEMA) <= js.KEYWORDS | js.ANNOTATIONS
    assert JSON_SCHEMA["additionalProperties"] is False
    assert set(JSON_SCHEMA["properties"]) == {"name", *(t.name for t in schema.TABLES)}


def test_python_m_shapeform_scenario_prints_the_json_schema() -> None:
    out = subprocess.run([sys.executable, "-m", "shapeform.scenario"], capture_output=True,
                         text=True, timeout=60, check=True)  # fmt: skip
    assert json.loads(out.stdout) == json.loads(json.dumps(JSON_SCHEMA))
    assert out.stderr == ""


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_every_shipped_file_is_valid_under_the_json_schema(path) -> None:
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    assert _walk(doc) is None and js.errors(JSON_SCHEMA, doc) == []


CASES = [(label, text) for label, text, _ in BAD + BOUNDED if label != "not toml"]


@pytest.mark.parametrize(("label", "text"), CASES, ids=[c[0] for c in CASES])
def test_the_json_schema_agrees_with_the_loader_on_the_bad_files(label: str, text: str) -> None:
    doc = tomllib.loads(text)
    if not _json_representable(doc):
        pytest.skip("nan or inf: no JSON for it (the loader alone refuses)")
    _check_agreement(doc)


def test_the_json_schema_agrees_with_the_loader_on_mutated_files() -> None:
    """400 bundled scenarios with 1-3 values made extreme, keys deleted or added, lists cut
    (tests/shapeform/cli_fuzz.py): the JSON Schema never refuses a file whose keys the loader
    takes, and refuses every one it refuses, except what only the agent count can say."""
    outcomes: dict[str, int] = {}
    for seed in range(400):
        try:
            doc = tomllib.loads(mutate_scenario(random.Random(f"schema-{seed}")))
        except tomllib.TOMLDecodeError:
            continue
        if _json_representable(doc):
            outcome = _check_agreement(doc)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes["both accept"] > 30 and outcomes["both refuse"] > 100, outcomes
