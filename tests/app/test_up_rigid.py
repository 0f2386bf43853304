"""`shapeform up` in lockstep on a rigid graph with redundant edges equals the in-process
Euler run bit for bit (issue 21, as test_up_lockstep.py for the minimal graphs): the
coordinator and the agents call the same law, whose weights now cover the larger G_tri."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.formation.simulate import simulate_euler
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from tests.app.test_up_lockstep import TOLERANCE, run_up
from tests.helpers import Child

RIGID_HEXAGON = """\
# Six agents to a regular hexagon over the hexagon-6 graph plus two diagonals (2 redundant).
name = "rigid-hexagon-6"

[formation]
agents = 6
rigidity = "rigid"
edges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1], [1, 3], [1, 4], [1, 5], [2, 5], [3, 6]]
shape_points = [[1, 0], [0.5, 0.8660254], [-0.5, 0.8660254], [-1, 0], [-0.5, -0.8660254], \
[0.5, -0.8660254]]
initial = [[2.2, 0.3], [1.0, 1.9], [-0.8, 1.6], [-2.1, 0.2], [-1.2, -1.7], [1.1, -1.5]]

[control]
scale = "varying"
normalize = "unit"
rate_hz = 50
max_speed = 2.0
duration = 4
"""


@pytest.mark.slow
def test_lockstep_equals_euler_on_a_rigid_graph(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    path = tmp_path / "rigid-hexagon-6.toml"
    path.write_text(RIGID_HEXAGON)
    scenario = load_scenario(path, overrides={"mode": "lockstep"})
    assert scenario.graph.redundancy == 2
    metrics = run_up(spawn, tmp_path / "run", str(path), "--mode", "lockstep")
    reference = simulate_euler(
        law_for(scenario), scenario.initial, duration=4.0, dt=scenario.control.dt
    )
    z = np.array(json.loads((tmp_path / "run" / "trajectory.json").read_text())["z"])
    assert z.shape == reference.z.shape
    diff = float(np.max(np.abs(z - reference.z)))
    assert diff <= TOLERANCE, f"max |z_up - z_euler| = {diff:.3e}"
    assert metrics["observed"]["holds"] == 0
