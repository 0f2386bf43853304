"""Realtime fault injection on localhost (issue "Fault injection"): one :class:`Run` is a
router, a coordinator and n agents as real processes (killed by PID), watched from here by
the launcher's Observer and a Command tap; :func:`trial` injects one fault at a random
moment and measures it. Shared by ``benchmarks/reliability.py`` and tests/reliability.

Measured per trial (wall-clock, this process's receive times):

* ``hold_s`` — from the signal to the last affected agent's first HOLD Command;
  ``hold_ticks`` — that Command's tick minus the victim's last State tick (agent faults);
* ``resume_s`` — from the restart (or SIGCONT) to the last affected agent's first running
  Command after it;
* ``stale_applied`` — running Commands computed from Gains ``stale_ticks`` or more ticks old.
"""

from __future__ import annotations

import math
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from shapeform.app.observer import Observer
from shapeform.formation.metrics import shape_error
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import all_agents_wildcard
from shapeform.protocols.messages import Command, State
from shapeform.runtime.bus import Received, Receiver, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario, load_scenario

from tests.app.fleet import overrides_of
from tests.helpers import Child, free_port, shapeform_cmd, spawn, wait_until

__all__ = ["FAULTS", "Run", "Trial", "trial", "CommandTap"]

CHILD_TIMEOUT = 300.0
#: fault name -> (victim, signal, restart?)
FAULTS: dict[str, tuple[str, int, str]] = {
    "agent SIGKILL + restart": ("agent", signal.SIGKILL, "restart"),
    "agent SIGSTOP + SIGCONT": ("agent", signal.SIGSTOP, "cont"),
    "coordinator SIGSTOP + SIGCONT": ("coordinator", signal.SIGSTOP, "cont"),
    "coordinator SIGKILL + restart": ("coordinator", signal.SIGKILL, "restart"),
    "router SIGKILL + restart": ("router", signal.SIGKILL, "restart"),
}


class CommandTap:
    """Every Command on the bus with its receive time (time.monotonic)."""

    def __init__(self, session: Any, sc: Scenario, fleet: str) -> None:
        self.sc = sc
        self.lock = threading.Lock()
        self.cmds: list[tuple[float, Command]] = []
        inbox = Inbox(fleet, sc.hash, n_agents=sc.n, check_order=False)
        self.sub = session.declare_subscriber(
            all_agents_wildcard(fleet, "cmd"), Receiver(inbox, self._on)
        )

    def _on(self, rx: Received) -> None:
        if isinstance(rx.msg, Command):
            with self.lock:
                self.cmds.append((time.monotonic(), rx.msg))

    def after(self, t: float, agent: int) -> list[tuple[float, Command]]:
        with self.lock:
            return [(r, c) for r, c in self.cmds if r >= t and c.agent == agent]

    def first(
        self, t: float, agent: int, *, hold: bool, needle: str = ""
    ) -> tuple[float, Command] | None:
        """The first Command of ``agent`` received at or after ``t`` with this hold flag (and,
        for a HOLD, a reason containing ``needle``: a HOLD for another cause does not count)."""
        return next(
            (
                (r, c)
                for r, c in self.after(t, agent)
                if c.hold == hold and needle in (c.reason or "")
            ),
            None,
        )

    def stale_applied(self) -> int:
        k = self.sc.bus.stale_ticks
        with self.lock:
            return sum(
                1
                for _, c in self.cmds
                if not c.hold and (c.gains_tick is None or c.tick - c.gains_tick >= k)
            )


