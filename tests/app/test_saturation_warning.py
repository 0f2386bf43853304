"""The coordinator's start-up gain warning and the "size-free" normalisation on the bus.

A 30 m triangle at ``max_speed = 5`` m/s: with ``gain = 1`` under ``"unit"`` the law runs at
the speed limit (the initial unsaturated speed is ~3.5 km/s), so the coordinator logs one
WARNING with the suggested gain; under ``"size-free"`` the same run in lockstep still equals
the in-process Euler run bit for bit, for a varying and a constant scale.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.coordinator.core import CoordinatorCore
from shapeform.formation.advice import first_second_saturation
from shapeform.formation.simulate import simulate_euler
from shapeform.scenario import load_scenario, parse_scenario
from shapeform.scenario.law import law_for

from tests.app.test_up_lockstep import run_up
from tests.helpers import Child

TRIANGLE_30M = """
# 30 m triangle to a 20 m equilateral one; max_speed 5 m/s (a small multicopter's cruise).
name = "triangle-30m"
[formation]
agents = 3
edges = [[1, 2], [2, 3], [3, 1]]
shape_points = [[0, 0], [20, 0], [10, 17.320508]]
initial = [[0, 0], [30, 0], [10, 20]]
[control]
scale = "varying"
normalize = "unit"
gain = 1.0
rate_hz = 20
max_speed = 5.0
duration = 2
"""


def scenario_file(tmp_path: Path, text: str = TRIANGLE_30M) -> Path:
    path = tmp_path / "triangle-30m.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("scale", ["optimal-constant", 0.4])
def test_a_constant_scale_says_size_free_on_the_wire(scale: str | float) -> None:
    for normalize, expected in (("unit", None), ("paper", None), ("size-free", "size-free")):
        sc = parse_scenario(TRIANGLE_30M, overrides={"scale": scale, "normalize": normalize})
        assert CoordinatorCore(law_for(sc)).gains_fields(sc.initial)["normalize"] == expected


def test_core_warns_for_unit_and_not_for_the_suggested_size_free_gain() -> None:
    sc = parse_scenario(TRIANGLE_30M)
    text = CoordinatorCore(law_for(sc)).saturation_warning(sc.initial, dt=sc.control.dt)
    assert text is not None and text.startswith(
        "[control] gain = 1 saturates max_speed = 5 m/s in 100% of"
    )
    advice = first_second_saturation(law_for(sc), sc.initial, dt=sc.control.dt)
    tuned = parse_scenario(
        TRIANGLE_30M, overrides={"normalize": "size-free", "gain": advice.size_free_gain}
    )
    assert (
        CoordinatorCore(law_for(tuned)).saturation_warning(tuned.initial, dt=tuned.control.dt)
        is None
    )
    everyone_at_one_point = np.zeros((3, 2))
    assert CoordinatorCore(law_for(sc)).saturation_warning(everyone_at_one_point, dt=0.05) is None


def _coordinator_warnings(run_dir: Path) -> list[str]:
    log = (run_dir / "logs" / "coordinator.log").read_text()
    return [line for line in log.splitlines() if "saturates max_speed" in line]


@pytest.mark.slow
def test_up_logs_one_warning_with_the_suggestion(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    path = scenario_file(tmp_path)
    run_up(spawn, tmp_path / "run", str(path), "--mode", "lockstep", timeout=90.0)
    sc = load_scenario(path)
    advice = first_second_saturation(law_for(sc), sc.initial, dt=sc.control.dt)
    lines = _coordinator_warnings(tmp_path / "run")
    assert len(lines) == 1, lines
    assert (
        "WARNING coordinator: [control] gain = 1 saturates max_speed = 5 m/s in 100% of" in lines[0]
    )
    assert f"try gain = {advice.suggested_gain:g} " in lines[0]
    assert (
        f'normalize = "size-free" with gain = {advice.size_free_gain:g} (a rate in 1/s)' in lines[0]
    )
    assert "(from the positions of tick 0)" in lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("scale", ["varying", "optimal-constant"])
def test_size_free_lockstep_equals_euler_bit_for_bit(
    spawn: Callable[..., Child], tmp_path: Path, scale: str
) -> None:
    path = scenario_file(tmp_path)
    args = ("--normalize", "size-free", "--gain", "0.3", "--scale", scale, "--mode", "lockstep")
    metrics = run_up(spawn, tmp_path / "run", str(path), *args, timeout=90.0)
    sc = load_scenario(
        path, overrides={"normalize": "size-free", "gain": 0.3, "scale": scale, "mode": "lockstep"}
    )
    reference = simulate_euler(
        law_for(sc), sc.initial, duration=sc.control.duration, dt=sc.control.dt
    )
    z = np.array(json.loads((tmp_path / "run" / "trajectory.json").read_text())["z"])
    assert z.shape == reference.z.shape
    np.testing.assert_array_equal(z, reference.z)
    assert metrics["normalize"] == "size-free" and metrics["observed"]["holds"] == 0
    assert _coordinator_warnings(tmp_path / "run") == []  # 0.3 1/s: speeds of a few m/s
