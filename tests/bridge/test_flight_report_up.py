"""Honest run reports of ``shapeform up`` with MAVLink vehicles (issue 13), through the FAKE
autopilot (``shapeform.testing.fake_autopilot``, in a thread of the test: single integrators that
answer MAVLink, not a flight simulator; the real autopilots are flown in tests/sitl).

* a vehicle that goes silent mid-run: ``up`` exits 3, ``vehicles_lost`` names it, and the
  first line says which vehicle and why (the others still finish the shape);
* vehicles on the ground without ``--arm-and-fly``: nothing is streamed to them, the
  agents wait and give up with the reason, ``up`` exits 3 saying they never flew;
* the same vehicles with ``up --arm-and-fly``: armed, in GUIDED, they fly and converge;
* ``analyze`` of the recording reports what ``up`` reported.
"""

from __future__ import annotations

import json
import os
import re
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shapeform.app.flights import VEHICLE_EXIT_CODE
from shapeform.bridge.geodetic import GeoPoint, ned_to_geodetic
from shapeform.scenario import load_scenario

from shapeform.testing.fake_autopilot import FakeAutopilot
from tests.helpers import REPO, Child, shapeform_cmd, wait_until

E1 = REPO / "scenarios" / "paper-e1.toml"
Factory = Callable[..., FakeAutopilot]
OFFSET = np.array([30.0, -20.0])  # m north/east of the scenario's initial positions

pytestmark = pytest.mark.slow


def _fleet(
    fake_autopilot: Factory, tmp_path: Path, *, landed: bool = False, extra: str = ""
) -> tuple[FakeAutopilot, Path]:
    """Four fake vehicles at the E1 positions (+ OFFSET) and a mavlink copy of E1 on them."""
    scenario = load_scenario(E1)
    origin = GeoPoint(*scenario.mavlink.origin)
    homes = {
        i: ned_to_geodetic(float(x), float(y), 0.0, origin=origin)
        for i, (x, y) in enumerate(scenario.initial + OFFSET, start=1)
    }
    fake = fake_autopilot([1, 2, 3, 4], homes=homes, landed=landed, lifetime=150.0)
    path = tmp_path / "e1-mavlink.toml"
    path.write_text(
        E1.read_text() + '\n[vehicle]\nmodel = "mavlink"\n\n[mavlink]\n'
        f'url = "{fake.bridge_url}"\naltitude = 3.0\n{extra}'
    )
    return fake, path


def _up(
    spawn: Callable[..., Child], path: Path, run_dir: Path, *args: str, duration: float = 8.0
) -> Child:
    return spawn(
        shapeform_cmd(
            "up",
            str(path),
            "--mode",
            "realtime",
            "--duration",
            str(duration),
            "--json",
            "--run-dir",
            str(run_dir),
            *args,
        ),
        timeout=170,
    )


def _result(up: Child) -> tuple[int, dict[str, Any]]:
    code = up.proc.wait(timeout=160)
    return code, json.loads(up.stdout_lines[-1])


def test_a_vehicle_lost_mid_run_fails_the_run_and_says_which(
    fake_autopilot: Factory, spawn: Callable[..., Child], tmp_path: Path
) -> None:
    fake, path = _fleet(fake_autopilot, tmp_path)
    record = tmp_path / "run.mcap"
    up = _up(spawn, path, tmp_path / "run", "--record", str(record), duration=12.0)
    log = tmp_path / "run" / "up.log"
    # lose vehicle 2 once every agent ticks: no heartbeat, no position, as a killed SITL
    fake.wait_for(lambda: log.exists() and log.read_text().count("starting at tick") >= 4, 90.0)
    fake.go_silent(2)
    code, metrics = _result(up)
    assert code == VEHICLE_EXIT_CODE, "\n".join(up.stderr_lines[-30:])
    assert metrics["vehicles_lost"] == [2]
    lost = metrics["vehicles"][1]
    assert lost["agent"] == 2 and lost["flew"] and lost["lost_at"] is not None
    assert 0.0 < lost["lost_at"] < 12.0
    assert [v["flew"] for v in metrics["vehicles"]] == [True] * 4
    first = next(line for line in up.stderr_lines if "VEHICLE PROBLEM" in line)
    assert "agent 2 (sysid 2): vehicle lost at" in first and "HEARTBEAT of sysid 2 lost" in first
    assert metrics["vehicle_problems"] == [first.split("VEHICLE PROBLEM: ", 1)[1]]

    analyze = spawn(shapeform_cmd("analyze", str(record), "--json"), timeout=60)
    assert analyze.proc.wait(timeout=60) == VEHICLE_EXIT_CODE
    recorded = json.loads(analyze.stdout_lines[-1])
    assert recorded["vehicles_lost"] == [2]
    assert recorded["vehicle_problems"] == metrics["vehicle_problems"]
    assert recorded["vehicles"][1]["lost_at"] == lost["lost_at"]