class Run:
    """One realtime run on a fresh router; ``close()`` kills every child by PID."""

    def __init__(
        self,
        scenario_path: Path,
        args: tuple[str, ...],
        *,
        fleet: str,
        lifetime: float = CHILD_TIMEOUT,
    ) -> None:
        self.path = scenario_path
        self.lifetime = lifetime  # each child's bounded lifetime (its watchdog kills it after)
        self.args = args
        self.sc = load_scenario(scenario_path, overrides=overrides_of(args))
        self.fleet = fleet
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.children: dict[str, Child] = {}
        self.retired: list[Child] = []
        self._stack: list[Any] = []

    def _spawn(self, name: str, argv: list[str]) -> Child:
        old = self.children.get(name)
        if old is not None:
            self.retired.append(old)
        child = spawn(argv, timeout=self.lifetime)
        self.children[name] = child
        return child

    def start_router(self) -> None:
        child = self._spawn("router", shapeform_cmd("router", "--listen", self.endpoint))
        child.wait_for_line(r"^router listening on ", timeout=30)

    def start(self, name: str) -> Child:
        bus = ("--connect", self.endpoint, "--fleet", self.fleet)
        if name == "router":
            self.start_router()
            return self.children["router"]
        if name == "coordinator":
            return self._spawn(name, shapeform_cmd("coordinator", str(self.path), *self.args, *bus))
        agent = int(name.split("-")[1])
        return self._spawn(
            name, shapeform_cmd("agent", str(self.path), *self.args, "--id", str(agent), *bus)
        )

    def __enter__(self) -> Run:
        self.start_router()
        session_cm = open_session(BusConfig(mode="client", connect=(self.endpoint,)), retry_s=10.0)
        self.session = session_cm.__enter__()
        self._stack.append(session_cm)
        self.obs = Observer(self.session, self.sc, fleet=self.fleet).__enter__()
        self._stack.append(self.obs)
        self.tap = CommandTap(self.session, self.sc, self.fleet)
        self.start("coordinator")
        for i in range(1, self.sc.n + 1):
            self.start(f"agent-{i}")
        return self

    def __exit__(self, *_exc: object) -> None:
        for child in [*self.children.values(), *self.retired]:
            child.close()
        for cm in reversed(self._stack):
            try:
                cm.__exit__(None, None, None)
            except Exception:  # a session closing after its router died: nothing to keep
                pass

    def signal(self, name: str, signum: int) -> None:
        self.children[name].proc.send_signal(signum)

    def wait_tick(self, tick: int, *, timeout: float = 60.0) -> None:
        wait_until(
            lambda: (self.obs.common_tick() or -1) >= tick,
            timeout=timeout,
            interval=0.01,
            what=f"tick {tick}",
        )

    def wait_done(self, *, timeout: float) -> dict[str, int | None]:
        fleet = [c for n, c in self.children.items() if n != "router"]
        wait_until(
            lambda: all(c.proc.poll() is not None for c in fleet),
            timeout=timeout,
            interval=0.05,
            what="the fleet to finish",
        )
        return {n: c.proc.poll() for n, c in self.children.items() if n != "router"}

    def final_shape_error(self) -> float:
        newest = [self.obs.newest_state(a) for a in range(1, self.sc.n + 1)]
        z = np.array([[s.x, s.y] for s in newest if s is not None])
        return float(shape_error(z, self.sc.graph.edges, self.sc.shape_sq)[0])


@dataclass
class Trial:
    fault: str
    victim: str
    hold_s: float | None = None
    hold_ticks: int | None = None
    resume_s: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _affected(run: Run, victim: str) -> list[int]:
    if victim.startswith("agent-"):
        return [j + 1 for j in run.sc.graph.tri_neighbours(int(victim.split("-")[1]) - 1)]
    return list(range(1, run.sc.n + 1))


def _wait_first(
    run: Run, t: float, agents: list[int], *, hold: bool, timeout: float, needle: str = ""
) -> list[tuple[float, Command]]:
    found: dict[int, tuple[float, Command]] = {}

    def done() -> bool:
        for a in agents:
            if a not in found:
                hit = run.tap.first(t, a, hold=hold, needle=needle)
                if hit is not None:
                    found[a] = hit
        return len(found) == len(agents)

    wait_until(
        done,
        timeout=timeout,
        interval=0.005,
        what=f"{'HOLD' if hold else 'running'} commands of {agents}",
    )
    return [found[a] for a in agents]


def stop_drift(run: Run, before: State, *, timeout: float = 10.0) -> dict[str, float]:
    """How far a stopped agent's vehicle moved over the stop: from its last State before
    SIGCONT to its first one after, against the most its last command may move it
    (``stale_ticks + 1`` ticks at its last velocity; after that the command is stale)."""
    agent = before.agent
    wait_until(
        lambda: (s := run.obs.newest_state(agent)) is not None and s.tick > before.tick,
        timeout=timeout,
        interval=0.005,
        what=f"agent-{agent}'s State after SIGCONT",
    )
    with run.obs._lock:  # the Observer's samples: (tick, agent) -> (x, y)
        tick = min(k for (k, a) in run.obs._pos if a == agent and k > before.tick)
        first = run.obs._pos[(tick, agent)]
    drift = math.hypot(first[0] - before.x, first[1] - before.y)
    speed = math.hypot(before.vx, before.vy)
    bound = speed * (run.sc.bus.stale_ticks + 1) * run.sc.control.dt + 1e-9
    return {"drift_m": drift, "drift_bound_m": bound}


