"""``shapeform ping`` (the Python services' healthcheck) against a real router, open and secured."""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from shapeform.app.compose import write_secrets
from shapeform.runtime.bus import declare_liveliness, open_session
from shapeform.runtime.config import BusConfig

from shapeform.cli import main as cli_main
from tests.helpers import REPO, Child, free_port, shapeform_cmd, start_router

pytestmark = pytest.mark.slow
FLEET = "paper-e1"


@pytest.fixture
def alive_coordinator(zenoh_router: tuple[Child, str]) -> Iterator[str]:
    """A router and a session holding the token alive/coordinator; yields the endpoint."""
    _, endpoint = zenoh_router
    with open_session(BusConfig(connect=[endpoint])) as session:
        token = declare_liveliness(session, FLEET, "coordinator")
        yield endpoint
        token.undeclare()


def test_reachable_and_alive(alive_coordinator: str, capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = alive_coordinator
    assert cli_main(["ping", "--connect", endpoint]) == 0
    assert "router reachable" in capsys.readouterr().out
    assert (
        cli_main(["ping", "--connect", endpoint, "--fleet", FLEET, "--alive", "coordinator"]) == 0
    )
    assert capsys.readouterr().out.strip() == "alive: coordinator"


def test_missing_sender_is_named(
    alive_coordinator: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["ping", "--connect", alive_coordinator, "--fleet", FLEET]
    assert cli_main([*argv, "--alive", "coordinator", "--alive", "agent-2", "--timeout", "1"]) == 1
    assert "not alive in fleet 'paper-e1': agent-2" in capsys.readouterr().err
    assert (
        cli_main(
            ["ping", "--connect", alive_coordinator, "--fleet", "other", "--alive", "coordinator"]
        )
        == 1
    )


def test_unreachable_router_exits_1_as_a_process() -> None:
    result = subprocess.run(
        shapeform_cmd("ping", "--connect", f"tcp/127.0.0.1:{free_port()}"),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert result.returncode == 1
    assert "cannot open a session" in result.stderr


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--alive", "coordinator"], "--alive needs --fleet"),
        (["--fleet", FLEET, "--alive", "pilot"], "sender 'pilot'"),
        (["--timeout", "0"], "--timeout must be > 0"),
        (["--connect", "bogus"], "connect endpoint 'bogus'"),
        (["--fleet", "a/b"], "fleet name 'a/b'"),
    ],
)
def test_bad_arguments(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["ping", *argv]) == 2
    assert match in capsys.readouterr().err


def test_check_does_not_connect(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "ping",
        "--connect",
        f"tcp/127.0.0.1:{free_port()}",
        "--fleet",
        FLEET,
        "--alive",
        "bridge",
    ]
    assert cli_main([*argv, "--check"]) == 0
    assert capsys.readouterr().out.strip() == "ok: ping paper-e1"


def test_secured_router_with_acl(
    spawn: Callable[..., Child],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Logged in as agent-1 (as in the secure compose file), ping sees the coordinator's token."""
    secrets = tmp_path / "secrets"
    write_secrets(secrets, 4)
    _, endpoint = start_router(
        spawn,
        extra_args=[
            "--config",
            str(REPO / "deploy/zenoh/paper-e1.secure.json5"),
            "--credentials",
            str(secrets / "zenoh-users"),
        ],
    )
    coordinator = BusConfig.from_env(
        {}, connect=endpoint, user="coordinator", password_file=str(secrets / "coordinator")
    )
    with open_session(coordinator) as session:
        token = declare_liveliness(session, FLEET, "coordinator")
        monkeypatch.setenv("SHAPEFORM_ZENOH_USER", "agent-1")
        monkeypatch.setenv("SHAPEFORM_ZENOH_PASSWORD_FILE", str(secrets / "agent-1"))
        argv = ["ping", "--connect", endpoint, "--fleet", FLEET, "--alive", "coordinator"]
        assert cli_main(argv) == 0, capsys.readouterr().err
        monkeypatch.setenv("SHAPEFORM_ZENOH_PASSWORD_FILE", str(secrets / "agent-2"))
        assert cli_main(argv) == 1  # agent-2's password is not agent-1's
        assert "cannot open a session" in capsys.readouterr().err
        monkeypatch.delenv("SHAPEFORM_ZENOH_USER")
        monkeypatch.delenv("SHAPEFORM_ZENOH_PASSWORD_FILE")
        assert cli_main(argv) == 1  # no credentials at all
        token.undeclare()
