"""``--secure``: user/password auth and the scenario's ACL at the router (DESIGN.md §2)."""

from __future__ import annotations

import json
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.protocols.keys import gains_key, state_key
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.errors import BusOpenError
from shapeform.runtime.security import read_credentials

from tests.app.fleet import SCENARIOS
from tests.app.secure_bus import FLEET, puts_delivered
from tests.helpers import Child, shapeform_cmd


def test_no_or_wrong_credentials_cannot_connect(secured: tuple[str, Path]) -> None:
    endpoint, _ = secured
    with pytest.raises(BusOpenError), open_session(BusConfig(mode="client", connect=(endpoint,))):
        pass
    wrong = BusConfig(
        mode="client", connect=(endpoint,), user="agent-1", password="not-the-password"
    )
    with pytest.raises(BusOpenError), open_session(wrong):
        pass


def test_agent_cannot_put_on_another_agent_or_the_gains(secured: tuple[str, Path]) -> None:
    """The quick version of tests/reliability/test_security.py (20 puts each)."""
    endpoint, secrets = secured
    targets = {"agent-2": state_key(FLEET, 2), "gains": gains_key(FLEET)}
    received = puts_delivered(
        endpoint,
        secrets,
        "agent-1",
        targets,
        control_user="agent-1",
        control=state_key(FLEET, 1),
        puts=20,
    )
    assert received["control"] >= 20 and (received["agent-2"], received["gains"]) == (0, 0)


@pytest.mark.slow
def test_up_secure_runs_and_keeps_secrets_private(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    child = spawn(
        shapeform_cmd(
            "up",
            str(SCENARIOS / "paper-e1.toml"),
            "--duration",
            "2",
            "--secure",
            "--json",
            "--run-dir",
            str(run_dir),
        ),
        timeout=120,
    )
    code = child.proc.wait(timeout=120)
    child.close()
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    metrics = json.loads(child.stdout_lines[-1])
    assert metrics["ticks"] == 100 and metrics["observed"]["carried_forward"] == 0
    creds = read_credentials(run_dir / "credentials")
    assert stat.S_IMODE((run_dir / "credentials").stat().st_mode) == 0o600
    for user in ("coordinator", "agent-1", "agent-4"):
        assert stat.S_IMODE((run_dir / "secrets" / user).stat().st_mode) == 0o600
    logs = "\n".join(p.read_text() for p in (run_dir / "logs").glob("*.log")) + "\n".join(
        child.stderr_lines
    )
    assert not any(password in logs for password in creds.values())
