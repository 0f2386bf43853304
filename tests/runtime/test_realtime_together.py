"""runtime.ticking.realtime_together (issue 20): hosted realtime runs on ONE thread,
through serve_many(together=...). Every run publishes before any run waits in each tick,
all tick hooks run on the calling thread, a run that cannot start gets code 1 while the
others run to the end, each finishes as itself. A real zenoh peer session; the runs are
stand-ins (``_Ticker``) for an agent's run, on a 100 Hz grid."""

from __future__ import annotations

import threading
import time

import zenoh
from shapeform.runtime.process import Build, serve_many
from shapeform.runtime.ticking import TickProcess, realtime_together

from tests.runtime.tick_stand import StandConfig, StandScenario

TICKS = 20


def _config() -> StandConfig:
    return StandConfig(scenario=StandScenario(ticks=TICKS))


Event = tuple[str, str, int, int]  # (hook, sender, tick, thread id)


class _Ticker(TickProcess[None]):
    """A stand-in realtime run that records its hooks; ``problem``: it cannot start."""

    def __init__(
        self,
        config: StandConfig,
        session: zenoh.Session,
        name: str,
        *,
        epoch_ns: int,
        events: list[Event],
        problem: str | None = None,
    ) -> None:
        status_key = f"shapeform/{config.fleet}/{name}/status"
        super().__init__(config, session, sender=name, status_key=status_key)
        self.epoch, self.events, self.problem = epoch_ns, events, problem
        self.go_live()

    def _note(self, hook: str, tick: int) -> None:
        self.events.append((hook, self.sender, tick, threading.get_ident()))

    def start(self) -> str | None:
        return self.problem

    def realtime_start(self) -> tuple[int, int]:
        return 0, self.epoch

    def realtime_ready(self, tick: int) -> bool:
        return True

    def realtime_publish(self, tick: int) -> None:
        self._note("publish", tick)

    def realtime_tick(self, tick: int, deadline_ns: int) -> None:
        self._note("tick", tick)

    def realtime_end(self) -> None:
        self._note("end", self.tick)

    def finish(self, last_tick: int) -> None:
        self._note("finish", last_tick)
        super().finish(last_tick)


def _builds(
    config: StandConfig, names: dict[str, str | None], events: list[Event]
) -> list[tuple[str, Build]]:
    epoch = time.time_ns() + 200_000_000  # tick 0 in 0.2 s

    def build(name: str) -> Build:
        def make(session: zenoh.Session) -> _Ticker:
            problem = names[name]
            return _Ticker(config, session, name, epoch_ns=epoch, events=events, problem=problem)

        return make

    return [(name, build(name)) for name in names]


def test_hosted_realtime_runs_tick_on_one_thread_publishing_before_waiting() -> None:
    config = _config()
    events: list[Event] = []
    names = {"agent-1": None, "agent-2": "no vehicle", "agent-3": None}
    assert serve_many(config, _builds(config, names, events), together=realtime_together) == 1
    assert not any(sender == "agent-2" for _, sender, _, _ in events)  # it never started
    ticking = [e for e in events if e[0] in ("publish", "tick", "end")]
    assert len({thread for *_, thread in ticking}) == 1  # one thread for every tick hook
    assert ticking[0][3] == threading.get_ident()  # the calling thread
    ticks = sorted({tick for hook, _, tick, _ in ticking if hook != "end"})
    assert ticks and ticks[-1] == TICKS - 1  # a loaded machine may skip ticks, not the end
    for tick in ticks:
        order = [(hook, s) for hook, s, t, _ in ticking if t == tick and hook != "end"]
        assert order == [
            ("publish", "agent-1"),
            ("publish", "agent-3"),
            ("tick", "agent-1"),
            ("tick", "agent-3"),
        ], (tick, order)
    assert [(h, s, t) for h, s, t, _ in ticking if h == "end"] == [
        ("end", "agent-1", TICKS),
        ("end", "agent-3", TICKS),
    ]
    finishes = sorted((s, t) for h, s, t, _ in events if h == "finish")
    assert finishes == [("agent-1", TICKS), ("agent-3", TICKS)]
    assert not config.stop.is_set()


def test_a_stop_before_the_first_tick_stops_every_hosted_run() -> None:
    config = _config()
    events: list[Event] = []
    config.stop.set("test")
    names: dict[str, str | None] = {"agent-1": None, "agent-2": None}
    builds = _builds(config, names, events)
    assert serve_many(config, builds, together=realtime_together) == 0
    assert events == []  # no tick hook and no finish ran
