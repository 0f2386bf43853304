"""``up --restart on-failure``: the launcher starts a SIGKILLed agent and localizer again;
the run finishes with exit code 0 and reports the restarts (issue "Fault injection")."""

from __future__ import annotations

import json
import os
import re
import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.app.fleet import SCENARIOS
from tests.helpers import Child, shapeform_cmd, wait_until


def _log(run_dir: Path) -> str:
    path = run_dir / "up.log"
    return path.read_text(encoding="utf-8") if path.exists() else ""


def _pid(log: str, name: str) -> int:
    return int(re.findall(rf"started {name} \(pid (\d+)\)", log)[-1])


@pytest.mark.slow
def test_up_restarts_killed_children(spawn: Callable[..., Child], tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    child = spawn(
        shapeform_cmd(
            "up",
            str(SCENARIOS / "paper-e4.toml"),
            "--mode",
            "realtime",
            "--duration",
            "10",
            "--restart",
            "on-failure",
            "--json",
            "--run-dir",
            str(run_dir),
        ),
        timeout=150,
    )
    wait_until(
        lambda: _log(run_dir).count("starting at tick") >= 3,
        timeout=60,
        interval=0.05,
        what="the agents to start ticking",
    )
    log = _log(run_dir)
    for name in ("agent-2", "localizer"):
        os.kill(_pid(log, name), signal.SIGKILL)
    wait_until(
        lambda: all(
            f"{n} (pid" in _log(run_dir) and "restarting it" in _log(run_dir)
            for n in ("agent-2", "localizer")
        ),
        timeout=20,
        interval=0.05,
        what="both restarts",
    )
    code = child.proc.wait(timeout=120)
    child.close()
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    metrics = json.loads(child.stdout_lines[-1])
    assert metrics["child_restarts"] == {"agent-2": 1, "localizer": 1}
    assert all(c == 0 for c in metrics["children"].values()), metrics["children"]
    assert metrics["ticks"] == 500 and metrics["target_estimate"] is not None
