"""Faults on a real bus: a killed agent or coordinator puts the fleet in HOLD with a stated
reason; restarting the process resumes the run (DESIGN.md §2)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from shapeform.app.observer import Observer
from shapeform.formation.metrics import shape_error
from shapeform.formation.simulate import simulate_euler
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import all_agents_wildcard
from shapeform.protocols.messages import Command
from shapeform.runtime.bus import Received, Receiver
from shapeform.scenario.law import law_for

from tests.app.fleet import SCENARIOS, Fleet, probe
from tests.helpers import Child, wait_until

E1 = SCENARIOS / "paper-e1.toml"
#: Commands of each neighbour checked for HOLD after the victim went stale (ticks).
HELD_TICKS = 5


def _holding(obs: Observer, sender: str, needle: str) -> bool:
    st = obs.status(sender)
    return st is not None and st.state == "hold" and needle in (st.reason or "")


def _hold_tick(obs: Observer, sender: str, needle: str) -> int:
    return min(t for s, t, r in obs.holds if s == sender and needle in r)


def _running_after(obs: Observer, sender: str, tick: int) -> bool:
    return any(s == sender and state == "running" and t > tick for s, state, t in obs.transitions)


class Commands:
    """Every Command seen on the bus: (agent, tick) -> hold flag (the latest one)."""

    def __init__(self, fleet: Fleet, session: object) -> None:
        self.hold: dict[tuple[int, int], bool] = {}
        inbox = Inbox(fleet.fleet, fleet.scenario.hash, check_order=False)
        self.sub = session.declare_subscriber(
            all_agents_wildcard(fleet.fleet, "cmd"), Receiver(inbox, self._on)
        )  # type: ignore[arg-type]

    def _on(self, rx: Received) -> None:
        if isinstance(rx.msg, Command):
            self.hold[(rx.msg.agent, rx.msg.tick)] = rx.msg.hold

    def from_tick(self, agent: int, first: int) -> list[tuple[int, bool]]:
        """(tick, hold) of ``agent``'s Commands for ticks >= ``first`` seen so far."""
        return sorted((t, h) for (a, t), h in list(self.hold.items()) if a == agent and t >= first)


def _final_shape_error(obs: Observer) -> float:
    _, z, _ = obs.samples()
    return shape_error(z[-1], obs.scenario.graph.edges, obs.scenario.shape_sq)[0]


def _wait_tick(obs: Observer, tick: int, *, timeout: float = 60.0) -> None:
    wait_until(
        lambda: (obs.common_tick() or -1) >= tick,
        timeout=timeout,
        interval=0.02,
        what=f"every agent's state of tick {tick}",
    )


@pytest.mark.slow
def test_realtime_agent_killed_then_restarted(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    fleet = Fleet(spawn, zenoh_router[1], E1, ["--mode", "realtime", "--duration", "10"])
    victim = 2
    neighbours = [f"agent-{j + 1}" for j in fleet.scenario.graph.tri_neighbours(victim - 1)]
    with probe(fleet) as obs:
        commands = Commands(fleet, obs.session)
        fleet.start()
        _wait_tick(obs, 25)
        fleet.children[f"agent-{victim}"].kill()  # SIGKILL by PID
        for name in neighbours:
            wait_until(
                lambda n=name: _holding(obs, n, f"agent-{victim}"), timeout=10, what=f"{name} HOLD"
            )
        last = obs.newest_state(victim)
        assert last is not None
        first_held = last.tick + fleet.scenario.bus.stale_ticks
        for name in neighbours:
            # from the stale_ticks-th tick after the victim's last State on, a neighbour
            # commands zero (HOLD). Bound in ticks: wait until HELD_TICKS of its Commands
            # from then on have arrived (they may be in flight on a loaded machine), then
            # every one must hold. (Before: the window ended at the newest State the
            # observer had seen, which under load could precede its first tick: empty.)
            agent = int(name.split("-")[1])
            wait_until(
                lambda a=agent: len(commands.from_tick(a, first_held)) >= HELD_TICKS,
                timeout=30,
                what=f"{HELD_TICKS} Commands of {name} from tick {first_held}",
            )
            held = commands.from_tick(agent, first_held)
            assert all(h for _, h in held), (name, last.tick, held[:10])
        fleet.start_agent(victim)
        for name in neighbours:
            wait_until(
                lambda n=name: _running_after(obs, n, last.tick),
                timeout=30,
                what=f"{name} to resume",
            )
        codes = fleet.wait_done(timeout=60)
        commands.sub.undeclare()
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    assert _final_shape_error(obs) < 1e-3


@pytest.mark.slow
def test_realtime_coordinator_killed_then_restarted(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    fleet = Fleet(spawn, zenoh_router[1], E1, ["--mode", "realtime", "--duration", "10"])
    agents = [f"agent-{i}" for i in range(1, fleet.scenario.n + 1)]
    with probe(fleet) as obs:
        fleet.start()
        _wait_tick(obs, 25)
        fleet.children["coordinator"].kill()
        for name in agents:
            wait_until(lambda n=name: _holding(obs, n, "no gains"), timeout=10, what=f"{name} HOLD")
        held_at = max(_hold_tick(obs, name, "no gains") for name in agents)
        fleet.start_coordinator()
        for name in agents:
            wait_until(
                lambda n=name: _running_after(obs, n, held_at), timeout=30, what=f"{name} to resume"
            )
        codes = fleet.wait_done(timeout=60)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    assert _final_shape_error(obs) < 1e-3


@pytest.mark.slow
def test_lockstep_restarts_still_equal_euler(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    """Lockstep waits for a restarted agent or coordinator, which resume where the run was:
    the result is still the in-process Euler run."""
    fleet = Fleet(spawn, zenoh_router[1], E1, ["--mode", "lockstep", "--duration", "40"])
    victim = 3
    agents = [f"agent-{i}" for i in range(1, fleet.scenario.n + 1)]
    with probe(fleet) as obs:
        fleet.start()
        _wait_tick(obs, 50)
        fleet.children[f"agent-{victim}"].kill()
        neighbours = [f"agent-{j + 1}" for j in fleet.scenario.graph.tri_neighbours(victim - 1)]
        for name in neighbours:
            wait_until(
                lambda n=name: _holding(obs, n, f"agent-{victim}"), timeout=15, what=f"{name} HOLD"
            )
        fleet.start_agent(victim)
        _wait_tick(obs, (obs.common_tick() or 0) + 20)
        fleet.children["coordinator"].kill()
        for name in agents:
            wait_until(lambda n=name: _holding(obs, n, "no gains"), timeout=15, what=f"{name} HOLD")
        fleet.start_coordinator()
        codes = fleet.wait_done(timeout=120)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    sc = fleet.scenario
    reference = simulate_euler(
        law_for(sc), sc.initial, duration=sc.control.duration, dt=sc.control.dt
    )
    _, z, filled = obs.samples()
    assert filled == 0
    assert float(np.max(np.abs(z - reference.z))) == 0.0  # bit for bit, as README claims
