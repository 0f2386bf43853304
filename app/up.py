"""``up``: run a planned fleet to its end and report what was observed (DESIGN.md §2).

The router starts first, then the launcher's own bus client (:class:`app.observer.Observer`:
it observes every State), then every other child, phase by phase. :func:`wait_up` waits
until the coordinator and the agents are done (restarting failed children when asked);
:func:`up_results` computes the same metrics as ``simulate`` from what was observed and
writes ``metrics.json`` and ``trajectory.json`` into the run directory. With MAVLink
vehicles the metrics add ``vehicles``, ``vehicles_lost`` and ``vehicle_problems``
(``app.flights``). :func:`run_up` is all of it: the CLI and the API call it or its parts.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TextIO

from shapeform.app.flights import VEHICLE_EXIT_CODE, vehicle_problems
from shapeform.app.launcher import PHASE_ROUTER, RESTART_LIMIT, Launcher
from shapeform.app.observer import Observer
from shapeform.app.plan import UpOptions, UpPlan, plan_up
from shapeform.app.progress import Progress
from shapeform.app.secure import LAUNCHER_USER, SecureRun
from shapeform.app.terminal import TerminalWriter
from shapeform.app.tls import TlsRun
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import StopFlag
from shapeform.runtime.security import read_password
from shapeform.scenario import Scenario
from shapeform.scenario.law import law_for

__all__ = ["UpOutcome", "started", "wait_up", "up_results", "run_up", "exit_code_of"]


@dataclass(frozen=True)
class UpOutcome:
    """How a run ended: its metrics (the ``up --json`` object), why it stopped early (None:
    it did not), and the stop signal's name when one ended it."""

    plan: UpPlan
    metrics: dict[str, Any]
    problem: str | None
    signal: str | None

    @property
    def vehicle_problems(self) -> list[str]:
        return list(self.metrics.get("vehicle_problems") or [])


def _observer_bus(endpoint: str, secure: SecureRun | None, tls: TlsRun | None = None) -> BusConfig:
    ca = None if tls is None else str(tls.ca)
    if secure is None:
        return BusConfig(mode="client", connect=(endpoint,), tls_root_ca=ca)
    password = read_password(secure.password_file(LAUNCHER_USER), user=LAUNCHER_USER)
    return BusConfig(
        mode="client", connect=(endpoint,), user=LAUNCHER_USER, password=password, tls_root_ca=ca
    )


@contextmanager
def started(plan: UpPlan, launcher: Launcher, *, stop: StopFlag) -> Iterator[Observer]:
    """The router, then the launcher's own bus session and its :class:`Observer`, then every
    other child; the observer and the session close at the end of the block (the launcher
    stops the children)."""
    launcher.start_all([s for s in plan.specs if s.phase == PHASE_ROUTER], stop=stop)
    with (
        open_session(_observer_bus(plan.endpoint, plan.secure, plan.tls), retry_s=10.0) as session,
        Observer(session, plan.scenario, fleet=plan.fleet) as observer,
    ):
        launcher.start_all([s for s in plan.specs if s.phase > PHASE_ROUTER], stop=stop)
        yield observer


def _wait_run(
    launcher: Launcher, observer: Observer, progress: Progress, *, timeout: float, restart: bool
) -> str | None:
    """Until the coordinator and agents are done; returns why it stopped early, or None."""
    deadline = time.monotonic() + timeout
    while not launcher.finishers_done():
        if restart:
            launcher.restart_failed()
        failed = launcher.failed(restart_limit=RESTART_LIMIT if restart else None)
        if failed:
            return "; ".join(f"{name} exited with code {code}" for name, code in failed)
        if progress.stop.is_set():
            return f"interrupted ({progress.stop.reason})"
        if time.monotonic() > deadline:
            return f"timed out after {timeout:.0f} s"
        progress.show(observer.progress())
        progress.stop.wait(0.05 if restart else 0.2)  # a crashed child is started again sooner
    failed = launcher.failed()
    return "; ".join(f"{name} exited with code {code}" for name, code in failed) if failed else None


