"""``up --tls``: certificates made at test time (shapeform.app.tls, the openssl tool); a client
without the run's CA, or with another CA, cannot connect; the run itself works over TLS,
and the private key appears in no log, no output and not in the MCAP."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.app.tls import prepare_tls
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.errors import BusOpenError

from tests.app.fleet import SCENARIOS
from tests.helpers import Child, free_port, shapeform_cmd

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


def test_client_without_the_ca_cannot_connect(spawn: Callable[..., Child], tmp_path: Path) -> None:
    tls = prepare_tls(tmp_path / "run")
    other = prepare_tls(tmp_path / "other")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = spawn(
        shapeform_cmd("router", "--listen", endpoint, "--config", str(tls.router_config)),
        timeout=60,
    )
    router.wait_for_line(r"^router listening on tls/", timeout=30)
    with open_session(
        BusConfig(mode="client", connect=(endpoint,), tls_root_ca=str(tls.ca)), retry_s=5.0
    ):
        pass  # the run's CA: connected
    for ca in (None, str(other.ca)):
        with (
            pytest.raises(BusOpenError),
            open_session(BusConfig(mode="client", connect=(endpoint,), tls_root_ca=ca)),
        ):
            pass
    with (
        pytest.raises(BusOpenError),
        open_session(BusConfig(mode="client", connect=(endpoint.replace("tls/", "tcp/"),))),
    ):
        pass  # plain TCP on the TLS port
    assert (tls.private_key.stat().st_mode & 0o077) == 0


@pytest.mark.slow
def test_up_tls_secure_record_runs_over_tls(spawn: Callable[..., Child], tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    child = spawn(
        shapeform_cmd(
            "up",
            str(SCENARIOS / "paper-e1.toml"),
            "--duration",
            "2",
            "--tls",
            "--secure",
            "--record",
            str(run_dir / "run.mcap"),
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
    assert "router listening on tls/127.0.0.1:" in (run_dir / "logs" / "router.log").read_text()
    assert not (run_dir / "tls" / "ca.key").exists()  # the CA signs once, then its key is gone
    key = run_dir / "tls" / "router.key"
    body = b"".join(
        line for line in key.read_bytes().splitlines() if line and not line.startswith(b"-----")
    )
    assert len(body) > 1000 and (key.stat().st_mode & 0o077) == 0
    output = b"".join(line.encode() for line in child.stdout_lines + child.stderr_lines)
    public = [p for p in run_dir.rglob("*") if p.is_file() and p != key]
    assert run_dir / "run.mcap" in public
    for where, data in [("up output", output)] + [(str(p), p.read_bytes()) for p in public]:
        flat = b"".join(data.split())  # a key split over lines or JSON-escaped still shows
        assert body[:64] not in flat and body[-64:] not in flat, (
            f"the router's private key is in {where}"
        )
