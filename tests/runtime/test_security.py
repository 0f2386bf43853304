"""A real router with user/password auth and the scenario's ACL (zenoh 1.10.2).

Negative deliveries are proven with a barrier where the order is guaranteed (the same
session puts the forbidden sample first, then an allowed one: if the first were not
dropped it would arrive first) and with a short bounded wait otherwise. Each negative has
a positive control: the watching session, which could receive the refused samples, does
receive an allowed one, so "nothing arrived" cannot come from a watcher that hears
nothing. A session's own puts reach its own subscribers locally, past the router and its
ACL, so the watcher is always another session.
"""

from __future__ import annotations

import json
import os
import queue
import stat
import threading
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
import zenoh
from shapeform.protocols import keys
from shapeform.runtime.bus import declare_liveliness, open_session, watch_liveliness
from shapeform.runtime.config import BusConfig, write_zenoh_config
from shapeform.runtime.errors import BusOpenError
from shapeform.runtime.security import acl_config, generate_credentials, write_credentials

from tests.helpers import (
    Child,
    free_port,
    shapeform_cmd,
    start_router,
    wait_until,
)
from tests.helpers import spawn as spawn_child

pytestmark = pytest.mark.slow

FLEET = "acl-test"
SCENARIO_TOML = """\
name = "acl-test"
[formation]
agents = 3
edges = [[1,2],[2,3],[3,1]]
shape_sq = [1,1,1]
initial = [[0,0],[1,0],[0,1]]
"""
QUIET_S = 0.5  # how long a forbidden sample is given to (not) arrive


class Secured:
    def __init__(self, endpoint: str, creds: dict[str, str]) -> None:
        self.endpoint = endpoint
        self.creds = creds
        self.stack = ExitStack()

    def session(self, user: str | None, password: str | None = None) -> zenoh.Session:
        if user is not None and password is None:
            password = self.creds[user]
        cfg = BusConfig(connect=[self.endpoint], user=user, password=password)
        return self.stack.enter_context(open_session(cfg))


@pytest.fixture(scope="module")
def secured_router(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[str, dict[str, str]]]:
    tmp = tmp_path_factory.mktemp("secured")
    scenario = tmp / "acl.toml"
    scenario.write_text(SCENARIO_TOML)
    creds = generate_credentials(3)
    write_credentials(tmp / "usrpwd.txt", creds)
    children: list[Child] = []

    def spawner(cmd: list[str], *, timeout: float, **kw: object) -> Child:
        child = spawn_child(cmd, timeout=timeout, **kw)  # type: ignore[arg-type]
        children.append(child)
        return child

    try:
        router, endpoint = start_router(
            spawner,
            extra_args=["--credentials", str(tmp / "usrpwd.txt"), "--acl-scenario", str(scenario)],
        )
        wait_until(
            lambda: "shapeform router: user/password auth + ACL enabled" in router.stderr_lines,
            timeout=10,
            what="the router's security line",
        )
        assert router.stdout_lines == [f"router listening on {endpoint}"]
        yield endpoint, creds
    finally:
        for child in children:
            child.close()


@pytest.fixture
def bus(secured_router: tuple[str, dict[str, str]]) -> Iterator[Secured]:
    secured = Secured(*secured_router)
    with secured.stack:
        yield secured


class Sink:
    """Samples received on the fleet's whole key space, by key."""

    def __init__(self, session: zenoh.Session) -> None:
        self.items: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self.sub = session.declare_subscriber(
            keys.fleet_wildcard(FLEET),
            lambda s: self.items.put((str(s.key_expr), s.payload.to_bytes())),
        )

    def until(self, key: str, payload: bytes, *, timeout: float = 10.0) -> list[tuple[str, bytes]]:
        """Everything received up to and including (key, payload)."""
        seen = []
        while True:
            item = self.items.get(timeout=timeout)
            seen.append(item)
            if item == (key, payload):
                return seen

    def quiet(self, seconds: float = QUIET_S) -> list[tuple[str, bytes]]:
        done = threading.Event()
        done.wait(seconds)
        out = []
        while not self.items.empty():
            out.append(self.items.get_nowait())
        return out


def put_until_seen(session: zenoh.Session, sink: Sink, key: str) -> None:
    """Warm up the route: put on an allowed key until the sink sees it."""
    for i in range(200):
        session.put(key, f"warm-{i}".encode())
        try:
            item = sink.items.get(timeout=0.05)
        except queue.Empty:
            continue
        if item[0] == key:
            sink.quiet(0.1)
            return
    raise TimeoutError(f"nothing arrived on {key}")


