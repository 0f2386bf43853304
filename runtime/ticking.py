"""The tick clock of the process skeleton (DESIGN.md §2, tick protocol; docs/RUNTIME.md).

:class:`TickProcess` is the :class:`~runtime.process.BusProcess` of a process that ticks
(agent, coordinator): the tick period in whole ns, the realtime grid ``epoch + k dt`` with
its catch-up after an overrun, the lockstep wait (re-publish every ``republish_s`` so that
a lost message cannot deadlock the run, HOLD after ``[bus] stale_s``), the realtime wait
(until a deadline inside the tick) and the lifecycle ``starting -> running / hold -> done
| stopping | error``. A subclass fills the hooks (``lockstep``, ``lockstep_ready``,
``realtime_tick``, ...); they run on the tick thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, Generic, Protocol, TypeVar

import zenoh
from shapeform.protocols.vocabulary import TICK_MODES, TickMode, quoted_choices
from shapeform.runtime.errors import TickError
from shapeform.runtime.lifecycle import Presence, sleep_until
from shapeform.runtime.process import BusProcess, ProcessConfig, ScenarioLike, run_threads

__all__ = [
    "TickProcess",
    "TickConfig",
    "lockstep_together",
    "realtime_together",
    "tick_ns",
    "timing_problem",
]

T = TypeVar("T")
#: Longest single wait of a tick loop, s: stop requests and re-publishing stay prompt.
_WAIT_SLICE_S = 0.05


def tick_ns(dt: float) -> int:
    """The tick period ``dt`` (s) in whole ns: the step of the realtime grid."""
    return int(round(dt * 1e9))


def timing_problem(mode: str, deadline_fraction: float, positive: dict[str, float]) -> str | None:
    """What is wrong with a ticking process's settings (the message), or None."""
    if mode not in TICK_MODES:
        return f"mode must be {quoted_choices(TICK_MODES)}, found {mode!r}"
    if not 0.0 < deadline_fraction < 1.0:
        return f"deadline_fraction must be in (0, 1), found {deadline_fraction}"
    for name, value in positive.items():
        if not value > 0:
            return f"{name} must be > 0, found {value!r}"
    return None


class _ControlLike(Protocol):
    @property
    def dt(self) -> float: ...


class _BusTableLike(Protocol):
    @property
    def stale_s(self) -> float: ...
    @property
    def stale_ticks(self) -> int: ...


class _TickScenarioLike(ScenarioLike, Protocol):
    @property
    def ticks(self) -> int: ...
    @property
    def control(self) -> _ControlLike: ...
    @property
    def bus(self) -> _BusTableLike: ...


class TickConfig(ProcessConfig, Protocol):
    """What :class:`TickProcess` reads from a process config (``AgentConfig``, ...)."""

    @property
    def scenario(self) -> _TickScenarioLike: ...
    @property
    def republish_s(self) -> float: ...
    @property
    def deadline_fraction(self) -> float: ...
    @property
    def tick_mode(self) -> TickMode: ...


