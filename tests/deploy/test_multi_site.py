"""Two sites, a router each: site B's router config (``--router-config --router-connect``)
joins site A's router, and presence and data cross between the sites."""

from __future__ import annotations

import queue
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.runtime.bus import declare_liveliness, open_session
from shapeform.runtime.config import BusConfig

from shapeform.cli import main as cli_main
from tests.deploy.compose_env import generated_text
from tests.helpers import REPO, Child, free_port, shapeform_cmd, wait_until

pytestmark = pytest.mark.slow


def _router(spawn: Callable[..., Child], config: Path, endpoint: str) -> Child:
    return spawn(shapeform_cmd("router", "--config", str(config), "--listen", endpoint), timeout=60)


def test_site_routers_bridge_presence_and_data(
    spawn: Callable[..., Child], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site_a, site_b = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    site_b_config = tmp_path / "site-b.json5"
    site_b_config.write_text(
        generated_text(
            str(REPO / "scenarios/paper-e1.toml"), "--router-config", "--router-connect", site_a
        )
    )
    routers = [
        _router(spawn, REPO / "deploy/zenoh/router.json5", site_a),
        _router(spawn, site_b_config, site_b),
    ]
    for router in routers:  # B starts while A may not listen yet: it keeps retrying
        router.wait_for_line("^router listening on ", timeout=30)
    got: queue.Queue[bytes] = queue.Queue()
    with (
        open_session(BusConfig(connect=[site_a])) as at_a,
        open_session(BusConfig(connect=[site_b])) as at_b,
    ):
        token = declare_liveliness(at_b, "paper-e1", "agent-3")
        argv = [
            "ping",
            "--connect",
            site_a,
            "--fleet",
            "paper-e1",
            "--alive",
            "agent-3",
            "--timeout",
            "2",
        ]
        try:  # B retries its connection to A with a backoff (zenoh's connect/retry)
            wait_until(
                lambda: cli_main(argv) == 0, timeout=30, interval=0.2, what="agent-3 from site A"
            )
        except TimeoutError:
            pytest.fail(
                f"agent-3 at site B never seen from site A: {capsys.readouterr().err[-500:]}"
            )
        sub = at_a.declare_subscriber(
            "shapeform/paper-e1/agent/3/state", lambda s: got.put(s.payload.to_bytes())
        )
        for i in range(200):
            at_b.put("shapeform/paper-e1/agent/3/state", f"{i}".encode())
            try:
                got.get(timeout=0.05)
                break
            except queue.Empty:
                continue
        else:
            pytest.fail("no sample crossed from site B to site A")
        sub.undeclare()
        token.undeclare()