@pytest.mark.parametrize(
    ("user", "password"), [(None, None), ("agent-1", "wrong"), ("mallory", "x")]
)
def test_login_refused(bus: Secured, user: str | None, password: str | None) -> None:
    with pytest.raises(BusOpenError, match="cannot open a session"):
        bus.session(user, password)


def test_agent_puts_only_on_its_own_keys(bus: Secured) -> None:
    sink = Sink(bus.session("recorder"))
    agent1 = bus.session("agent-1")
    own = keys.state_key(FLEET, 1)
    put_until_seen(agent1, sink, own)
    forbidden = [
        keys.state_key(FLEET, 2),
        keys.gains_key(FLEET),
        keys.vehicle_key(FLEET, 1),
        keys.setpoint_key(FLEET, 1),
        keys.estimate_key(FLEET),
    ]
    for key in forbidden:
        agent1.put(key, b"forged")
    agent1.put(own, b"barrier")
    seen = sink.until(own, b"barrier")
    assert seen == [(own, b"barrier")], f"forbidden samples were delivered: {seen}"
    assert sink.quiet() == []


@pytest.mark.parametrize(
    ("user", "allowed"),
    [
        ("coordinator", [keys.gains_key(FLEET), keys.coordinator_status_key(FLEET)]),
        (
            "bridge",
            [
                keys.setpoint_key(FLEET, 2),
                keys.vehicle_key(FLEET, 2),
                keys.bridge_status_key(FLEET),
            ],
        ),
        ("localizer", [keys.estimate_key(FLEET)]),
    ],
)
def test_services_put_on_their_keys(bus: Secured, user: str, allowed: list[str]) -> None:
    sink = Sink(bus.session("recorder"))
    session = bus.session(user)
    put_until_seen(session, sink, allowed[0])
    session.put(keys.state_key(FLEET, 1), b"forged")
    for key in allowed:
        session.put(key, b"ok")
    seen = [k for k, _ in sink.until(allowed[-1], b"ok")]
    assert seen == allowed


def test_recorder_cannot_publish(bus: Secured) -> None:
    """Watched by a second recorder session, which may read every key of the fleet: the
    control shows it receives agent-1's State and the coordinator's Gains."""
    sink = Sink(bus.session("recorder"))
    recorder = bus.session("recorder")
    agent1, coordinator = bus.session("agent-1"), bus.session("coordinator")
    state, gains = keys.state_key(FLEET, 1), keys.gains_key(FLEET)
    put_until_seen(agent1, sink, state)
    put_until_seen(coordinator, sink, gains)
    for key in (state, gains, keys.fleet_wildcard(FLEET)[:-3] + "/recorder/x"):
        recorder.put(key, b"from-recorder")
    agent1.put(state, b"control")
    seen = sink.until(state, b"control")  # the watcher hears an allowed State ...
    coordinator.put(gains, b"control")
    seen += sink.until(gains, b"control")  # ... and allowed Gains
    assert [item for item in seen + sink.quiet() if item[1] == b"from-recorder"] == []


def test_liveliness_tokens_only_for_oneself(bus: Secured) -> None:
    events: queue.Queue[tuple[str, bool]] = queue.Queue()
    watcher = bus.session("recorder")
    watch_liveliness(watcher, FLEET, lambda sender, alive: events.put((sender, alive)))
    agent1 = bus.session("agent-1")
    # tokens must stay referenced: zenoh withdraws a garbage-collected token
    forged = declare_liveliness(agent1, FLEET, "coordinator")  # not agent-1's: dropped
    own = declare_liveliness(agent1, FLEET, "agent-1")
    assert events.get(timeout=10) == ("agent-1", True)
    done = threading.Event()
    done.wait(QUIET_S)
    extra = [events.get_nowait() for _ in range(events.qsize())]
    assert extra == []

    # a liveliness query is allowed and sees only the legitimate token
    # (a query may lag the subscriber's notification, or under load come back empty:
    # poll with a deadline)
    def tokens() -> list[str]:
        replies = watcher.liveliness().get(keys.alive_wildcard(FLEET), timeout=2)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    answer = wait_until(tokens, timeout=10, what="a liveliness query answer")
    assert answer == [keys.alive_key(FLEET, "agent-1")]
    own.undeclare()
    assert events.get(timeout=10) == ("agent-1", False)
    forged.undeclare()


