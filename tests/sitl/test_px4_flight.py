"""REAL PX4 SITL (SIH, three vehicles, one private network namespace) flown by
``shapeform up scenarios/sitl-px4.toml --mode realtime --arm-and-fly``.

The fleet boots once for the module (~5 s until ready); the tests run in file order on one
worker (``make test`` distributes by module: ``--dist loadscope``): the time-varying scale
from the ground (arm-and-fly: zero velocity streamed first, OFFBOARD, arm, climb), then a
fixed scale on the vehicles already flying (taken over in OFFBOARD without arming).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.scenario import load_scenario

from tests.helpers import Child
from tests.sitl.fleet import Fleet
from tests.sitl.flights import (
    PX4_SCENARIO,
    Flight,
    check_fleet,
    check_isolated,
    finish_up,
    start_up,
)
from tests.sitl.harness import MAV_AUTOPILOT_PX4

pytestmark = pytest.mark.slow
STAY_S = 15.0  # s of the end checked in metres
# PX4 SIH wanders by a few cm at a few cm/s commanded (it follows small velocity setpoints
# with ~1 s of lag): gain 0.3 or 1, telemetry 10 or 20 Hz, a 0.2-1 s position lead: the same
# floor, measured. A relative shape error is the wrong yardstick for that wander (one sample
# of it decides `converged`, and a loaded CI run ended a held formation at a median of
# 2.3e-3 against 1e-3), so the end of a run is judged in metres: over the last STAY_S, the
# farthest agent from the best-fitting similar copy of the shape (formation.shapes.
# fit_similar) has a median within HOLD_M and a maximum within WANDER_M. Measured on the
# 60 m triangle: medians 1.4-2.1 cm and maxima 3.4-4.8 cm in four runs on a quiet machine,
# 1.6-2.5 cm and 3.6-4.6 cm in four with six busy loops beside; a formation not formed is
# metres off (the start, an equilateral triangle, is 11.0 m from the nearest right isosceles one).
HOLD_M = 0.15
WANDER_M = 0.30
FIXED = ("--scale", "1.0")  # legs of 56.6 m (|e|^2 = 2 s Sbar with Sbar = 1600 m^2)


def _held_in_metres(flight: Flight) -> None:
    median, worst = flight.deviation_in_last(STAY_S)
    assert median <= HOLD_M and worst <= WANDER_M, (
        f"over the last {STAY_S:g} s the farthest agent from the shape was {median:.3f} m "
        f"(median) and {worst:.3f} m (max); relative shape error median "
        f"{flight.median_in_last(STAY_S):.2e}, final {flight.metrics['shape_error']:.2e}"
    )
    assert flight.deviation_m[-1] <= WANDER_M, flight.deviation_m[-1]


def test_the_fleet_is_ready_where_the_scenario_starts_and_unreachable_from_outside(
    px4_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]]
) -> None:
    check_fleet(px4_fleet, load_scenario(PX4_SCENARIO), MAV_AUTOPILOT_PX4)
    check_isolated(px4_fleet, netns_spawn(px4_fleet.namespace), PX4_SCENARIO)


def test_px4_formation_with_the_varying_scale_from_the_ground(
    px4_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(px4_fleet.namespace)
    flight = finish_up(*start_up(spawn, PX4_SCENARIO, tmp_path), PX4_SCENARIO)
    m = flight.metrics
    assert flight.code == 0, m.get("vehicle_problems") or flight.stderr[-40:]
    _held_in_metres(flight)
    for v in m["vehicles"]:
        assert (v["flew"], v["armed"], v["mode"], v["lost_at"]) == (True, True, "OFFBOARD", None)
        assert v["mode_changes"][-1]["mode"] == "OFFBOARD" and v["relative_alt_m"] > 8.0
    log = (flight.run_dir / "logs" / "bridge.log").read_text()
    assert "px4-metadata" in log and "events metadata fetched over MAVLink FTP" in log


def test_px4_formation_with_a_fixed_scale_taken_over_in_the_air(
    px4_fleet: Fleet, netns_spawn: Callable[..., Callable[..., Child]], tmp_path: Path
) -> None:
    spawn = netns_spawn(px4_fleet.namespace)
    child, run_dir = start_up(spawn, PX4_SCENARIO, tmp_path, *FIXED)
    flight = finish_up(child, run_dir, PX4_SCENARIO, *FIXED)
    m = flight.metrics
    assert flight.code == 0, m.get("vehicle_problems") or flight.stderr[-40:]
    assert m["final_scale"] == pytest.approx(1.0, rel=0.02)
    _held_in_metres(flight)
