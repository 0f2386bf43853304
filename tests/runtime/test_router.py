"""A real `shapeform router` subprocess on a free loopback port: messages and liveliness."""

from __future__ import annotations

import queue
import signal
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.protocols import keys
from shapeform.protocols.codec import Inbox, Stamper
from shapeform.protocols.messages import State
from shapeform.runtime.bus import (
    Publisher,
    Receiver,
    alive_senders,
    declare_liveliness,
    open_session,
    watch_liveliness,
)
from shapeform.runtime.config import BusConfig
from shapeform.runtime.errors import BusOpenError

from shapeform.cli import main as cli_main
from tests.helpers import Child, free_port, shapeform_cmd, wait_until
from tests.protocols.samples import FLEET, SCENARIO

pytestmark = pytest.mark.slow


def client(endpoint: str) -> BusConfig:
    return BusConfig(mode="client", connect=[endpoint])


def test_state_through_router(zenoh_router: tuple[Child, str]) -> None:
    _, endpoint = zenoh_router
    key = keys.state_key(FLEET, 1)
    inbox = Inbox(FLEET, SCENARIO, n_agents=4)
    receiver = Receiver(inbox)
    stamper = Stamper("agent-1", SCENARIO)
    with open_session(client(endpoint)) as rx, open_session(client(endpoint)) as tx:
        rx.declare_subscriber(keys.all_agents_wildcard(FLEET, "state"), receiver)
        with Publisher(tx) as pub:
            sent = []
            got = None
            # the subscription propagates asynchronously: publish until the first arrives
            for tick in range(200):
                msg = stamper.make(
                    State, key=key, tick=tick, agent=1, x=1.5, y=-2.0, vx=0.25, vy=0.0, hold=False
                )
                pub.put(key, msg)
                sent.append(msg)
                got = receiver.get(timeout=0.05)
                if got is not None:
                    break
            assert got is not None, "no State arrived through the router"
            assert got.key == key
            assert got.msg in sent
            assert got.payload.startswith(b"{")
            # after the first arrival every later message arrives, in order
            later = [
                stamper.make(
                    State,
                    key=key,
                    tick=1000 + i,
                    agent=1,
                    x=float(i),
                    y=0.0,
                    vx=0.0,
                    vy=0.0,
                    hold=False,
                )
                for i in range(20)
            ]
            for msg in later:
                pub.put(key, msg)
            received = []
            while len(received) < len(later):
                item = receiver.get(timeout=10)
                assert item is not None, f"only {len(received)} of {len(later)} arrived"
                if item.msg.tick >= 1000:
                    received.append(item.msg)
            assert received == later
    assert inbox.counts() == {}


def test_liveliness_appears_and_disappears(zenoh_router: tuple[Child, str]) -> None:
    _, endpoint = zenoh_router
    events: queue.Queue[tuple[str, bool]] = queue.Queue()

    def wait_event(expected: tuple[str, bool]) -> None:
        while True:
            event = events.get(timeout=10)
            if event == expected:
                return

    with open_session(client(endpoint)) as watcher:
        watch_liveliness(watcher, FLEET, lambda sender, alive: events.put((sender, alive)))
        with open_session(client(endpoint)) as other:
            token = declare_liveliness(other, FLEET, "coordinator")
            wait_event(("coordinator", True))
            # a query may briefly lag the subscriber's notification: poll with a deadline
            wait_until(
                lambda: alive_senders(watcher, FLEET, timeout=2) == {"coordinator"},
                timeout=10,
                what="the coordinator token in a liveliness query",
            )
            token.undeclare()
            wait_event(("coordinator", False))
            kept = declare_liveliness(other, FLEET, "agent-2")  # dropping it would withdraw it
            wait_event(("agent-2", True))
        # closing the session withdraws its tokens
        wait_event(("agent-2", False))
        del kept
        wait_until(
            lambda: alive_senders(watcher, FLEET, timeout=2) == set(),
            timeout=10,
            what="no token left in a liveliness query",
        )


def test_handler_errors_are_counted(zenoh_router: tuple[Child, str]) -> None:
    _, endpoint = zenoh_router
    inbox = Inbox(FLEET, SCENARIO)
    seen = threading.Event()

    def handler(_item: object) -> None:
        seen.set()
        raise RuntimeError("handler bug")

    key = keys.state_key(FLEET, 1)
    stamper = Stamper("agent-1", SCENARIO)
    with open_session(client(endpoint)) as rx, open_session(client(endpoint)) as tx:
        rx.declare_subscriber(key, Receiver(inbox, handler))
        tx.put(key, b"not json")  # counted, not raised
        with Publisher(tx) as pub:
            for tick in range(200):
                pub.put(
                    key,
                    stamper.make(
                        State, key=key, tick=tick, agent=1, x=0.0, y=0.0, vx=0.0, vy=0.0, hold=False
                    ),
                )
                if seen.wait(0.05):
                    break
    assert seen.is_set()
    assert inbox.counts().get("handler-error", 0) >= 1


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_router_exits_zero_on_signal(spawn: Callable[..., Child], signum: int) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn(shapeform_cmd("router", "--listen", endpoint), timeout=60)
    line = router.wait_for_line("^router listening on ", timeout=30)
    assert line.string == f"router listening on {endpoint}"
    router.proc.send_signal(signum)
    assert router.proc.wait(timeout=15) == 0


def test_router_with_config_file(spawn: Callable[..., Child], tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = tmp_path / "router.json5"
    conf.write_text(
        f'{{\n  // as handed to zenohd\n  mode: "router",\n'
        f'  listen: {{ endpoints: ["{endpoint}"] }},\n'
        f"  scouting: {{ multicast: {{ enabled: false }} }},\n}}\n"
    )
    router = spawn(shapeform_cmd("router", "--config", str(conf)), timeout=60)
    router.wait_for_line(f"^router listening on {endpoint}$", timeout=30)
    with open_session(client(endpoint)) as session:
        assert session.info.routers_zid()
    assert router.terminate() == 0


def test_client_without_router_fails() -> None:
    with pytest.raises(BusOpenError, match="cannot open a session"):
        with open_session(client(f"tcp/127.0.0.1:{free_port()}")):
            pass


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--listen", "bogus"], "listen endpoint 'bogus'"),
        (["--acl-scenario", "x.toml", "--credentials", "/nonexistent"], "no such scenario"),
        (["--config", "/nonexistent.json5"], "--config: no such file"),
        (["--fleet", "blue"], "--fleet only names the ACL key space"),
    ],
)
def test_router_bad_arguments(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["router", *argv]) == 2
    assert match in capsys.readouterr().err


def test_router_port_in_use(zenoh_router: tuple[Child, str], spawn: Callable[..., Child]) -> None:
    _, endpoint = zenoh_router
    second = spawn(shapeform_cmd("router", "--listen", endpoint), timeout=60)
    assert second.proc.wait(timeout=30) == 1
    wait_until(
        lambda: any("cannot start" in ln for ln in second.stderr_lines),
        timeout=10,
        what="the router's error line",
    )