def test_subscription_beyond_the_fleet_is_refused(bus: Secured) -> None:
    """A subscriber on ``shapeform/**`` (wider than the fleet) gets nothing, while another
    session of the same user, subscribed to a key it may read (its neighbour's State, which
    ``shapeform/**`` covers), gets the very sample: the control."""
    wide: queue.Queue[str] = queue.Queue()
    allowed: queue.Queue[bytes] = queue.Queue()
    state = keys.state_key(FLEET, 1)
    agent2 = bus.session("agent-2")  # its own session: zenoh fans out locally per session
    agent2.declare_subscriber("shapeform/**", lambda s: wide.put(str(s.key_expr)))
    bus.session("agent-2").declare_subscriber(state, lambda s: allowed.put(s.payload.to_bytes()))
    sink = Sink(bus.session("recorder"))
    agent1 = bus.session("agent-1")
    put_until_seen(agent1, sink, state)
    wait_until(
        lambda: agent1.put(state, b"barrier") or b"barrier" in list(allowed.queue),
        timeout=10,
        interval=0.05,
        what="the control subscriber of agent-2 to hear agent-1's State",
    )
    sink.until(state, b"barrier")
    done = threading.Event()
    done.wait(QUIET_S)
    assert wide.empty(), list(wide.queue)


def test_only_the_coordinator_serves_the_snapshot(bus: Secured) -> None:
    key = keys.snapshot_key(FLEET)
    coordinator = bus.session("coordinator")
    agent1 = bus.session("agent-1")

    def answer(payload: bytes) -> object:
        def reply(query: zenoh.Query) -> None:
            query.reply(key, payload, attachment=keys.state_key(FLEET, 1).encode())

        return reply

    served = coordinator.declare_queryable(key, answer(b"coordinator-snapshot"))
    forged = agent1.declare_queryable(key, answer(b"forged-snapshot"))
    asker = bus.session("agent-2")

    def ask() -> list[bytes]:
        replies = asker.get(
            key,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
            timeout=2,
        )
        return sorted(r.ok.payload.to_bytes() for r in replies if r.ok is not None)

    # the queryable's declaration propagates asynchronously: ask until it answers
    answers: list[bytes] = []
    for _ in range(50):
        answers = ask()
        if answers:
            break
    assert answers == [b"coordinator-snapshot"]
    served.undeclare()
    forged.undeclare()


def test_written_config_file_secures_a_router(spawn: Callable[..., Child], tmp_path: Path) -> None:
    """The JSON5 file written for zenohd, given to `shapeform router --config`."""
    creds = generate_credentials(3)
    write_credentials(tmp_path / "usrpwd.txt", creds)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = BusConfig(
        mode="router",
        listen=[endpoint],
        credentials_file=str(tmp_path / "usrpwd.txt"),
        acl=acl_config(FLEET, 3),
    )
    path = write_zenoh_config(tmp_path / "router.json5", cfg)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    doc = json.loads(path.read_text())
    assert doc["transport"]["auth"]["usrpwd"]["dictionary_file"].endswith("usrpwd.txt")
    assert doc["access_control"]["default_permission"] == "deny"
    router = spawn(shapeform_cmd("router", "--config", str(path)), timeout=60)
    router.wait_for_line(f"^router listening on {endpoint}$", timeout=30)
    with pytest.raises(BusOpenError):
        with open_session(BusConfig(connect=[endpoint])):
            pass
    login = BusConfig(connect=[endpoint], user="bridge", password=creds["bridge"])
    with open_session(login) as session:
        assert session.info.routers_zid()
    assert router.terminate() == 0


def test_declared_publisher_delivers_every_message(bus: Secured) -> None:
    """A publisher declared before the subscriber must learn of it (egress declarations)."""
    key = keys.state_key(FLEET, 1)
    agent1 = bus.session("agent-1")
    publisher = agent1.declare_publisher(key)
    sink = Sink(bus.session("recorder"))
    count = 50
    first = None
    for i in range(400):  # until the first arrives: the subscription propagates
        publisher.put(f"warm-{i}".encode())
        try:
            first = sink.items.get(timeout=0.025)
            break
        except queue.Empty:
            continue
    assert first is not None, "nothing arrived from the declared publisher"
    for i in range(count):
        publisher.put(f"m{i}".encode())
    got = [p for _, p in sink.until(key, f"m{count - 1}".encode()) if p.startswith(b"m")]
    assert got == [f"m{i}".encode() for i in range(count)]
    publisher.undeclare()
