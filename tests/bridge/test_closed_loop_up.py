"""Closed loop through the FAKE autopilot: ``[vehicle] model = "mavlink"`` converges.

``shapeform.testing.fake_autopilot`` (a fake: single integrators answering MAVLink, not
SITL) runs as a subprocess on an ephemeral UDP port with sysids 1..4, each home 30 m north
and 20 m west of the scenario's initial position about the ``[mavlink]`` origin. A copy of
paper-e1 says ``[vehicle] model = "mavlink"`` and ``[mavlink] url``; ``shapeform up --mode
realtime`` starts the bridge; every agent's position is the fake autopilot's, through the
bridge. With ``SHAPEFORM_MAVPROXY`` naming ``mavproxy.py``, the same loop also runs with
MAVProxy (a real MAVLink router) between the bridge and the fake autopilot.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shapeform.app.reference import reference_run
from shapeform.bridge.geodetic import GeoPoint, ned_to_geodetic
from shapeform.scenario import Scenario, load_scenario

from tests.helpers import PYTHON, REPO, Child, shapeform_cmd

E1 = REPO / "scenarios" / "paper-e1.toml"
#: E1 converges to ~1e-6 in 8 s on a quiet machine; 12 s leaves room for the start-up
#: delay of a loaded machine (an agent that learns the epoch late HOLDs the fleet until its
#: first State: a fresh-clone CI run at 8 s ended at 0.0166 through MAVProxy)
DURATION = 12.0
OFFSET = np.array([30.0, -20.0])  # m, north and east of the scenario's initial positions
# the metrics' `converged` threshold: ~1e-6 after 8 s on a quiet machine (positions from
# LOCAL_POSITION_NED), but the loop delay under load slows convergence (a fresh-clone CI run
# through MAVProxy ended at 4.9e-4, converged, against the former 1e-4)
SHAPE_TOL = 1e-3
#: Measured ~7 % on a quiet machine, 17.6 % at load average ~25: the loop delay (20 Hz
#: telemetry and setpoints, ~60 ms, more when the processes wait for a core) against the
#: fastest mode of E1 (~0.15 s) changes the path, and the final scale depends on the path.
SCALE_TOL = 0.30
MAVPROXY = os.environ.get("SHAPEFORM_MAVPROXY", "")


def _homes(scenario: Scenario) -> list[str]:
    origin = GeoPoint(*scenario.mavlink.origin)
    args = []
    for i, (x, y) in enumerate(scenario.initial + OFFSET, start=1):
        p = ned_to_geodetic(float(x), float(y), 0.0, origin=origin)
        args += ["--home", f"{i}={p.lat_deg!r},{p.lon_deg!r},{p.alt_m!r}"]
    return args


def _start_fake_autopilot(spawn: Callable[..., Child], scenario: Scenario) -> str:
    """The FAKE autopilot as a script; returns the --mavlink URL it printed."""
    sysids = ",".join(str(i) for i in range(1, scenario.n + 1))
    fake = spawn(
        [
            PYTHON,
            "-m",
            "shapeform.testing.fake_autopilot",
            "--listen",
            "udp:127.0.0.1:0",
            "--sysids",
            sysids,
            *_homes(scenario),
            "--lifetime",
            "120",
        ],
        timeout=130,
    )
    return fake.wait_for_line(r"--mavlink (udpout:127\.0\.0\.1:\d+)", timeout=30).group(1)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _closed_loop(spawn: Callable[..., Child], tmp_path: Path, url: str) -> None:
    """``up`` of the mavlink copy of E1 over ``url``: converged, where the autopilots are."""
    path = tmp_path / "e1-mavlink.toml"
    path.write_text(
        E1.read_text() + f'\n[vehicle]\nmodel = "mavlink"\n\n[mavlink]\nurl = "{url}"\n'
    )
    run_dir = tmp_path / "run"
    up = spawn(
        shapeform_cmd(
            "up",
            str(path),
            "--mode",
            "realtime",
            "--duration",
            str(DURATION),
            "--json",
            "--run-dir",
            str(run_dir),
        ),
        timeout=150,
    )
    code = up.proc.wait(timeout=140)
    assert code == 0, "\n".join(up.stderr_lines[-40:])
    metrics: dict[str, Any] = json.loads(up.stdout_lines[-1])
    assert metrics["children"]["bridge"] == 0
    seen = {k: metrics.get(k) for k in ("shape_error", "converged", "observed", "vehicles")}
    assert metrics["shape_error"] < SHAPE_TOL and metrics["converged"] is True, seen

    scenario = load_scenario(path, overrides={"mode": "realtime", "duration": DURATION})
    _, _, reference = reference_run(scenario, integrator="ode")
    assert abs(metrics["final_scale"] / reference["final_scale"] - 1) < SCALE_TOL
    z = np.array(json.loads((run_dir / "trajectory.json").read_text())["z"])
    # where the autopilots are, not where a kinematic model would start: homes + offset
    # (also for an agent that went live after tick 0: formation.simulate.observed_samples)
    np.testing.assert_allclose(z[0], scenario.initial + OFFSET, atol=0.01)
    # the path depends on the loop delay (SCALE_TOL): 0.151 m was seen on a loaded machine
    np.testing.assert_allclose(z[-1], np.array(reference["final_positions"]) + OFFSET, atol=0.3)
    log = (run_dir / "logs" / "bridge.log").read_text()
    assert log.count("ekf-origin") == scenario.n, "positions from LOCAL_POSITION_NED"


@pytest.mark.slow
def test_mavlink_vehicles_converge_through_the_bridge_and_a_fake_autopilot(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    _closed_loop(spawn, tmp_path, _start_fake_autopilot(spawn, load_scenario(E1)))


@pytest.mark.slow
@pytest.mark.skipif(
    not (MAVPROXY and os.access(MAVPROXY, os.X_OK)),
    reason="needs SHAPEFORM_MAVPROXY=/path/to/mavproxy.py (MAVProxy as a router)",
)
def test_the_loop_also_closes_through_mavproxy(spawn: Callable[..., Child], tmp_path: Path) -> None:
    fake_url = _start_fake_autopilot(spawn, load_scenario(E1))
    port = _udp_port()
    mavproxy = spawn(
        [
            MAVPROXY,
            f"--master={fake_url}",
            f"--out=udpin:127.0.0.1:{port}",
            "--source-system=250",
            "--daemon",
            "--non-interactive",
            "--default-modules=",
            f"--state-basedir={tmp_path}",
        ],
        timeout=130,
        cwd=tmp_path,
    )
    mavproxy.wait_for_line(r"Detected vehicle 4:1", timeout=60)
    _closed_loop(spawn, tmp_path, f"udpout:127.0.0.1:{port}")
