"""Flying a bundled SITL scenario with ``shapeform up --arm-and-fly`` inside a fleet's
namespace, and reading back what the run did (shared by the ArduPilot and PX4 tests)."""

from __future__ import annotations

import json
import math
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from shapeform.bridge.geodetic import GeoPoint, geodetic_to_ned
from shapeform.formation.metrics import shape_error_series
from shapeform.formation.shapes import fit_similar, realize_shape
from shapeform.scenario import Scenario, load_scenario

from tests.helpers import REPO, Child, shapeform_cmd, start_router
from tests.sitl.fleet import Fleet
from tests.sitl.netns import port_bound

__all__ = [
    "ARDUPILOT_SCENARIO",
    "PX4_SCENARIO",
    "MISSION_SCENARIO",
    "CONVERGED",
    "Flight",
    "start_up",
    "finish_up",
    "check_fleet",
    "check_isolated",
    "homes_of",
]

ARDUPILOT_SCENARIO = REPO / "scenarios" / "sitl-ardupilot.toml"
PX4_SCENARIO = REPO / "scenarios" / "sitl-px4.toml"
MISSION_SCENARIO = REPO / "scenarios" / "sitl-mission.toml"
CONVERGED = 1e-3  # shape error |r - s Sbar| / |r|, as `converged` in the metrics


@dataclass
class Flight:
    """One finished ``up`` run: its exit code, metrics JSON and shape error per tick."""

    code: int
    metrics: dict[str, Any]
    run_dir: Path
    t: np.ndarray  # s, tick times
    error: np.ndarray  # shape error per tick
    stderr: list[str]
    deviation_m: np.ndarray  # m per tick: the farthest agent from the nearest similar copy

    def deviation_in_last(self, seconds: float) -> tuple[float, float]:
        """(median, max) over the last ``seconds`` of the largest distance of any agent from
        the best-fitting similar copy of the desired shape (``formation.shapes.fit_similar``),
        in metres: a tolerance that means the same on any formation's size."""
        tail = self.deviation_m[self.t >= self.t[-1] - seconds]
        return float(np.median(tail)), float(tail.max())

    def error_in_last(self, seconds: float) -> float:
        """The largest shape error over the last ``seconds`` of the run."""
        return float(self.error[self.t >= self.t[-1] - seconds].max())

    def median_in_last(self, seconds: float) -> float:
        """The median shape error over the last ``seconds`` of the run."""
        return float(np.median(self.error[self.t >= self.t[-1] - seconds]))

    def floor_after_convergence(self) -> tuple[float, float]:
        """(median, max) shape error from ``time_to_converge`` to the end."""
        tail = self.error[self.t >= self.metrics["time_to_converge"]]
        return float(np.median(tail)), float(tail.max())


def homes_of(scenario_path: Path) -> list[tuple[float, float]]:
    """The scenario's ``initial`` positions (m north, east of its origin): the fleet's homes."""
    return [(float(x), float(y)) for x, y in load_scenario(scenario_path).initial]


def check_fleet(fleet: Fleet, scenario: Scenario, autopilot: int) -> None:
    """The fleet fixture is what the bundled scenario flies: its links and sysids, every
    vehicle alive, of the autopilot type, ready, where ``initial`` puts it (2 m)."""
    assert list(scenario.mavlink.endpoints) == fleet.endpoints
    assert list(scenario.mavlink.sysids) == fleet.sysids == [1, 2, 3] and all(fleet.alive())
    assert scenario.mavlink.origin == (
        fleet.origin.lat_deg,
        fleet.origin.lon_deg,
        fleet.origin.alt_m,
    )
    for (north, east), result in zip(scenario.initial, fleet.probes, strict=True):
        assert result["ok"] and result["autopilot"] == autopilot, result
        point = GeoPoint(float(result["lat_deg"]), float(result["lon_deg"]), float(result["alt_m"]))
        x, y, _ = geodetic_to_ned(point, origin=fleet.origin)
        assert math.hypot(x - north, y - east) < 2.0, (north, east, result)


def check_isolated(fleet: Fleet, spawn: Callable[..., Child], scenario_path: Path) -> None:
    """A router inside the fleet's namespace cannot be reached from outside it, and
    ``shapeform bridge --check`` accepts the scenario there."""
    router, endpoint = start_router(spawn)
    port = int(endpoint.rsplit(":", 1)[1])
    assert port_bound(router.pid, port)
    with socket.socket() as outside:  # the test process is outside the namespace
        outside.settimeout(2)
        assert outside.connect_ex(("127.0.0.1", port)) != 0
    check = spawn(
        shapeform_cmd("bridge", str(scenario_path), "--connect", endpoint, "--check"), timeout=60
    )
    assert check.proc.wait(timeout=50) == 0, (check.stdout_lines, check.stderr_lines)
    assert any(line.startswith("ok: bridge") for line in check.stdout_lines)


def start_up(
    spawn: Callable[..., Child], scenario_path: Path, tmp_path: Path, *args: str, name: str = "run"
) -> tuple[Child, Path]:
    """``shapeform up SCENARIO --mode realtime --arm-and-fly --json --record`` in the
    namespace ``spawn`` runs its children in; returns the child and its run directory."""
    run_dir = tmp_path / name
    scenario = load_scenario(scenario_path)
    limit = 60.0 + 5.0 * scenario.control.duration + scenario.mavlink.ready_timeout
    child = spawn(
        shapeform_cmd(
            "up",
            str(scenario_path),
            "--mode",
            "realtime",
            "--arm-and-fly",
            "--json",
            "--run-dir",
            str(run_dir),
            "--record",
            str(run_dir / "run.mcap"),
            *args,
        ),
        timeout=limit + 30.0,
    )
    return child, run_dir


def finish_up(child: Child, run_dir: Path, scenario_path: Path, *overrides: str) -> Flight:
    """Wait for ``up`` to end; its metrics and the shape error of every observed tick."""
    code = child.proc.wait(timeout=900)
    assert child.stdout_lines, "\n".join(child.stderr_lines[-60:])
    metrics = json.loads(child.stdout_lines[-1])
    scenario = load_scenario(scenario_path, overrides=_overrides(overrides))
    trajectory = json.loads((run_dir / "trajectory.json").read_text())
    z = np.array(trajectory["z"])
    err = shape_error_series(z, scenario.graph.edges, scenario.shape_sq)
    points = (  # a triangle's realisation is its shape up to a mirror, which the fit allows
        realize_shape(scenario.shape_sq, scenario.graph.edges, n=scenario.n)
        if scenario.shape_points is None
        else np.asarray(scenario.shape_points, dtype=float)
    )
    deviation = np.array([fit_similar(zk, points).max_deviation for zk in z])
    t = np.array(trajectory["t"])
    return Flight(code, metrics, run_dir, t, err, child.stderr_lines, deviation)


def _overrides(args: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {"mode": "realtime"}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        key = flag.removeprefix("--").replace("-", "_")
        out[key] = float(value) if key in ("duration", "gain", "max_speed", "rate_hz") else value
    return out
