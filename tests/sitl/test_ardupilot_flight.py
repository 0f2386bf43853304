"""REAL ArduCopter SITL (three copters, one private network namespace) flown by
``shapeform up SCENARIO --mode realtime --arm-and-fly``.

The fleet boots once for the module (~42 s until the EKF uses GPS); the tests run in file
order on one worker (``make test`` distributes by module: ``--dist loadscope``): a mission
from the ground (scenarios/sitl-mission.toml: arm-and-fly to three altitude layers, two
waypoints 100 m apart, the safety filter), then the time-varying scale and a fixed scale
on the copters already flying (taken over in GUIDED without arming), then one copter
SIGKILLed mid-flight (destroys the fleet: last).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.app.flights import VEHICLE_EXIT_CODE
from shapeform.scenario import load_scenario

from tests.helpers import Child, wait_until
from tests.sitl.fleet import Fleet
from tests.sitl.flights import (
    ARDUPILOT_SCENARIO,
    CONVERGED,
    MISSION_SCENARIO,
    check_fleet,
    check_isolated,
    finish_up,
    start_up,
)
from tests.sitl.harness import MAV_AUTOPILOT_ARDUPILOTMEGA

pytestmark = pytest.mark.slow
STAY_S = 15.0  # s: the shape error stays below CONVERGED at least this long, to the end
FIXED = ("--scale", "0.25")  # legs of 28.3 m (|e|^2 = 2 s Sbar with Sbar = 1600 m^2)


def test_the_fleet_is_ready_where_the_scenario_starts_and_unreachable_from_outside(
    ardupilot_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]]
) -> None:
    check_fleet(ardupilot_fleet, load_scenario(ARDUPILOT_SCENARIO), MAV_AUTOPILOT_ARDUPILOTMEGA)
    check_isolated(ardupilot_fleet, netns_spawn(ardupilot_fleet.namespace), ARDUPILOT_SCENARIO)


def test_a_mission_from_the_ground_on_layers_through_two_waypoints(
    ardupilot_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(ardupilot_fleet.namespace)
    flight = finish_up(*start_up(spawn, MISSION_SCENARIO, tmp_path), MISSION_SCENARIO)
    m = flight.metrics
    assert flight.code == 0, m.get("vehicle_problems") or flight.stderr[-40:]
    mission = m["mission"]
    assert mission["waypoints_reached"] == 2, mission
    assert max(mission["shape_error_at_waypoints"]) <= 1e-2, mission  # the shape, on the way
    assert m["converged"] and m["shape_error"] <= CONVERGED, m
    assert m["min_separation_observed"] >= 5.0 * 0.98, m  # [safety] min_separation 5 m
    layers = [v["relative_alt_m"] for v in m["vehicles"]]
    assert layers == pytest.approx([10.0, 14.0, 18.0], abs=1.5), layers  # [mavlink] altitude
    for v in m["vehicles"]:
        assert [c["mode"] for c in v["mode_changes"]] == ["STABILIZE", "GUIDED"]


def test_formation_with_the_varying_scale_taken_over_in_the_air(
    ardupilot_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(ardupilot_fleet.namespace)
    flight = finish_up(*start_up(spawn, ARDUPILOT_SCENARIO, tmp_path), ARDUPILOT_SCENARIO)
    m = flight.metrics
    assert flight.code == 0, m.get("vehicle_problems") or flight.stderr[-40:]
    assert m["converged"] and m["shape_error"] <= CONVERGED, m
    assert flight.error_in_last(STAY_S) <= CONVERGED  # converged, and stays so to the end
    for v in m["vehicles"]:
        assert (v["flew"], v["armed"], v["mode"], v["lost_at"]) == (True, True, "GUIDED", None)
        assert [c["mode"] for c in v["mode_changes"]] == ["GUIDED"]  # in the air already
        assert v["relative_alt_m"] > 8.0
    assert m["vehicle_problems"] == [] and m["vehicles_lost"] == []


def test_formation_with_a_fixed_scale_taken_over_in_the_air(
    ardupilot_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(ardupilot_fleet.namespace)
    child, run_dir = start_up(spawn, ARDUPILOT_SCENARIO, tmp_path, *FIXED)
    flight = finish_up(child, run_dir, ARDUPILOT_SCENARIO, *FIXED)
    m = flight.metrics
    assert flight.code == 0, m.get("vehicle_problems") or flight.stderr[-40:]
    assert m["scale_mode"] == "fixed" and m["final_scale"] == pytest.approx(0.25, rel=0.02)
    assert m["converged"] and flight.error_in_last(STAY_S) <= CONVERGED
    log = (run_dir / "logs" / "bridge.log").read_text()
    assert log.count("already armed and airborne") == 3 and "takeoff" not in log.lower()


def test_a_copter_killed_mid_flight_is_reported_and_fails_the_run(
    ardupilot_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(ardupilot_fleet.namespace)
    child, run_dir = start_up(spawn, ARDUPILOT_SCENARIO, tmp_path)
    log = run_dir / "up.log"
    wait_until(
        lambda: log.exists() and log.read_text().count("starting at tick") >= 3,
        timeout=200.0,
        interval=0.2,
        what="every agent ticking",
    )
    victim = ardupilot_fleet.vehicles[1]  # agent 2
    os.kill(victim.pid, signal.SIGKILL)
    flight = finish_up(child, run_dir, ARDUPILOT_SCENARIO)
    m = flight.metrics
    assert flight.code == VEHICLE_EXIT_CODE
    assert m["vehicles_lost"] == [2], (m.get("vehicle_problems"), flight.stderr[-30:])
    first = next(line for line in flight.stderr if "VEHICLE PROBLEM" in line)
    assert "agent 2 (sysid 2): vehicle lost at" in first
    bridge_log = (run_dir / "logs" / "bridge.log").read_text()
    assert "link-down" in bridge_log and "heartbeat-lost" in bridge_log