class TickProcess(BusProcess, Generic[T]):
    """A process that ticks (see the module); ``T`` is what :meth:`lockstep_ready` finds."""

    def __init__(
        self, config: TickConfig, session: zenoh.Session, *, sender: str, status_key: str
    ) -> None:
        super().__init__(config, session, sender=sender, status_key=status_key, express=True)
        sc = config.scenario
        self.presence = Presence(session, config.fleet)
        self.mode: TickMode = config.tick_mode
        self.dt = sc.control.dt
        self.dt_ns = tick_ns(self.dt)
        self.ticks = sc.ticks
        self.stale_s = sc.bus.stale_s
        self.stale_ticks = sc.bus.stale_ticks
        self.republish_s = config.republish_s
        self.deadline_ns = int(config.deadline_fraction * self.dt_ns)
        #: Realtime: wall-clock ns of tick 0 once known.
        self.epoch_ns: int | None = None
        #: The tick the loop waits for (under ``cond``), else None: a bus callback may wake
        #: the loop only when that tick is complete (one wake per tick, not per message).
        self.awaiting: int | None = None

    # -- hooks ---------------------------------------------------------------------------
    def start(self) -> str | None:
        """Before the first tick (e.g. wait for peers): why the run cannot start, or None."""
        return None

    def lockstep(self) -> int | None:
        """The lockstep loop: the last tick, or None on a stop. This one: from
        :meth:`lockstep_begin`, each tick :meth:`lockstep_publish`, :meth:`await_lockstep`,
        :meth:`lockstep_step` (a run with another shape overrides it)."""
        tick = self.lockstep_begin()
        while not self.stop.is_set():
            self.tick = tick
            if self.lockstep_publish(tick):
                return tick
            found = self.await_lockstep(tick)
            if found is None:
                return None
            self.lockstep_step(tick, found)
            tick += 1
        return None

    def lockstep_begin(self) -> int:
        """Before the first lockstep tick: the tick to start (or resume) at."""
        raise NotImplementedError

    def lockstep_publish(self, tick: int) -> bool:
        """Lockstep tick ``tick`` starts: what goes out first (an agent's State); True when
        ``tick`` is the last (the run ends there, nothing to wait for)."""
        raise NotImplementedError

    def lockstep_step(self, tick: int, found: T) -> None:
        """Tick ``tick``'s inputs are in (``found``, from :meth:`lockstep_ready`): its work."""
        raise NotImplementedError

    def lockstep_ready(self, tick: int) -> T | None:
        """Holding ``cond``: what lockstep tick ``tick`` waits for, or None while incomplete."""
        raise NotImplementedError

    def lockstep_republish(self, tick: int) -> None:
        """While waiting: send the last message again (a new seq)."""

    def lockstep_stale(self, tick: int) -> None:
        """While waiting longer than ``stale_s``, every turn: HOLD with the reason."""

    def realtime_start(self) -> tuple[int, int] | None:
        """``(first tick, epoch_ns)``, or None (a stop, or given up)."""
        raise NotImplementedError

    def realtime_ready(self, tick: int) -> bool:
        """Holding ``cond``: True when tick ``tick`` needs no more waiting."""
        raise NotImplementedError

    def realtime_publish(self, tick: int) -> None:
        """Realtime tick ``tick`` starts: what goes out before any waiting (an agent's
        State). Hosted runs (:func:`realtime_together`) all publish before any waits."""

    def realtime_tick(self, tick: int, deadline_ns: int) -> None:
        """Realtime tick ``tick``, on time, after :meth:`realtime_publish`; wait for inputs
        until ``deadline_ns`` at most."""
        raise NotImplementedError

    def realtime_late(self, tick: int, behind: int) -> None:
        """Tick ``tick`` started ``behind`` ticks late (an overrun): the loop skips them."""
        self.log.warning(
            "%s: %d tick(s) late at tick %d; skipping ahead", self.sender, behind, tick
        )

    def realtime_end(self) -> None:
        """After the last realtime tick (``self.tick == self.ticks``)."""

    def finish(self, last_tick: int) -> None:
        """After the last tick of a run that was not stopped."""
        self.tick = last_tick
        self.publish_status("done")
        self.log.info("%s: done at tick %d", self.sender, last_tick)

    # -- the skeleton --------------------------------------------------------------------
    def run(self) -> int:
        """``starting``, :meth:`start`, the ticks, :meth:`finish`: 0, or 1 if it cannot start."""
        self.publish_status("starting")
        problem = self.start()
        if self.stop.is_set():
            return self.stopped()
        if problem is not None:
            self.publish_status("error", reason=problem)
            return 1
        end = self.lockstep() if self.mode == "lockstep" else self.realtime()
        if end is None:
            return self.stopped()
        self.finish(end)
        return 0

    def stopped(self) -> int:
        self.log.info("%s: stopping at tick %d (%s)", self.sender, self.tick, self.stop.reason)
        self.publish_status("stopping", reason=self.stop.reason)
        return 0

    def await_lockstep(self, tick: int) -> T | None:
        """Block until :meth:`lockstep_ready` finds tick ``tick`` complete; None on a stop.

        Meanwhile :meth:`lockstep_republish` every ``republish_s`` and, after ``stale_s``,
        :meth:`lockstep_stale` each turn (DESIGN.md §2: nothing sleeps, a lost message
        cannot deadlock the run, HOLD names what is missing).
        """
        mono, republish_s = self.clocks.monotonic, self.republish_s
        started = last_pub = mono()
        while not self.stop.is_set():
            with self.cond:
                found = self.lockstep_ready(tick)
                if found is None:
                    self.awaiting = tick
                    self.cond.wait(max(0.0, min(republish_s - (mono() - last_pub), _WAIT_SLICE_S)))
                    self.awaiting = None
                    found = self.lockstep_ready(tick)
            if found is not None:
                return found
            now = mono()
            if now - started >= self.stale_s:
                self.lockstep_stale(tick)
            if now - last_pub >= republish_s:
                self.lockstep_republish(tick)
                last_pub = now
            self.maybe_status()
        return None

    def await_deadline(self, tick: int, deadline_ns: int) -> None:
        """Holding ``cond``: wait until :meth:`realtime_ready`, wall-clock ``deadline_ns``
        or a stop, whichever comes first."""
        wall = self.clocks.wall_ns
        while not self.stop.is_set() and not self.realtime_ready(tick):
            left = (deadline_ns - wall()) / 1e9
            if left <= 0:
                return
            self.awaiting = tick
            self.cond.wait(min(left, _WAIT_SLICE_S))
            self.awaiting = None

    def realtime(self) -> int | None:
        """Tick ``k`` starts at ``epoch + k dt`` on the wall clock; overruns skip ahead."""
        return _realtime_ticks([self])

    def close(self) -> None:
        super().close()
        self.presence.close()