def _wait_final_estimate(
    observer: Observer, scenario: Scenario, *, stop: StopFlag, timeout: float = 5.0
) -> None:
    """Give the localizer a moment to publish the estimate of the last tick (bounded)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.is_set():
        tick = observer.estimate_tick()
        if tick is not None and tick >= scenario.ticks:
            return
        stop.wait(0.05)


def wait_up(plan: UpPlan, launcher: Launcher, observer: Observer, progress: Progress) -> str | None:
    """Until the coordinator and agents are done (and the localizer's last estimate is in);
    returns why the run stopped early, or None."""
    problem = _wait_run(launcher, observer, progress, timeout=plan.timeout, restart=plan.restart)
    if problem is None and plan.scenario.target is not None:
        _wait_final_estimate(observer, plan.scenario, stop=progress.stop)
    return problem


def _bridge_died(launcher: Launcher) -> str | None:
    """How the bridge died (an exit the launcher did not cause, not restarted), or None."""
    for name, code in launcher.failed():
        if name == "bridge":
            return f"exited with code {code} during the run"
    return None


def up_results(plan: UpPlan, observer: Observer, launcher: Launcher) -> dict[str, Any]:
    """The metrics of the observed run (written to ``metrics.json``, the observed samples to
    ``trajectory.json``), once every child was stopped."""
    scenario, run_dir = plan.scenario, plan.run_dir
    metrics = observer.metrics(law_for(scenario), integrator=f"distributed-{plan.mode}")
    metrics.update(
        scenario=scenario.name,
        scenario_hash=scenario.hash,
        mode=plan.mode,
        run_dir=str(run_dir),
        children=launcher.exit_codes(),
        child_restarts=dict(launcher.restarts),
        recording=None if plan.record is None else str(plan.record),
    )
    if plan.with_bridge:
        vehicles = observer.vehicles()
        metrics.update(
            vehicles=vehicles,
            vehicles_lost=[
                v["agent"] for v in vehicles if v.get("lost_at") is not None or v.get("lost")
            ],
            vehicle_problems=vehicle_problems(vehicles, bridge_died=_bridge_died(launcher)),
        )
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n", encoding="utf-8")
    (run_dir / "trajectory.json").write_text(
        json.dumps(observer.trajectory()) + "\n", encoding="utf-8"
    )
    return metrics


def run_up(options: UpOptions | UpPlan, *, terminal: TextIO) -> UpOutcome:
    """Plan (unless given a plan), start, wait for and stop one run; its outcome. The
    children's lines and the progress line go to ``terminal`` (never blocking on it).
    Raises a ShapeformError for bad options, a child that never got ready or a bus that
    never opened."""
    plan = options if isinstance(options, UpPlan) else plan_up(options)
    writer = TerminalWriter(terminal)
    progress = Progress(writer)
    launch = Launcher(plan.run_dir, out=writer, grace_s=plan.grace, before_line=progress.clear)
    with progress.signals(), launch as launcher:
        try:
            with started(plan, launcher, stop=progress.stop) as observer:
                problem = wait_up(plan, launcher, observer, progress)
                progress.clear()
                launcher.stop_all(above=PHASE_ROUTER)
        finally:
            progress.clear()
    metrics = up_results(plan, observer, launcher)
    stopped = progress.stop.reason if problem and progress.stop.is_set() else None
    return UpOutcome(plan, metrics, problem, stopped)


def exit_code_of(outcome: UpOutcome) -> int:
    """0 done; 130/143 a stop signal; 3 a vehicle problem (docs: exit codes); 1 otherwise."""
    if outcome.signal is not None:
        try:
            return 128 + int(signal.Signals[outcome.signal])
        except KeyError:
            return 1
    if outcome.vehicle_problems:
        return VEHICLE_EXIT_CODE
    return 1 if outcome.problem else 0
