"""Compose equivalence: docker-compose.yml's services, run here exactly as written, converge.

Every service of ``docker-compose up`` (no profile) runs as a local process: its
``command`` as written (``router`` -> 127.0.0.1 on a free port, container paths -> the
host paths of its volumes and secrets, its ``environment``), in ``depends_on`` order with
the ``service_healthy`` conditions decided by the services' own healthcheck commands.
The router service is replaced by ``shapeform router`` on the same JSON5 file. The
agents and the coordinator end by themselves; the others get SIGTERM, as from
``docker-compose stop``. Then: the formation converged (seen by an observer on the bus)
and equals the in-process Euler run, the bridge sent MAVLink to the configured endpoint,
and the recorder's MCAP is complete. A service whose subcommand does not exist fails the
test, naming it (a compose file that runs a vanished subcommand is broken).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shapeform.app.compose import write_secrets
from shapeform.app.observer import Observer
from shapeform.app.reference import reference_run
from shapeform.protocols import keys
from shapeform.recording.reader import read_run
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario, load_scenario
from shapeform.scenario.law import law_for

from tests.deploy.compose_env import (
    LocalStack,
    generated_json,
    interpolate,
    merge,
    require_subcommands,
)
from tests.helpers import REPO, Child, free_port

pytestmark = pytest.mark.slow
E1 = "scenarios/paper-e1.toml"
RUN_TIMEOUT_S = 90.0
FINISHERS = ("agent", "coordinator")  # end by themselves after the last tick


@pytest.fixture
def mavlink_sink() -> Iterator[socket.socket]:
    """A UDP socket on 127.0.0.1 standing in for a ground station / SITL endpoint."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    try:
        yield sock
    finally:
        sock.close()


def _document(variant: str, env: dict[str, str]) -> dict[str, Any]:
    if variant == "consensus":  # issue 17: no coordinator service
        return interpolate(generated_json(E1, "--coordination", "consensus"), env)
    doc = interpolate(generated_json(E1), env)
    if variant == "secure":
        doc = merge(doc, interpolate(generated_json(E1, "--secure"), env))
    return doc


def _observer_bus(stack: LocalStack, variant: str) -> BusConfig:
    if variant != "secure":
        return BusConfig(connect=[stack.endpoint])
    password = stack.to_host("recorder", "/run/secrets/recorder")  # the read-only user
    return BusConfig.from_env({}, connect=stack.endpoint, user="recorder", password_file=password)


def _finish(stack: LocalStack, names: list[str]) -> None:
    deadline = time.monotonic() + RUN_TIMEOUT_S
    for name in names:
        if stack.services[name]["command"][0] not in FINISHERS:
            continue
        child = stack.children[name]
        try:
            code = child.proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except Exception as exc:
            every = "\n".join(stack.logs(n) for n in names)
            raise AssertionError(f"{name} did not finish in {RUN_TIMEOUT_S} s:\n{every}") from exc
        assert code == 0, f"{name} exited {code}: {stack.logs(name)}"
    for name in reversed(names):  # docker-compose stop: dependents first, the router last
        child = stack.children[name]
        if child.proc.poll() is None:
            grace = float(stack.services[name].get("stop_grace_period", "10s").rstrip("s"))
            assert child.terminate(timeout=grace) == 0, f"{name} on SIGTERM: {stack.logs(name)}"
        assert child.proc.returncode == 0, (
            f"{name} exited {child.proc.returncode}: {stack.logs(name)}"
        )


def _check_converged(observer: Observer, scenario: Scenario) -> None:
    metrics = observer.metrics(law_for(scenario), integrator="distributed-lockstep")
    assert metrics["converged"], metrics
    assert metrics["shape_error"] < 1e-3
    assert metrics["observed"]["carried_forward"] == 0, "ticks without every agent's State"
    _, _, reference = reference_run(scenario, integrator="euler")
    np.testing.assert_allclose(metrics["final_positions"], reference["final_positions"], atol=1e-6)


def _check_mcap(path: Path, scenario: Scenario) -> None:
    run = read_run(path)
    assert run.cut_notice() is None, run.cut_notice()
    info = run.scenario
    assert info is not None and info.attachment_intact and info.hash == scenario.hash
    assert info.toml_text == scenario.text
    fleet = scenario.name
    state_topics = [keys.state_key(fleet, i) for i in range(1, scenario.n + 1)]
    consensus = scenario.control.coordination == "consensus"
    topics = [
        *state_topics,
        *(keys.cmd_key(fleet, i) for i in range(1, scenario.n + 1)),
        *(
            [keys.consensus_key(fleet, i) for i in range(1, scenario.n + 1)]
            if consensus
            else [keys.gains_key(fleet)]
        ),
    ]
    for topic in topics:
        assert run.channel(topic) is not None, f"no channel {topic} in {path}"
    ticks: dict[str, set[int]] = {t: set() for t in topics}
    for msg in run.iter_messages(topics=topics):
        ticks[msg.topic].add(int(msg.decoded["tick"]))
    for topic in state_topics:
        assert ticks[topic] == set(range(scenario.ticks + 1)), f"{topic}: ticks missing"
    if consensus:
        assert ticks[keys.consensus_key(fleet, 1)] >= set(range(scenario.ticks)), "rounds missing"
    else:
        assert ticks[keys.gains_key(fleet)] >= set(range(scenario.ticks)), "gains ticks missing"


def _check_mavlink(sock: socket.socket) -> None:
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        if data[:1] in (b"\xfd", b"\xfe"):
            return
    raise AssertionError("the bridge sent no MAVLink frame to SHAPEFORM_MAVLINK_URL")


@pytest.mark.parametrize("variant", ["base", "secure", "consensus"])
def test_compose_services_run_as_written(
    variant: str, spawn: Callable[..., Child], tmp_path: Path, mavlink_sink: socket.socket
) -> None:
    env = {
        "SHAPEFORM_MAVLINK_URL": f"udpout:127.0.0.1:{mavlink_sink.getsockname()[1]}",
        "SHAPEFORM_SECRETS": str(tmp_path / "secrets"),
    }
    doc = _document(variant, env)
    if variant == "secure":
        write_secrets(tmp_path / "secrets", 4)
    running = [n for n, svc in doc["services"].items() if "profiles" not in svc]
    require_subcommands([doc["services"][n]["command"][0] for n in running if n != "router"])
    runs = tmp_path / "runs"
    runs.mkdir()
    stack = LocalStack(
        doc,
        spawner=spawn,
        volumes={"runs": runs},
        port=free_port(),
        child_timeout=RUN_TIMEOUT_S + 60,
    )
    overrides = {"coordination": "consensus"} if variant == "consensus" else {}
    scenario = load_scenario(REPO / E1, overrides=overrides)
    assert ("coordinator" in doc["services"]) == (variant != "consensus")
    stack.start(["router"])
    stack.wait_healthy("router", timeout=30)
    with (
        open_session(_observer_bus(stack, variant), retry_s=10) as session,
        Observer(session, scenario, fleet=scenario.name) as observer,
    ):
        stack.start(running)
        _finish(stack, running)
        _check_converged(observer, scenario)
    _check_mavlink(mavlink_sink)
    _check_mcap(runs / "run.mcap", scenario)
