"""runtime.process.serve_many (issue 20): several runs on ONE session, one thread each,
each with its own liveliness token; the worst exit code; a run that raises stops the others
and its exception comes out; a signal stops them all. A real zenoh peer session on a
loopback port (no router); the runs are stand-ins (``_Stand``) for an agent's run."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable
from typing import Any

import pytest
import zenoh
from shapeform.protocols.keys import state_key
from shapeform.protocols.messages import State
from shapeform.runtime.bus import Received, open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Presence
from shapeform.runtime.process import Build, BusProcess, serve_many

from shapeform.errors import UsageError
from tests.helpers import free_port, wait_until
from tests.runtime.tick_stand import StandConfig

WAIT_S = 20.0


def _config(**changes: Any) -> StandConfig:
    return StandConfig(**{"fleet": "serve-many", **changes})


class _Stand(BusProcess):
    """A stand-in run: goes live, then ``then(self)`` gives its exit code."""

    def __init__(
        self, config: StandConfig, session: zenoh.Session, name: str, then: Callable[[_Stand], int]
    ) -> None:
        super().__init__(config, session, sender=name, status_key=f"shapeform/x/{name}/status")
        self.then = then
        self.thread = ""
        self.go_live()

    def run(self) -> int:
        self.thread = threading.current_thread().name
        return self.then(self)


def _builds(
    config: StandConfig, plan: dict[str, Callable[[_Stand], int]], made: list[_Stand]
) -> list[tuple[str, Build]]:
    def build(name: str) -> Build:
        def make(session: zenoh.Session) -> _Stand:
            made.append(_Stand(config, session, name, plan[name]))
            return made[-1]

        return make

    return [(name, build(name)) for name in plan]


def _until_stopped(run: _Stand) -> int:
    run.stop.wait(WAIT_S)
    return 0


def test_every_run_has_its_thread_and_token_and_the_worst_code_wins() -> None:
    config = _config()
    seen: dict[str, set[str]] = {}
    names = {"agent-1", "agent-2", "agent-3"}
    gate = threading.Barrier(3, timeout=WAIT_S)

    def all_alive_then(code: int) -> Callable[[_Stand], int]:
        def then(run: _Stand) -> int:
            gate.wait()  # every run is live now
            with Presence(run.session, run.fleet) as presence:
                missing = presence.wait_for(names, stop=run.stop, timeout=WAIT_S)
                seen[run.sender] = names - missing
            gate.wait()
            return code

        return then

    made: list[_Stand] = []
    plan = {"agent-1": all_alive_then(0), "agent-2": all_alive_then(1)}
    plan["agent-3"] = all_alive_then(0)
    assert serve_many(config, _builds(config, plan, made)) == 1
    assert seen == {name: names for name in names}  # one session, three tokens
    assert [r.thread for r in made] == [r.sender for r in made]
    assert len({id(r.session) for r in made}) == 1
    assert not config.stop.is_set()


def test_a_run_that_raises_stops_the_others_and_its_error_comes_out() -> None:
    config = _config()

    def fail(_run: _Stand) -> int:
        raise UsageError("no such vehicle")

    made: list[_Stand] = []
    plan = {"agent-1": _until_stopped, "agent-2": fail, "agent-3": _until_stopped}
    with pytest.raises(UsageError, match="no such vehicle"):
        serve_many(config, _builds(config, plan, made))
    assert config.stop.reason == "agent-2 failed"


def test_a_signal_stops_every_run() -> None:
    config = _config()

    def signal_self(run: _Stand) -> int:
        os.kill(os.getpid(), signal.SIGTERM)  # serve_many's handler only sets the flag
        return _until_stopped(run)

    made: list[_Stand] = []
    plan = {"agent-1": _until_stopped, "agent-2": signal_self, "agent-3": _until_stopped}
    assert serve_many(config, _builds(config, plan, made)) == 0
    assert config.stop.signal == signal.SIGTERM and config.stop.reason == "SIGTERM"
    assert len(made) == 3


def _state(run: _Stand, tick: int) -> State:
    key = state_key(run.fleet, 1)
    return run.stamper.make(
        State, key=key, tick=tick, agent=1, x=0.0, y=0.0, vx=0.0, vy=0.0, hold=False
    )


def test_hosted_runs_share_one_subscriber_per_key_and_decode_each_sample_once() -> None:
    """agent-2 and agent-3 both take agent-1's State: one SharedReceive subscriber hands
    every sample to both, decoded once (accepted counts samples, not deliveries); agent-3's
    handler raising leaves agent-2's deliveries whole (counted "handler-error"); agent-3
    closing removes only its handler."""
    config = _config()
    key = state_key(config.fleet, 1)
    got: dict[str, list[int]] = {"agent-2": [], "agent-3": []}
    subscribed = threading.Barrier(3, timeout=WAIT_S)
    first = threading.Barrier(3, timeout=WAIT_S)
    second_sent = threading.Event()
    made: list[_Stand] = []

    def receive(name: str, batches: int) -> Callable[[_Stand], int]:
        def handler(rx: Received) -> None:
            assert isinstance(rx.msg, State)
            got[name].append(rx.msg.tick)
            if name == "agent-3" and rx.msg.tick == 5:
                raise RuntimeError("agent-3's handler fails once")

        def then(run: _Stand) -> int:
            run.subscribe(key, handler)
            subscribed.wait()
            wait_until(lambda: len(got[name]) >= 20, timeout=WAIT_S, what=f"{name} batch 1")
            first.wait()
            if batches == 2:
                second_sent.wait(WAIT_S)
                wait_until(lambda: len(got[name]) >= 30, timeout=WAIT_S, what=f"{name} batch 2")
            return 0

        return then

    def publish(run: _Stand) -> int:
        subscribed.wait()
        for tick in range(20):
            run.pub.put(key, _state(run, tick))
        first.wait()
        assert run.shared is not None
        # agent-3's run ends and closes: its handler leaves, the subscriber stays for agent-2
        wait_until(lambda: len(run.shared._fans[key].handlers) == 1, timeout=WAIT_S)
        for tick in range(20, 30):
            run.pub.put(key, _state(run, tick))
        second_sent.set()
        return 0

    plan = {"agent-1": publish, "agent-2": receive("agent-2", 2), "agent-3": receive("agent-3", 1)}
    assert serve_many(config, _builds(config, plan, made)) == 0
    assert got["agent-2"] == list(range(30))
    assert got["agent-3"] == list(range(20))
    shared = made[0].shared
    assert shared is not None and all(r.shared is shared for r in made)
    assert shared.accepted == 30  # 30 samples decoded once each, 50 deliveries
    assert shared.counts() == {"handler-error": 1}
    assert made[1].rejected() == {"handler-error": 1}  # a hosted run reports the shared path's
    assert shared._fans == {}  # every handler gone: the subscriber was undeclared


def test_a_run_on_its_own_session_subscribes_as_before() -> None:
    """Outside serve_many a BusProcess has no shared receive path."""
    config = _config()
    with open_session(config.bus) as session:
        run = _Stand(config, session, "agent-1", lambda _r: 0)
        with run:
            assert run.shared is None
            run.subscribe(state_key(config.fleet, 2), lambda _rx: None)
            assert run.rejected() == {} and run.accepted == 0


def test_hosted_runs_hand_each_other_their_messages_in_process_and_still_hear_the_rest() -> None:
    """What a hosted run publishes reaches the other hosted runs as the very message object,
    on the publisher's thread and exactly once (the shared subscriber takes REMOTE samples
    only: zenoh's own loopback would deliver it a second time); a State from another
    session still arrives through the shared subscriber, decoded, exactly once."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = _config(bus=BusConfig(mode="peer", listen=(endpoint,)))
    key = state_key(config.fleet, 1)
    got: list[tuple[State, str]] = []
    sent: list[State] = []
    subscribed = threading.Barrier(2, timeout=WAIT_S)
    local_seen = threading.Event()

    def handler(rx: Received) -> None:
        assert isinstance(rx.msg, State)
        got.append((rx.msg, threading.current_thread().name))

    def listen(run: _Stand) -> int:
        run.subscribe(key, handler)
        subscribed.wait()
        local_seen.wait(WAIT_S)
        with open_session(BusConfig(mode="peer", connect=(endpoint,))) as other:
            remote = _Stand(config, other, "agent-1", lambda _r: 0)
            with remote:
                assert remote.shared is None  # its own session: nothing hosted
                # until the remote session's route to the listener settles: publish, poll
                wait_until(
                    lambda: (
                        remote.pub.put(key, _state(remote, 100)) is None
                        and any(m.tick == 100 for m, _ in got)
                    ),
                    timeout=WAIT_S,
                    what="a State from another session",
                )
        return 0

    def publish(run: _Stand) -> int:
        subscribed.wait()
        for tick in range(3):
            sent.append(_state(run, tick))
            run.pub.put(key, sent[-1])
        wait_until(lambda: len(got) >= 3, timeout=WAIT_S, what="the local deliveries")
        local_seen.set()
        return 0

    made: list[_Stand] = []
    plan = {"agent-1": publish, "agent-2": listen}
    assert serve_many(config, _builds(config, plan, made)) == 0
    local = [(m, t) for m, t in got if m.tick < 3]
    assert [m for m, _ in local] == sent and all(
        a is b for (a, _), b in zip(local, sent, strict=True)
    )
    assert {t for _, t in local} == {"agent-1"}  # on the publisher's own thread
    remote_got = [m for m, _ in got if m.tick == 100]
    assert remote_got and all(m not in sent for m in remote_got)  # decoded copies
    assert len({m.seq for m in remote_got}) == len(remote_got)  # each once
    assert len(got) == 3 + len(remote_got)  # no local message came a second time
