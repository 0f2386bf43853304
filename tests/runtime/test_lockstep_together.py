"""runtime.ticking.lockstep_together (issue 20): hosted lockstep runs on ONE thread,
through serve_many(together=...). Every tick hook runs on the calling thread, each run
steps every tick in order, a run whose message is lost is re-published while the thread
sleeps on another run's cond (no deadlock), each finishes as itself, and a run with
another lockstep shape is refused. A real zenoh peer session; the runs are stand-ins
(``_Stepper``) for an agent's run: tick k of a run is ready once every run's State of k
counted."""

from __future__ import annotations

import threading
from collections import Counter

import pytest
import zenoh
from shapeform.runtime.errors import TickError
from shapeform.runtime.process import Build, serve_many
from shapeform.runtime.ticking import TickProcess, lockstep_together

from tests.runtime.tick_stand import StandBusTable, StandConfig, StandScenario

TICKS = 12
LOST_TICK = 5  # agent-2's first State of this tick is lost: only its re-publish counts
WATCHDOG_S = 60.0


def _config() -> StandConfig:
    scenario = StandScenario(n=2, ticks=TICKS, bus=StandBusTable(stale_s=30.0))
    return StandConfig(
        scenario=scenario, fleet="lock-together", republish_s=0.05, tick_mode="lockstep"
    )


class _Fleet:
    """The stand-ins' shared "bus": which States of each tick counted."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        self.lock = threading.Lock()
        self.counted: dict[int, set[str]] = {}
        self.runs: list[_Stepper] = []
        self.events: list[tuple[str, str, int, int]] = []  # (hook, sender, tick, thread)

    def count(self, sender: str, tick: int) -> None:
        with self.lock:
            self.counted.setdefault(tick, set()).add(sender)
        for run in self.runs:  # as a bus callback: wake a run waiting for this tick
            with run.cond:
                if run.awaiting == tick and run.lockstep_ready(tick) is not None:
                    run.cond.notify_all()

    def complete(self, tick: int) -> bool:
        with self.lock:
            return self.counted.get(tick, set()) == set(self.names)


class _Stepper(TickProcess[int]):
    def __init__(
        self, config: StandConfig, session: zenoh.Session, name: str, fleet: _Fleet
    ) -> None:
        status_key = f"shapeform/{config.fleet}/{name}/status"
        super().__init__(config, session, sender=name, status_key=status_key)
        self.bus_stand = fleet
        fleet.runs.append(self)
        self.lost = Counter[int]()
        self.go_live()

    def _note(self, hook: str, tick: int) -> None:
        self.bus_stand.events.append((hook, self.sender, tick, threading.get_ident()))

    def lockstep_begin(self) -> int:
        self._note("begin", 0)
        return 0

    def lockstep_publish(self, tick: int) -> bool:
        self._note("publish", tick)
        if self.sender == "agent-2" and tick == LOST_TICK and not self.lost[tick]:
            self.lost[tick] += 1  # lost on the way: nobody counts it
        else:
            self.bus_stand.count(self.sender, tick)
        return tick >= self.ticks

    def lockstep_ready(self, tick: int) -> int | None:
        return tick if self.bus_stand.complete(tick) else None

    def lockstep_republish(self, tick: int) -> None:
        self._note("republish", tick)
        self.bus_stand.count(self.sender, tick)

    def lockstep_step(self, tick: int, found: int) -> None:
        assert found == tick
        self._note("step", tick)

    def finish(self, last_tick: int) -> None:
        self._note("finish", last_tick)
        super().finish(last_tick)


def _builds(config: StandConfig, fleet: _Fleet) -> list[tuple[str, Build]]:
    def build(name: str) -> Build:
        return lambda session: _Stepper(config, session, name, fleet)

    return [(name, build(name)) for name in fleet.names]


def test_hosted_lockstep_runs_step_on_one_thread_and_a_lost_state_is_republished() -> None:
    config = _config()
    fleet = _Fleet(["agent-1", "agent-2"])
    watchdog = threading.Timer(WATCHDOG_S, config.stop.set, args=("watchdog",))
    watchdog.start()
    try:
        code = serve_many(config, _builds(config, fleet), together=lockstep_together)
    finally:
        watchdog.cancel()
    assert config.stop.reason != "watchdog", "the hosted lockstep deadlocked"
    assert code == 0
    ticking = [e for e in fleet.events if e[0] != "finish"]
    assert {thread for *_, thread in ticking} == {threading.get_ident()}  # the calling thread
    for name in fleet.names:
        steps = [t for hook, s, t, _ in ticking if hook == "step" and s == name]
        assert steps == list(range(TICKS)), (name, steps)
        publishes = [t for hook, s, t, _ in ticking if hook == "publish" and s == name]
        assert publishes == list(range(TICKS + 1))  # the last tick's State too, no wait after
    republished = [(s, t) for hook, s, t, _ in ticking if hook == "republish"]
    assert ("agent-2", LOST_TICK) in republished  # while the thread slept on agent-1's cond
    finishes = [(s, t) for hook, s, t, _ in fleet.events if hook == "finish"]
    assert sorted(finishes) == [("agent-1", TICKS), ("agent-2", TICKS)]


class _OwnLoop(_Stepper):
    def lockstep(self) -> int | None:  # another shape (as the coordinator's or consensus)
        return None


def test_a_run_with_its_own_lockstep_loop_is_refused() -> None:
    config = _config()
    fleet = _Fleet(["agent-1"])
    build: Build = lambda session: _OwnLoop(config, session, "agent-1", fleet)  # noqa: E731
    with pytest.raises(TickError, match="lockstep shape"):
        serve_many(config, [("agent-1", build)], together=lockstep_together)
