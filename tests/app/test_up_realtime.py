"""`shapeform up --mode realtime` converges to the reference shape and scale."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.app.reference import reference_run
from shapeform.scenario import load_scenario

from tests.app.fleet import SCENARIOS
from tests.app.test_up_lockstep import run_up
from tests.helpers import Child


@pytest.mark.slow
def test_realtime_converges_to_the_reference_scale(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    path = SCENARIOS / "paper-e1.toml"
    metrics = run_up(spawn, tmp_path, str(path), "--mode", "realtime", "--duration", "6")
    scenario = load_scenario(path, overrides={"mode": "realtime", "duration": 6.0})
    _, _, reference = reference_run(scenario, integrator="ode")
    assert metrics["mode"] == "realtime"
    assert metrics["ticks"] == 300
    assert metrics["shape_error"] < 1e-3
    assert metrics["converged"] is True
    # realtime's path, hence its final scale, moves with late ticks under load (2.3% off in a
    # fresh-clone CI run of 5c3d644); 5% still tells the varying scale (0.287) from s_c* (0.5)
    assert abs(metrics["final_scale"] - reference["final_scale"]) <= 0.05 * reference["final_scale"]
    assert all(code == 0 for name, code in metrics["children"].items() if name != "router")
