"""Scenario files: the bundled ones load; every bad file gets its own specific message."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from shapeform.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]

GOOD = """
name = "t"
[formation]
agents = 4
edges = [[1,2],[2,3],[3,4],[1,3],[4,1]]
shape_sq = [3,3,3,2,3]
initial = [[0,0],[1,0],[1,2],[0,2]]
[control]
scale = "varying"
max_speed = 2.0
rate_hz = 50
duration = 10
"""


def variant(old: str, new: str) -> str:
    assert old in GOOD, old  # guards the test table itself, not input
    return GOOD.replace(old, new)


BAD = [
    (
        "shape count",
        variant("shape_sq = [3,3,3,2,3]", "shape_sq = [3,3,3,2]"),
        r"shape_sq: expected 5 squared lengths \(one per edge\), found 4",
    ),
    (
        "initial count",
        variant("[0,2]]", "[0,2],[5,5]]"),
        r"initial: expected 4 points \(one per agent\), found 5",
    ),
    (
        "too few edges",
        variant("edges = [[1,2],[2,3],[3,4],[1,3],[4,1]]", "edges = [[1,2],[2,3],[3,4],[1,3]]"),
        r"not minimally rigid: 4 agents need 2n-3 = 5 edges, found 4",
    ),
    (
        "duplicate edge",
        variant("[4,1]]", "[2,1]]"),
        r"edges\[4\] duplicates edges\[0\] \(agents 2 and 1\)",
    ),
    ("self-loop", variant("[4,1]]", "[4,4]]"), r"edges\[4\] is a self-loop on agent 4"),
    (
        "agent out of range",
        variant("[4,1]]", "[4,7]]"),
        r"edges\[4\] joins agent 7, but the scenario has 4 agents",
    ),
    (
        "zero id",
        variant("[4,1]]", "[4,0]]"),
        r"edges\[4\] joins agent 0, but the scenario has 4 agents",
    ),
    (
        "collinear initial",
        variant("initial = [[0,0],[1,0],[1,2],[0,2]]", "initial = [[0,0],[1,0],[2,0],[3,0]]"),
        r"initial positions are collinear",
    ),
    (
        "unrealizable shape",
        variant("shape_sq = [3,3,3,2,3]", "shape_sq = [1,1,1,100,1]"),
        r"no planar geometry has these squared edge lengths",
    ),
    (
        "negative shape",
        variant("shape_sq = [3,3,3,2,3]", "shape_sq = [3,3,-3,2,3]"),
        r"shape_sq\[2\]: must be in \[1e-12, 1e\+14\] m\^2, found -3",
    ),
    (
        "nan shape",
        variant("shape_sq = [3,3,3,2,3]", "shape_sq = [3,3,nan,2,3]"),
        r"shape_sq\[2\]: must be finite, found nan",
    ),
    (
        "inf initial",
        variant("[1,2],[0,2]]", "[1,inf],[0,2]]"),
        r"initial\[2\]: expected finite numbers",
    ),
    (
        "zero speed",
        variant("max_speed = 2.0", "max_speed = 0"),
        r"\[control\] max_speed: must be > 0, found 0",
    ),
    (
        "negative rate",
        variant("rate_hz = 50", "rate_hz = -5"),
        r"\[control\] rate_hz: must be > 0, found -5",
    ),
    (
        "unknown key",
        variant("max_speed = 2.0", "max_speed = 2.0\nmax_sped = 3"),
        r"\[control\] unknown key 'max_sped'",
    ),
    ("unknown table", GOOD + "\n[controls]\ngain = 1\n", r"unknown key 'controls' at top level"),
    (
        "type error",
        variant("rate_hz = 50", 'rate_hz = "fast"'),
        r"\[control\] rate_hz: expected a number, found str 'fast'",
    ),
    (
        "bad scale",
        variant('scale = "varying"', 'scale = "biggest"'),
        r'\[control\] scale: expected "varying", "optimal-constant"',
    ),
    (
        "negative fixed scale",
        variant('scale = "varying"', "scale = -0.5"),
        r"a fixed scale must be positive and finite, found -0.5",
    ),
    (
        "bad final",
        variant('scale = "varying"', "scale = { final = 0 }"),
        r"scale.final: must be a positive finite number, found 0",
    ),
    (
        "bad normalize",
        variant('scale = "varying"', 'scale = "varying"\nnormalize = "unitless"'),
        r'\[control\] normalize: expected "unit", "paper" or "size-free", found \'unitless\'',
    ),
    (
        "both shapes",
        variant(
            "shape_sq = [3,3,3,2,3]",
            "shape_sq = [3,3,3,2,3]\nshape_points = [[0,0],[1,0],[1,1],[0,1]]",
        ),
        r"give exactly one of shape_sq or shape_points",
    ),
    (
        "collinear shape points",
        variant("shape_sq = [3,3,3,2,3]", "shape_points = [[0,0],[1,0],[2,0],[3,0]]"),
        r"shape_points are collinear",
    ),
    (
        "too few agents",
        variant("agents = 4", "agents = 2"),
        r"a formation needs at least 3 agents, found 2",
    ),
    ("not toml", "name = \n", r"not valid TOML"),
    (
        "bad bus mode",
        GOOD + '\n[bus]\nmode = "fast"\n',
        r'\[bus\] mode: expected "lockstep" or "realtime"',
    ),
    ("slow setpoints", GOOD + "\n[mavlink]\nsetpoint_hz = 5\n", r"setpoint_hz: must be >= 10"),
    (
        "bad target",
        GOOD + "\n[target]\nposition = [1]\n",
        r"\[target\] position: expected \[x, y\] finite numbers",
    ),
    (
        "bad autopilot",
        GOOD + '\n[mavlink]\nautopilot = "betaflight"\n',
        r'\[mavlink\] autopilot: expected "ardupilot", "px4" or "auto", found \'betaflight\'',
    ),
    (
        "zero heartbeat timeout",
        GOOD + "\n[mavlink]\nheartbeat_timeout = 0\n",
        r"\[mavlink\] heartbeat_timeout: must be > 0, found 0",
    ),
    (
        "text telemetry rate",
        GOOD + '\n[mavlink]\ntelemetry_hz = "fast"\n',
        r"\[mavlink\] telemetry_hz: expected a number, found str 'fast'",
    ),
    (
        "negative arm timeout",
        GOOD + "\n[mavlink]\narm_timeout = -1\n",
        r"\[mavlink\] arm_timeout: must be > 0, found -1",
    ),
]


@pytest.mark.parametrize(("label", "text", "match"), BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_has_a_specific_message(label: str, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(text)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


@pytest.mark.parametrize("name", ["paper-e1", "paper-e4", "hexagon-6"])
def test_bundled_scenarios_load(name: str) -> None:
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    assert s.name == name and len(s.hash) == 16


@pytest.mark.parametrize("normalize", ["unit", "paper", "size-free"])
def test_every_normalisation_is_accepted(normalize: str) -> None:
    s = parse_scenario(
        variant('scale = "varying"', f'scale = "varying"\nnormalize = "{normalize}"')
    )
    assert s.control.law.normalize == normalize
    over = parse_scenario(GOOD, overrides={"normalize": normalize})
    assert over.control.law.normalize == normalize


def test_normalize_default_is_unit_and_a_number_is_refused() -> None:
    assert parse_scenario(GOOD).control.law.normalize == "unit"
    with pytest.raises(
        ScenarioError, match=r'normalize: expected "unit", "paper" or "size-free", found 3'
    ):
        parse_scenario(variant('scale = "varying"', 'scale = "varying"\nnormalize = 3'))


def test_cli_normalize_choices_are_the_three() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shapeform",
            "simulate",
            str(ROOT / "scenarios" / "paper-e1.toml"),
            "--normalize",
            "metric",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "choose from 'unit', 'paper', 'size-free'" in proc.stderr


def test_overrides_beat_the_file_and_enter_the_hash() -> None:
    base = parse_scenario(GOOD)
    over = parse_scenario(GOOD, overrides={"duration": 3.0, "scale": 0.3})
    assert (
        over.control.duration == 3.0
        and over.control.law.mode == "fixed"
        and over.control.law.value == 0.3
    )
    assert over.hash != base.hash


@pytest.mark.parametrize(
    ("label", "text", "match"), BAD[:6] + BAD[14:17], ids=[b[0] for b in BAD[:6] + BAD[14:17]]
)
def test_cli_exits_2_with_the_message_and_no_traceback(
    tmp_path: Path, label: str, text: str, match: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "shapeform", "simulate", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert str(path) in proc.stderr
    import re

    assert re.search(match, proc.stderr)
