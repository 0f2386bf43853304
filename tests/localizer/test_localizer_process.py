"""`shapeform localizer` as a real process behind a real Python Zenoh router (loopback).

A test client publishes Bearings of three agents for a known target (seeded noise from
formation.sensing) and subscribes to the Estimates and Statuses. Checked: estimates
per tick in order, instantaneous and fused errors consistent with the reported
covariances, unobservable geometry flagged with a reason and null numbers, the grace
rule, garbage / NaN / forged / foreign bearings dropped and counted without a crash,
SIGTERM ending the process cleanly (exit 0, liveliness token gone).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from contextlib import ExitStack

import numpy as np
import pytest
from scipy.stats import chi2
from shapeform.formation.sensing import BearingSensor
from shapeform.protocols.codec import Inbox, Stamper, encode
from shapeform.protocols.keys import bearing_key, estimate_key, localizer_status_key
from shapeform.protocols.messages import Bearing, Estimate, Status
from shapeform.runtime.bus import Publisher, Receiver, alive_senders, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario

from tests.helpers import REPO, Child, shapeform_cmd, wait_until

SCENARIO = REPO / "scenarios" / "paper-e4.toml"
TARGET = (2.3, 0.5)
SIGMA = math.radians(1.0)
START = np.array([[0.0, 0.0], [3.0, 1.5], [4.0, 0.0]])  # the E4 initial triangle
CONVERGE_TICKS = 150
CHI2_999 = float(chi2.ppf(0.999, 2))  # 13.8
GRACE_S = 0.3


class Client:
    """Publishes bearings as agent-1..3 and collects Estimates and Statuses."""

    def __init__(self, stack: ExitStack, endpoint: str, fleet: str) -> None:
        self.scenario = load_scenario(SCENARIO)
        self.fleet = fleet
        self.session = stack.enter_context(
            open_session(BusConfig(mode="client", connect=[endpoint]), retry_s=10)
        )
        self.pub = stack.enter_context(Publisher(self.session))
        self.estimates: list[Estimate] = []
        self.statuses: list[Status] = []
        inbox = Inbox(fleet, self.scenario.hash, n_agents=3)
        for key, sink in (
            (estimate_key(fleet), self.estimates),
            (localizer_status_key(fleet), self.statuses),
        ):
            stack.enter_context(
                self.session.declare_subscriber(
                    key, Receiver(inbox, lambda r, s=sink: s.append(r.msg))
                )
            )
        self.stampers = {i: Stamper(f"agent-{i}", self.scenario.hash) for i in (1, 2, 3)}
        self.sensors = {i: BearingSensor(TARGET, SIGMA, seed=7, agent_id=i) for i in (1, 2, 3)}

    def bearing(self, agent: int, tick: int, pos: np.ndarray, theta: float) -> Bearing:
        key = bearing_key(self.fleet, agent)
        return self.stampers[agent].make(
            Bearing,
            key=key,
            tick=tick,
            agent=agent,
            x=float(pos[0]),
            y=float(pos[1]),
            bearing_rad=theta,
            sigma_rad=SIGMA,
        )

    def send(self, agent: int, tick: int, pos: np.ndarray, theta: float | None = None) -> None:
        value = self.sensors[agent].measure(pos) if theta is None else theta
        self.pub.put(bearing_key(self.fleet, agent), self.bearing(agent, tick, pos, value))

    def estimate(self, tick: int, *, timeout: float = 20.0) -> Estimate:
        found = wait_until(
            lambda: next((e for e in self.estimates if e.tick == tick), None),
            timeout=timeout,
            what=f"the estimate of tick {tick}",
        )
        return found  # type: ignore[return-value]


@pytest.fixture
def localizer(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> Iterator[tuple[Child, Client]]:
    fleet = f"loc{os.getpid()}"
    child = spawn(
        shapeform_cmd(
            "localizer",
            str(SCENARIO),
            "--connect",
            zenoh_router[1],
            "--fleet",
            fleet,
            "--grace",
            str(GRACE_S),
            "--status-period",
            "0.2",
        ),
        timeout=90,
    )
    child.wait_for_line(r"^localizer ready", timeout=30)
    with ExitStack() as stack:
        client = Client(stack, zenoh_router[1], fleet)
        wait_until(
            lambda: "localizer" in alive_senders(client.session, fleet, timeout=1.0),
            timeout=15,
            what="the localizer's liveliness token",
        )
        yield child, client


def _mahalanobis2(x: float, y: float, cov: list[float]) -> float:
    e = np.array([x - TARGET[0], y - TARGET[1]])
    return float(e @ np.linalg.solve(np.array(cov).reshape(2, 2), e))


def _converge(client: Client) -> None:
    for k in range(CONVERGE_TICKS):
        for i in (1, 2, 3):
            client.send(i, k, START[i - 1] + 0.002 * k)
    client.estimate(CONVERGE_TICKS - 1)
    got = [e for e in client.estimates if e.tick < CONVERGE_TICKS]
    assert [e.tick for e in got] == list(range(CONVERGE_TICKS))
    assert all(e.observable and e.sensors == 3 and e.reason is None for e in got)
    assert all(
        e.dos_equilateral is not None and e.dos_equilateral > 0 and e.det_fim > 0 for e in got
    )  # type: ignore[operator]
    d2 = np.array([_mahalanobis2(e.x, e.y, e.cov) for e in got])  # type: ignore[arg-type]
    assert 1.2 < d2.mean() < 3.0, d2.mean()  # chi2(2) has mean 2; the mean of 150 has sd 0.16
    assert np.sum(d2 > CHI2_999) <= 1
    last = got[-1]
    assert last.fused_x is not None and last.fused_y is not None and last.fused_cov is not None
    assert _mahalanobis2(last.fused_x, last.fused_y, last.fused_cov) < CHI2_999
    assert (
        np.trace(np.reshape(last.fused_cov, (2, 2))) < np.trace(np.reshape(last.cov, (2, 2))) / 50
    )
    assert math.hypot(last.fused_x - TARGET[0], last.fused_y - TARGET[1]) < 0.02


def _unobservable(client: Client) -> None:
    line = np.array([[0.0, 0.5], [1.0, 0.5], [4.0, 0.5]])  # sensors on a line through the target
    for i, theta in zip((1, 2, 3), (0.0, 0.0, math.pi), strict=True):
        client.send(i, 150, line[i - 1], theta)
    client.send(1, 151, START[0])  # tick 151: agent 1 only; tick 152 completes it
    for i in (1, 2, 3):
        client.send(i, 152, START[i - 1])
    parallel, single, after = (client.estimate(t) for t in (150, 151, 152))
    assert not parallel.observable and "parallel" in (parallel.reason or "")
    assert (parallel.x, parallel.y, parallel.cov, parallel.det_fim) == (None, None, None, None)
    assert parallel.fused_x is not None  # the fused estimate lives on
    assert not single.observable and "at least 2 sensors, found 1" in (single.reason or "")
    assert single.sensors == 1 and after.observable


def _grace_and_late(client: Client) -> None:
    for i in (1, 2):
        client.send(i, 153, START[i - 1])
    estimate = client.estimate(153, timeout=10)  # closed by the grace period, not by agent 3
    assert estimate.observable and estimate.sensors == 2 and estimate.dos_equilateral is None
    client.send(3, 153, START[2])  # too late: counted, not used


def _garbage(client: Client) -> None:
    raw = client.session.put
    key1 = bearing_key(client.fleet, 1)
    raw(key1, b"not json at all")
    doc = json.loads(encode(client.bearing(1, 160, START[0], 0.1)))
    doc["bearing_rad"] = float("nan")
    raw(key1, json.dumps(doc).encode())  # a NaN literal
    doc["bearing_rad"] = 7.0
    raw(key1, json.dumps(doc).encode())  # out of [-pi, pi]
    forged = Stamper("agent-2", client.scenario.hash).make(
        Bearing, key=key1, tick=160, agent=1, x=0.0, y=0.0, bearing_rad=0.1, sigma_rad=SIGMA
    )
    client.pub.put(key1, forged)
    foreign = Stamper("agent-1", "deadbeef").make(
        Bearing, key=key1, tick=160, agent=1, x=0.0, y=0.0, bearing_rad=0.1, sigma_rad=SIGMA
    )
    client.pub.put(key1, foreign)
    stranger = Stamper("agent-9", client.scenario.hash).make(
        Bearing,
        key=bearing_key(client.fleet, 9),
        tick=160,
        agent=9,
        x=0.0,
        y=0.0,
        bearing_rad=0.1,
        sigma_rad=SIGMA,
    )
    client.pub.put(bearing_key(client.fleet, 9), stranger)
    for i in (1, 2, 3):
        client.send(i, 161, START[i - 1])
    assert client.estimate(161).observable  # still alive and estimating
    expected = {
        "not-json",
        "non-finite",
        "schema",
        "forged-sender",
        "foreign-scenario",
        "unknown-agent",
        "late",
    }

    def counted() -> bool:
        return any(expected <= set(s.rejected) for s in client.statuses)

    wait_until(counted, timeout=10, what=f"a Status counting {sorted(expected)}")
    status = next(s for s in client.statuses if expected <= set(s.rejected))
    assert status.state == "running" and status.extra["estimates"] >= 155  # type: ignore[operator]
    assert 153 not in {e.tick for e in client.estimates if e.sensors == 3}


def test_localizer_process_end_to_end(localizer: tuple[Child, Client]) -> None:
    child, client = localizer
    _converge(client)
    _unobservable(client)
    _grace_and_late(client)
    _garbage(client)
    assert child.terminate(timeout=15) == 0
    wait_until(
        lambda: "localizer" not in alive_senders(client.session, client.fleet, timeout=1.0),
        timeout=10,
        what="the localizer's token to vanish",
    )
    wait_until(
        lambda: any(s.state == "stopping" for s in client.statuses),
        timeout=5,
        what="a stopping Status",
    )
    assert not any("Traceback" in line for line in child.stderr_lines), child.stderr_lines[-20:]


def test_check_validates_without_connecting(spawn: Callable[..., Child]) -> None:
    ok = spawn(
        shapeform_cmd("localizer", str(SCENARIO), "--check", "--connect", "tcp/127.0.0.1:9"),
        timeout=60,
    )
    assert ok.proc.wait(timeout=60) == 0
    ok.wait_for_line(rf"^ok: localizer paper-e4 {load_scenario(SCENARIO).hash}$", timeout=5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--grace", "0"), "--grace must be a finite number of seconds > 0"),
        (("--block", "0"), "--block must be an integer >= 1"),
        (("--connect", "nonsense"), "connect endpoint 'nonsense'"),
    ],
)
def test_check_refuses_bad_options(
    spawn: Callable[..., Child], args: tuple[str, ...], message: str
) -> None:
    bad = spawn(shapeform_cmd("localizer", str(SCENARIO), "--check", *args), timeout=60)
    assert bad.proc.wait(timeout=60) == 2
    bad.close()
    assert any(message in line for line in bad.stderr_lines), bad.stderr_lines
