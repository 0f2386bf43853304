"""``--secure`` under attack (issue "Security"): an authenticated agent forging another
agent's keys, the gains or the commands gets 0 of 1,000 puts delivered; the recorder user
cannot publish; passwords never appear in any log of the run directory, in up's own output
or in the MCAP file."""

from __future__ import annotations

import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.protocols.keys import cmd_key, gains_key, state_key
from shapeform.runtime.security import read_credentials

from tests.app.fleet import SCENARIOS
from tests.app.secure_bus import FLEET, puts_delivered
from tests.helpers import Child, shapeform_cmd

FORGERIES = 1000


def _forge(
    endpoint: str, secrets: Path, user: str, targets: dict[str, str], control: str
) -> dict[str, int]:
    """``user`` puts FORGERIES times on every target key and on ``control``, its own key."""
    return puts_delivered(
        endpoint, secrets, user, targets, control_user=user, control=control, puts=FORGERIES
    )


def test_an_agent_forging_others_keys_gains_and_commands_delivers_0_of_1000(
    secured: tuple[str, Path],
) -> None:
    endpoint, secrets = secured
    targets = {
        "agent-2 state": state_key(FLEET, 2),
        "gains": gains_key(FLEET),
        "agent-2 cmd": cmd_key(FLEET, 2),
    }
    received = _forge(endpoint, secrets, "agent-1", targets, control=state_key(FLEET, 1))
    assert received["control"] >= FORGERIES
    assert {name: received[name] for name in targets} == dict.fromkeys(targets, 0)


def _recorder_puts(endpoint: str, secrets: Path, targets: dict[str, str]) -> dict[str, int]:
    """The recorder user puts FORGERIES times on each target key; agent-2 puts on its own key
    (the control) in between."""
    return puts_delivered(
        endpoint,
        secrets,
        "recorder",
        targets,
        control_user="agent-2",
        control=state_key(FLEET, 2),
        puts=FORGERIES,
    )


def test_the_recorder_user_cannot_publish(secured: tuple[str, Path]) -> None:
    endpoint, secrets = secured
    targets = {
        "agent-1 state": state_key(FLEET, 1),
        "gains": gains_key(FLEET),
        "agent-1 cmd": cmd_key(FLEET, 1),
    }
    received = _recorder_puts(endpoint, secrets, targets)
    assert received["control"] >= FORGERIES
    assert {name: received[name] for name in targets} == dict.fromkeys(targets, 0)


@pytest.mark.slow
def test_passwords_never_in_logs_output_or_mcap(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    mcap = run_dir / "run.mcap"
    child = spawn(
        shapeform_cmd(
            "up",
            str(SCENARIOS / "paper-e4.toml"),
            "--duration",
            "2",
            "--secure",
            "--record",
            str(mcap),
            "--json",
            "--run-dir",
            str(run_dir),
        ),
        timeout=120,
    )
    code = child.proc.wait(timeout=120)
    child.close()
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    creds = read_credentials(run_dir / "credentials")
    assert len(creds) >= 7 and mcap.stat().st_size > 10_000
    private = {run_dir / "credentials", run_dir / "router.json5", *(run_dir / "secrets").iterdir()}
    for path in private:  # the only places a password may be: owner-only files
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    public = [p for p in run_dir.rglob("*") if p.is_file() and p not in private]
    assert mcap in public and any(p.suffix == ".log" for p in public)
    output = ("\n".join(child.stdout_lines + child.stderr_lines)).encode()
    for user, password in creds.items():
        needle = password.encode()
        assert needle not in output, user
        for path in public:
            assert needle not in path.read_bytes(), (user, path)
