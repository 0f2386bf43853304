"""``--secure``: user/password auth and the scenario's ACL at the router (DESIGN.md §2)."""

from __future__ import annotations

import json
import stat
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from protocols.bus import BusConfig, open_session
from protocols.errors import BusOpenError
from protocols.keys import gains_key, state_key
from protocols.security import read_credentials, read_password
from shapeform.secure import LAUNCHER_USER, prepare_secure
from tests.helpers import Child, shapeform_cmd, start_router, wait_until
from tests.runtime.fleet import SCENARIOS

FLEET = "paper-e1"


def _login(endpoint: str, secrets_dir: Path, user: str) -> BusConfig:
    password = read_password(secrets_dir / user, user=user)
    return BusConfig(mode="client", connect=(endpoint,), user=user, password=password)


@pytest.fixture
def secured(spawn: Callable[..., Child], tmp_path: Path) -> tuple[str, Path]:
    """A router with auth + the runtime ACL for paper-e1: (endpoint, secrets dir)."""
    sec = prepare_secure(tmp_path, fleet=FLEET, n_agents=4)
    _, endpoint = start_router(spawn, extra_args=sec.router_args())
    return endpoint, sec.secrets_dir


def test_no_or_wrong_credentials_cannot_connect(secured: tuple[str, Path]) -> None:
    endpoint, _ = secured
    with pytest.raises(BusOpenError), open_session(BusConfig(mode="client", connect=(endpoint,))):
        pass
    wrong = BusConfig(mode="client", connect=(endpoint,), user="agent-1", password="not-the-password")
    with pytest.raises(BusOpenError), open_session(wrong):
        pass


def test_agent_cannot_put_on_another_agent_or_the_gains(secured: tuple[str, Path]) -> None:
    endpoint, secrets = secured
    received: dict[str, int] = {"agent-2": 0, "gains": 0, "agent-1": 0}
    lock = threading.Lock()

    def counter(name: str) -> Callable[[zenoh.Sample], None]:
        def count(_sample: zenoh.Sample) -> None:
            with lock:
                received[name] += 1
        return count

    with open_session(_login(endpoint, secrets, LAUNCHER_USER)) as watcher, \
            open_session(_login(endpoint, secrets, "agent-1")) as agent1:
        subs = [watcher.declare_subscriber(state_key(FLEET, 2), counter("agent-2")),
                watcher.declare_subscriber(gains_key(FLEET), counter("gains")),
                watcher.declare_subscriber(state_key(FLEET, 1), counter("agent-1"))]

        def probe_round() -> bool:
            agent1.put(state_key(FLEET, 2), b'{"forged": true}')
            agent1.put(gains_key(FLEET), b'{"forged": true}')
            agent1.put(state_key(FLEET, 1), b'{"own": true}')
            with lock:
                return received["agent-1"] >= 3

        wait_until(probe_round, timeout=10, interval=0.05, what="agent-1's put on its own key (control)")
        for sub in subs:
            sub.undeclare()
    assert received["agent-2"] == 0
    assert received["gains"] == 0


@pytest.mark.slow
def test_up_secure_runs_and_keeps_secrets_private(spawn: Callable[..., Child], tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    child = spawn(shapeform_cmd("up", str(SCENARIOS / "paper-e1.toml"), "--duration", "2", "--secure", "--json",
                                "--run-dir", str(run_dir)), timeout=120)
    code = child.proc.wait(timeout=120)
    child.close()
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    metrics = json.loads(child.stdout_lines[-1])
    assert metrics["ticks"] == 100 and metrics["observed"]["carried_forward"] == 0
    creds = read_credentials(run_dir / "credentials")
    assert stat.S_IMODE((run_dir / "credentials").stat().st_mode) == 0o600
    for user in ("coordinator", "agent-1", "agent-4"):
        assert stat.S_IMODE((run_dir / "secrets" / user).stat().st_mode) == 0o600
    logs = "\n".join(p.read_text() for p in (run_dir / "logs").glob("*.log")) + "\n".join(child.stderr_lines)
    assert not any(password in logs for password in creds.values())
