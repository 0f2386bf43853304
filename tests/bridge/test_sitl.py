"""A REAL autopilot: ArduCopter SITL armed, flown and moved through the bridge.

Runs only when ``SHAPEFORM_SITL`` names an ``arducopter`` SITL binary (ArduPilot's
``build/sitl/bin/arducopter``); ``SHAPEFORM_SITL_DEFAULTS`` may name its ``copter.parm``.
SITL and the bridge run in a private network namespace (``unshare -r -n``, loopback up)
when the kernel allows it, so that port 5760 cannot clash; otherwise on the host loopback.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.helpers import PYTHON, Child

SITL = os.environ.get("SHAPEFORM_SITL", "")
DEFAULTS = os.environ.get("SHAPEFORM_SITL_DEFAULTS", "")
FLIGHT = Path(__file__).with_name("sitl_flight.py")
VX, VY, FLY_S = 1.0, 0.5, 8.0

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (SITL and os.access(SITL, os.X_OK)),
                       reason="needs SHAPEFORM_SITL=/path/to/arducopter (an ArduCopter SITL binary)"),
]


def _private_netns() -> list[str]:
    """``unshare`` prefix that gives the flight its own loopback, or [] if not allowed."""
    probe = ["unshare", "-r", "-n", "sh", "-c", "ip link set lo up"]
    try:
        ok = subprocess.run(probe, capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    return ["unshare", "-r", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"] if ok else []


def test_sitl_arms_takes_off_and_flies_the_commanded_velocity(spawn: Callable[..., Child],
                                                              tmp_path: Path) -> None:
    cmd = [*_private_netns(), PYTHON, str(FLIGHT), "--sitl", SITL, "--workdir", str(tmp_path),
           "--vx", str(VX), "--vy", str(VY), "--fly", str(FLY_S)]
    cmd += ["--defaults", DEFAULTS] if DEFAULTS else []
    child = spawn(cmd, timeout=320)
    line = child.wait_for_line(r"^RESULT ", timeout=300).string
    result = json.loads(line.removeprefix("RESULT "))
    assert result["flying"], result
    heading = math.degrees(math.atan2(result["dy"], result["dx"]) - math.atan2(VY, VX))
    distance = math.hypot(result["dx"], result["dy"])
    assert abs(heading) < 15.0, result  # moves the commanded way (x north, y east)
    assert 0.6 * math.hypot(VX, VY) * FLY_S < distance < 1.2 * math.hypot(VX, VY) * FLY_S, result
    assert result["speed_flying"] == pytest.approx(math.hypot(VX, VY), rel=0.25)
    assert result["speed_after_zero"] < 0.3 and result["altitude"] > 5.0, result