def trial(
    run: Run, fault: str, rng: random.Random, *, pause_s: tuple[float, float] = (0.4, 1.2)
) -> Trial:
    """Inject ``fault`` once now, measure it, and leave the run running again."""
    kind, signum, recovery = FAULTS[fault]
    victim = f"agent-{rng.randint(1, run.sc.n)}" if kind == "agent" else kind
    out = Trial(fault, victim)
    agents = _affected(run, victim)
    t_sig = time.monotonic()
    run.signal(victim, signum)
    if kind == "router":
        run.children["router"].proc.wait(timeout=10)
        time.sleep(rng.uniform(*pause_s))  # the outage (the fault itself), not a wait for an event
        t_back = time.monotonic()
        run.start_router()
        hits = _wait_first(run, t_back, agents, hold=False, timeout=60)
        out.resume_s = max(r for r, _ in hits) - t_back
        out.extra["reconnect_s"] = out.resume_s
        return out
    needle = (
        victim if kind == "agent" else "gains"
    )  # "stale state from agent-2 ...", "no gains for 3 ticks"
    hits = _wait_first(run, t_sig, agents, hold=True, timeout=20, needle=needle)
    out.hold_s = max(r for r, _ in hits) - t_sig
    if kind == "agent":
        last = run.obs.newest_state(int(victim.split("-")[1]))
        out.hold_ticks = max(c.tick for _, c in hits) - (last.tick if last else 0)
        # a neighbour late under load skips ticks, so its first HOLD may come after tick last+3;
        # what must never happen is a running Command for tick >= last+3 (stale_ticks)
        floor = (last.tick if last else 0) + run.sc.bus.stale_ticks
        out.extra["running_after_stale"] = sum(
            1 for a in agents for _, c in run.tap.after(t_sig, a) if not c.hold and c.tick >= floor
        )
    if signum == signal.SIGKILL:
        run.children[victim].proc.wait(timeout=10)
    else:
        time.sleep(
            max(0.0, rng.uniform(*pause_s) - (time.monotonic() - t_sig))
        )  # the stop lasts this long
    t_back = time.monotonic()
    if recovery == "restart":
        run.start(victim)
    else:
        before = run.obs.newest_state(int(victim.split("-")[1])) if kind == "agent" else None
        run.signal(victim, signal.SIGCONT)
        if before is not None:
            out.extra.update(stop_drift(run, before))
    hits = _wait_first(run, t_back, agents, hold=False, timeout=60)
    out.resume_s = max(r for r, _ in hits) - t_back
    return out


def _recover(run: Run) -> None:
    """After a failed trial: SIGCONT everything stopped, start whatever is dead, so the run
    goes on."""
    for name, child in list(run.children.items()):
        if child.proc.poll() is None:
            child.proc.send_signal(signal.SIGCONT)
        elif name == "router":
            run.start_router()


def run_fault(
    scenario_path: Path,
    args: tuple[str, ...],
    fault: str,
    *,
    trials: int,
    rng: random.Random,
    window: tuple[float, float],
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """One run with ``trials`` injections of ``fault`` at random moments within ``window`` (s)."""
    sc = load_scenario(scenario_path, overrides=overrides_of(args))
    with Run(scenario_path, args, fleet=f"rel-{rng.randrange(10**6)}") as run:
        run.wait_tick(5)
        t0 = time.monotonic()
        results: list[Trial] = []
        for k in range(trials):
            slot = window[0] + (window[1] - window[0]) * (k + rng.random()) / trials
            time.sleep(max(0.0, slot - (time.monotonic() - t0)))  # random timing of the fault
            try:
                results.append(trial(run, fault, rng))
            except TimeoutError as exc:  # reported as a failed trial, never dropped
                results.append(Trial(fault, "?", extra={"error": str(exc)[:300]}))
                _recover(run)
            log(f"  {fault}: {results[-1]}")
        codes = run.wait_done(timeout=sc.control.duration * 3 + 60)
        err = run.final_shape_error()
        return {
            "trials": results,
            "codes": codes,
            "shape_error": err,
            "converged": err < 1e-3,
            "stale_applied": run.tap.stale_applied(),
        }
