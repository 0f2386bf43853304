"""Every child ``up`` starts accepts every scenario override ``up`` forwards to it
(found by the fault campaign: ``up --mode realtime`` on a scenario with a [target] failed,
the localizer refused ``--mode``)."""

from __future__ import annotations

import subprocess

import pytest
from shapeform.app.plan import OVERRIDE_FLAGS as _OVERRIDE_FLAGS

from tests.helpers import REPO, shapeform_cmd

E4 = REPO / "scenarios" / "paper-e4.toml"
VALUES = {
    "scale": "0.5",
    "normalize": "unit",
    "duration": "2",
    "rate_hz": "20",
    "gain": "1.0",
    "max_speed": "3.0",
    "mode": "realtime",
    "coordination": "coordinator",  # consensus: up starts no coordinator (tests/app)
}


@pytest.mark.parametrize(
    "child",
    [
        ("agent", "--id", "1"),
        ("coordinator",),
        ("localizer",),
        ("record", "--out", "never.mcap"),
        ("bridge", "--mavlink", "udpout:127.0.0.1:14550"),
    ],
)
def test_child_accepts_every_forwarded_override(child: tuple[str, ...]) -> None:
    overrides = [a for attr, flag in _OVERRIDE_FLAGS for a in (flag, VALUES[attr])]
    proc = subprocess.run(
        shapeform_cmd(child[0], str(E4), *child[1:], *overrides, "--check"),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