def _realtime_ticks(runs: Sequence[TickProcess[Any]]) -> int | None:
    """The realtime loop of ``runs`` on this thread (one run, or a process's hosted runs on
    one scenario, StopFlag and clocks): the last tick, or None on a stop. Tick ``k`` starts
    at ``epoch + k dt``, one sleep for all; every run's :meth:`~TickProcess.realtime_publish`
    comes before any run's :meth:`~TickProcess.realtime_tick`, so that no hosted run waits
    for a State its neighbour on this thread has not sent yet; overruns skip ahead."""
    starts: list[tuple[int, int]] = []
    for run in runs:
        start = run.realtime_start()
        if start is None:
            return None
        starts.append(start)
    lead = runs[0]
    epoch = starts[0][1]
    if any(e != epoch for _, e in starts):  # one coordinator fixes one epoch
        raise TickError(f"hosted runs were given different epochs: {sorted(starts)}")
    tick = max(t for t, _ in starts)
    for run in runs:
        run.epoch_ns = epoch
    dt_ns, clocks, stop, deadline_ns = lead.dt_ns, lead.clocks, lead.stop, lead.deadline_ns
    while tick < lead.ticks:
        for run in runs:
            run.tick = tick
        t_k = epoch + tick * dt_ns
        if not sleep_until(clocks, stop, t_k):
            return None
        behind = int((clocks.wall_ns() - epoch) // dt_ns - tick)
        if behind > 0:
            for run in runs:
                run.realtime_late(tick, behind)
            tick += behind
            continue
        for run in runs:
            run.realtime_publish(tick)
        for run in runs:
            run.realtime_tick(tick, t_k + deadline_ns)
        for run in runs:
            run.maybe_status()
        tick += 1
    for run in runs:
        run.tick = run.ticks
        run.realtime_end()
    return None if stop.is_set() else lead.ticks


class _Waiting:
    """One hosted run's lockstep wait in :func:`_lockstep_ticks`: its tick and timers."""

    __slots__ = ("run", "tick", "started", "last_pub")

    def __init__(self, run: TickProcess[Any], tick: int, now: float) -> None:
        self.run, self.tick, self.started, self.last_pub = run, tick, now, now


def _lockstep_ticks(runs: Sequence[TickProcess[Any]]) -> int | None:
    """The lockstep of ``runs`` (a process's hosted runs on one scenario, StopFlag and
    clocks) on this thread: the last tick, or None on a stop. Each run as
    :meth:`TickProcess.lockstep` (begin, then publish, wait, step per tick), every run at
    its own tick (a restart may resume them one tick apart); the thread sleeps on the
    cond of the run with the lowest tick (the others, at the same Gains or later, are ready
    no sooner), steps every run found ready, and keeps each waiting run's re-publishing
    and HOLD as :meth:`TickProcess.await_lockstep` does: no hosted run's lost message can
    deadlock the fleet."""
    lead = runs[0]
    stop, mono = lead.stop, lead.clocks.monotonic
    starts = [run.lockstep_begin() for run in runs]
    waiting: list[_Waiting] = []
    for run, tick in zip(runs, starts, strict=True):
        run.tick = tick
        if not run.lockstep_publish(tick):
            waiting.append(_Waiting(run, tick, mono()))
    while waiting and not stop.is_set():
        first = min(waiting, key=lambda w: w.tick)
        run, now = first.run, mono()
        left = min(w.run.republish_s - (now - w.last_pub) for w in waiting)
        with run.cond:
            if run.lockstep_ready(first.tick) is None:
                run.awaiting = first.tick
                run.cond.wait(max(0.0, min(left, _WAIT_SLICE_S)))
                run.awaiting = None
        for w in list(waiting):
            with w.run.cond:
                found = w.run.lockstep_ready(w.tick)
            if found is not None:
                w.run.lockstep_step(w.tick, found)
                w.tick += 1
                w.run.tick = w.tick
                w.started = w.last_pub = mono()
                if w.run.lockstep_publish(w.tick):
                    waiting.remove(w)
                continue
            now = mono()
            if now - w.started >= w.run.stale_s:
                w.run.lockstep_stale(w.tick)
            if now - w.last_pub >= w.run.republish_s:
                w.run.lockstep_republish(w.tick)
                w.last_pub = now
            w.run.maybe_status()
    return None if stop.is_set() else lead.ticks


def lockstep_together(runs: Sequence[BusProcess]) -> int:
    """Lockstep runs hosted by one process (:func:`runtime.process.serve_many`'s
    ``together``; issue 20) on ONE thread: as :func:`realtime_together`, the ticks in
    :func:`_lockstep_ticks` (one thread's wake-up when the Gains complete a tick, instead of
    one per run). Runs whose lockstep has another shape (:meth:`TickProcess.lockstep`
    overridden) are refused."""
    ticking = [r for r in runs if isinstance(r, TickProcess) and r.mode == "lockstep"]
    if len(ticking) != len(runs) or not ticking:
        raise TickError("lockstep_together runs lockstep TickProcesses only")
    if any(type(r).lockstep is not TickProcess.lockstep for r in ticking):
        raise TickError("lockstep_together runs the TickProcess lockstep shape only")
    return _together(ticking, _lockstep_ticks)


def realtime_together(runs: Sequence[BusProcess]) -> int:
    """Realtime runs hosted by one process (:func:`runtime.process.serve_many`'s
    ``together``; issue 20) on ONE thread: each run's lifecycle as :meth:`TickProcess.run`
    (``starting``, start, the ticks, finish or ``stopping``), the ticks in one loop
    (:func:`_realtime_ticks`: one wake-up per tick for the process instead of one per run),
    the finishes (an agent's lingering final State) side by side. 1 for a run that cannot
    start (the others go on), else 0."""
    ticking = [r for r in runs if isinstance(r, TickProcess) and r.mode == "realtime"]
    if len(ticking) != len(runs) or not ticking:
        raise TickError("realtime_together runs realtime TickProcesses only")
    return _together(ticking, _realtime_ticks)


def _together(
    ticking: Sequence[TickProcess[Any]],
    loop: Callable[[Sequence[TickProcess[Any]]], int | None],
) -> int:
    """Hosted runs' lifecycles with their ticks in ``loop`` on this thread (see
    :func:`realtime_together`)."""
    stop = ticking[0].stop
    codes = {id(r): 0 for r in ticking}
    for run in ticking:
        run.publish_status("starting")
    live: list[TickProcess[Any]] = []
    for run in ticking:
        problem = run.start()
        if stop.is_set():
            break
        if problem is not None:
            run.publish_status("error", reason=problem)
            codes[id(run)] = 1
        else:
            live.append(run)
    end = loop(live) if live and not stop.is_set() else None
    if end is None:
        for run in ticking:
            if codes[id(run)] == 0:
                run.stopped()
        return max(codes.values())
    errors: list[BaseException] = []

    def finish(run: TickProcess[Any]) -> None:
        try:
            run.finish(end)
        except BaseException as exc:  # re-raised below, on the calling thread
            errors.append(exc)

    run_threads([threading.Thread(target=finish, args=(r,), name=r.sender) for r in live])
    if errors:
        raise errors[0]
    return max(codes.values())
