"""`shapeform up` in lockstep equals the in-process Euler run bit for bit (DESIGN.md §2
asks for ~1e-9; the processes run the same law code on the same floats, and JSON carries
each float exactly, so the difference is 0.0, which README and docs/RUNTIME.md claim)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.formation.simulate import simulate_euler
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from tests.app.fleet import SCENARIOS
from tests.helpers import Child, shapeform_cmd

#: The largest position difference allowed against the Euler run, m: none.
TOLERANCE = 0.0


def run_up(spawn: Callable[..., Child], run_dir: Path, *args: str, timeout: float = 120.0) -> dict:
    child = spawn(shapeform_cmd("up", *args, "--json", "--run-dir", str(run_dir)), timeout=timeout)
    code = child.proc.wait(timeout=timeout)
    child.close()
    assert code == 0, f"up exited {code}:\n" + "\n".join(child.stderr_lines[-40:])
    return json.loads(child.stdout_lines[-1])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-e1", "hexagon-6"])
def test_lockstep_equals_euler(spawn: Callable[..., Child], tmp_path: Path, name: str) -> None:
    path = SCENARIOS / f"{name}.toml"
    metrics = run_up(spawn, tmp_path, str(path), "--duration", "4", "--mode", "lockstep")
    scenario = load_scenario(path, overrides={"duration": 4.0, "mode": "lockstep"})
    reference = simulate_euler(
        law_for(scenario), scenario.initial, duration=4.0, dt=scenario.control.dt
    )
    observed = json.loads((tmp_path / "trajectory.json").read_text())
    z = np.array(observed["z"])
    assert z.shape == reference.z.shape
    diff = float(np.max(np.abs(z - reference.z)))
    assert diff <= TOLERANCE, f"max |z_up - z_euler| = {diff:.3e}"
    assert metrics["ticks"] == scenario.ticks == 200
    assert metrics["observed"]["carried_forward"] == 0
    assert metrics["observed"]["holds"] == 0
    assert metrics["integrator"] == "distributed-lockstep"
    np.testing.assert_allclose(metrics["final_positions"], reference.z[-1], rtol=0, atol=TOLERANCE)
    assert set(metrics["children"]) == {
        "router",
        "coordinator",
        *(f"agent-{i}" for i in range(1, scenario.n + 1)),
    }
    assert (tmp_path / "logs" / "agent-1.log").is_file()
    # the coordinator's own log says whether it worked, from the same metrics code as `up`
    log = (tmp_path / "logs" / "coordinator.log").read_text()
    done = [line for line in log.splitlines() if "coordinator: done at tick 200: " in line]
    assert len(done) == 1, log[-2000:]
    assert f"final scale {metrics['final_scale']:.6g}, " in done[0]
    assert f"shape error {metrics['shape_error']:.3e}, " in done[0]
    assert f"converged {str(metrics['converged']).lower()}" in done[0]


@pytest.mark.slow
def test_a_mission_with_the_safety_filter_equals_euler(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    """scenarios/mission-square.toml (waypoints, shared max_speed, the safety filter): the
    coordinator's guidance in Gains and every agent's command give the in-process guided
    Euler run (formation.mission.simulate_guided) bit for bit."""
    from shapeform.formation.mission import simulate_guided

    path = SCENARIOS / "mission-square.toml"
    record = tmp_path / "run.mcap"
    metrics = run_up(
        spawn,
        tmp_path,
        str(path),
        "--duration",
        "16",
        "--mode",
        "lockstep",
        "--record",
        str(record),
        timeout=240.0,
    )
    scenario = load_scenario(path, overrides={"duration": 16.0, "mode": "lockstep"})
    ref = simulate_guided(
        law_for(scenario),
        scenario.initial,
        duration=16.0,
        dt=scenario.control.dt,
        mission=scenario.mission,
        safety=scenario.safety,
    )
    z = np.array(json.loads((tmp_path / "trajectory.json").read_text())["z"])
    assert float(np.max(np.abs(z - ref.trajectory.z))) <= TOLERANCE
    assert metrics["mission"]["waypoints_reached"] == 1  # the first corner at ~13.9 s
    assert metrics["mission"]["centroid_speed_error_max"] < 1e-9
    assert metrics["safety_active_fraction"] == pytest.approx(float(ref.safety_active.mean()))
    from shapeform.app.analysis import analyze_run, load_recording

    recorded = analyze_run(load_recording(record)).metrics
    assert recorded["mission"] == metrics["mission"]  # analyze reads the same from the file
    assert recorded["safety_active_fraction"] == metrics["safety_active_fraction"]
