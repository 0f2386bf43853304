"""Garbage, NaN, a forged sender and a foreign scenario hash on every key the processes
subscribe to are dropped and counted (Status reject counters); the run still converges."""

from __future__ import annotations

import json
from collections.abc import Callable

import msgspec
import pytest
from shapeform.formation.metrics import shape_error
from shapeform.protocols.codec import Stamper, encode
from shapeform.protocols.keys import gains_key, state_key
from shapeform.protocols.messages import Gains, State
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

from tests.app.fleet import SCENARIOS, Fleet, probe
from tests.helpers import Child, wait_until

REASONS = ("not-json", "non-finite", "forged-sender", "foreign-scenario")


def _state(sender: str, scenario_hash: str, agent: int) -> State:
    return Stamper(sender, scenario_hash).make(
        State, key="k", tick=1, agent=agent, x=0.5, y=0.5, vx=0.0, vy=0.0, hold=False
    )


def _gains(sender: str, scenario_hash: str, n: int, n_tri: int) -> Gains:
    return Stamper(sender, scenario_hash).make(
        Gains,
        key="k",
        tick=1,
        mode="varying",
        scale=1.0,
        weights=[1.0] * n_tri,
        axis_gains=[1.0] * (2 * n),
        hold=False,
        missing=[],
    )


def _with_nan(msg: State | Gains, field: str) -> bytes:
    doc = msgspec.json.decode(encode(msg))
    doc[field] = float("nan")
    return json.dumps(doc).encode()


def bad_payloads(fleet: Fleet) -> list[tuple[str, bytes]]:
    """(key, payload) pairs: four kinds of bad message on every agent's state key and the
    gains key."""
    sc = fleet.scenario
    out: list[tuple[str, bytes]] = []
    for i in range(1, sc.n + 1):
        key = state_key(fleet.fleet, i)
        forger = f"agent-{i % sc.n + 1}"
        out += [
            (key, b"\x00garbage{"),
            (key, _with_nan(_state(f"agent-{i}", sc.hash, i), "x")),
            (key, encode(_state(forger, sc.hash, i))),
            (key, encode(_state(f"agent-{i}", "0123456789abcdef", i))),
        ]
    key = gains_key(fleet.fleet)
    out += [
        (key, b"[1, 2"),
        (key, _with_nan(_gains("coordinator", sc.hash, sc.n, sc.graph.n_tri), "scale")),
        (key, encode(_gains("agent-1", sc.hash, sc.n, sc.graph.n_tri))),
        (key, encode(_gains("coordinator", "0123456789abcdef", sc.n, sc.graph.n_tri))),
    ]
    return out


def _counted(obs, sender: str) -> bool:  # type: ignore[no-untyped-def]
    st = obs.status(sender)
    return st is not None and all(st.rejected.get(r, 0) >= 1 for r in REASONS)


@pytest.mark.slow
def test_bad_messages_dropped_counted_and_run_converges(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    fleet = Fleet(
        spawn,
        zenoh_router[1],
        SCENARIOS / "paper-e1.toml",
        ["--mode", "realtime", "--duration", "6"],
    )
    senders = ["coordinator", *(f"agent-{i}" for i in range(1, fleet.scenario.n + 1))]
    with (
        probe(fleet) as obs,
        open_session(BusConfig(mode="client", connect=(fleet.endpoint,))) as attacker,
    ):
        fleet.start()
        wait_until(lambda: (obs.common_tick() or -1) >= 10, timeout=60, what="tick 10")
        for key, payload in bad_payloads(fleet) * 3:
            attacker.put(key, payload)
        for sender in senders:
            wait_until(
                lambda s=sender: _counted(obs, s), timeout=10, what=f"{sender}'s reject counters"
            )
        codes = fleet.wait_done(timeout=60)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    for sender in senders:
        rejected = obs.status(sender).rejected  # type: ignore[union-attr]
        assert all(rejected[r] >= 1 for r in REASONS), (sender, rejected)
    _, z, _ = obs.samples()
    assert shape_error(z[-1], fleet.scenario.graph.edges, fleet.scenario.shape_sq)[0] < 1e-3
    assert obs.inbox.counts().keys() <= set(REASONS)  # the observer refused the same garbage