def test_vehicles_on_the_ground_are_never_flown_without_arm_and_fly(
    fake_autopilot: Factory, spawn: Callable[..., Child], tmp_path: Path
) -> None:
    fake, path = _fleet(fake_autopilot, tmp_path, landed=True, extra="ready_timeout = 4.0\n")
    code, metrics = _result(_up(spawn, path, tmp_path / "run"))
    assert code == VEHICLE_EXIT_CODE
    assert [v["flew"] for v in metrics["vehicles"]] == [False] * 4
    problems = metrics["vehicle_problems"]
    assert len(problems) == 4 and all("never flew the setpoints" in p for p in problems)
    assert "disarmed, in STABILIZE, not GUIDED, on the ground" in problems[0]
    for i in range(1, 5):
        state = fake.snapshot(i)
        assert not state["armed"] and state["accepted"] == 0 and state["ned"] == (0.0, 0.0, 0.0)
    moving = [
        r
        for r in fake.messages("SET_POSITION_TARGET_LOCAL_NED")
        if (r.msg.vx, r.msg.vy) != (0.0, 0.0)
    ]
    assert moving == []  # nothing but zero velocity ever went out
    logs = [(tmp_path / "run" / "logs" / f"agent-{i}.log").read_text() for i in range(1, 5)]
    # the first agent to give up ends the run (the others are stopped): one says why
    assert any("did not fly the setpoints within 4 s" in log for log in logs)


def test_up_arm_and_fly_takes_off_and_converges(
    fake_autopilot: Factory, spawn: Callable[..., Child], tmp_path: Path
) -> None:
    fake, path = _fleet(fake_autopilot, tmp_path, landed=True)
    code, metrics = _result(_up(spawn, path, tmp_path / "run", "--arm-and-fly", duration=10.0))
    assert code == 0, metrics.get("vehicle_problems")
    assert metrics["converged"] and metrics["vehicle_problems"] == []
    for v in metrics["vehicles"]:
        assert (v["flew"], v["armed"], v["mode"], v["arm_and_fly"]) == (
            True,
            True,
            "GUIDED",
            "flying",
        )
        assert [c["mode"] for c in v["mode_changes"]] == ["STABILIZE", "GUIDED"]
    assert all(fake.snapshot(i)["armed"] for i in range(1, 5))


def test_a_bridge_killed_mid_run_fails_the_run_and_says_so(
    fake_autopilot: Factory, spawn: Callable[..., Child], tmp_path: Path
) -> None:
    _, path = _fleet(fake_autopilot, tmp_path)
    up = _up(spawn, path, tmp_path / "run", duration=30.0)
    log = tmp_path / "run" / "up.log"
    wait_until(
        lambda: log.exists() and log.read_text().count("starting at tick") >= 4,
        timeout=90.0,
        interval=0.1,
        what="every agent ticking",
    )
    pid = int(re.search(r"started bridge \(pid (\d+)\)", log.read_text()).group(1))
    os.kill(pid, signal.SIGKILL)
    code, metrics = _result(up)
    assert code == VEHICLE_EXIT_CODE
    assert metrics["vehicle_problems"][0] == "bridge: exited with code -9 during the run"
    assert any("VEHICLE PROBLEM: bridge: exited with code -9" in line for line in up.stderr_lines)
