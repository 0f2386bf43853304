"""``shapeform up SCENARIO``: the router, the coordinator and n agents on localhost (DESIGN.md §2).

Every child gets the same scenario file and overrides (so the same scenario hash), the
same fleet and the router's endpoint (a free loopback port unless ``--router``). The
launcher is itself a bus client: it observes every State and, at the end, prints the same
metrics as ``simulate`` computed from what it observed (``--json``: one JSON object).
The run directory (default ``runs/<timestamp>``) holds each child's log, the merged log,
``metrics.json`` and ``trajectory.json`` (the observed samples).

With MAVLink vehicles the metrics add ``vehicles`` and ``vehicles_lost``
(``shapeform.flights``): a run in which a vehicle was lost or never flew the setpoints, or
whose bridge died, exits with ``VEHICLE_EXIT_CODE`` (3) and says which vehicle and why
first. ``--arm-and-fly`` is passed to the bridge; it is never the default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shapeform.commands.agent import group_name
from shapeform.commands.bridge import bridge_specs
from shapeform.commands.common import fleet_from_args
from shapeform.commands.scenario_args import add_scenario_args, fail, scenario_from_args
from shapeform.errors import ShapeformError, UsageError
from shapeform.flights import VEHICLE_EXIT_CODE, vehicle_problems
from shapeform.launcher import (
    PHASE_RECORDER,
    PHASE_ROUTER,
    PHASE_SERVICE,
    RESTART_LIMIT,
    ChildSpec,
    Launcher,
)
from shapeform.observer import Observer
from shapeform.progress import Progress
from shapeform.report import format_metrics
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import ENV_VARS, BusConfig
from shapeform.runtime.lifecycle import StopFlag
from shapeform.runtime.security import read_password
from shapeform.scenario import Scenario
from shapeform.scenario.law import law_for
from shapeform.secure import LAUNCHER_USER, SecureRun, prepare_secure
from shapeform.terminal import TerminalWriter
from shapeform.tls import TlsRun, prepare_tls, tls_endpoint
from shapeform.viewer.endpoint import parse_endpoint

__all__ = [
    "register",
    "run",
    "scenario_argv",
    "override_argv",
    "agent_groups",
    "fleet_specs",
    "view_spec",
    "free_endpoint",
    "UpPlan",
    "plan_up",
    "default_run_dir",
    "started",
    "wait_up",
    "up_results",
]

_OVERRIDE_FLAGS = (
    ("scale", "--scale"),
    ("normalize", "--normalize"),
    ("duration", "--duration"),
    ("rate_hz", "--rate-hz"),
    ("gain", "--gain"),
    ("max_speed", "--max-speed"),
    ("mode", "--mode"),
    ("coordination", "--coordination"),
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "up", help="run router, coordinator and agents as separate processes on localhost"
    )
    add_scenario_args(p, mode=True)
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    p.add_argument(
        "--secure", action="store_true", help="router with user/password auth and an ACL"
    )
    p.add_argument(
        "--tls",
        action="store_true",
        help="TLS links: a CA and router certificate made for this run (RUN_DIR/tls, "
        "needs openssl)",
    )
    p.add_argument("--fleet", help="key space shapeform/<fleet>/... (default: the scenario name)")
    p.add_argument(
        "--run-dir", dest="run_dir", type=Path, help="logs and results (default runs/<timestamp>)"
    )
    p.add_argument(
        "--router",
        metavar="ENDPOINT",
        help="router listen endpoint (default: a free loopback port)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        help="give up after this many seconds (default 60 + 5 x duration, "
        "+ [mavlink] ready_timeout with mavlink vehicles)",
    )
    p.add_argument(
        "--restart",
        choices=("no", "on-failure"),
        default="no",
        help="on-failure: start a child again when it exits non-zero or dies of a signal "
        "the launcher did not send (at most 5 times each; default no)",
    )
    p.add_argument(
        "--grace", type=float, default=5.0, help="seconds between SIGTERM and SIGKILL (default 5)"
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="RUN.mcap",
        help="also run the recorder: every bus sample into this MCAP file",
    )
    p.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        help="also run the live Foxglove view (shapeform view) serving this WebSocket "
        "endpoint (HOST defaults to 127.0.0.1)",
    )
    p.add_argument(
        "--mavlink",
        metavar="URL",
        help="also run the bridge to autopilots at this pymavlink URL (tlog in the run dir)",
    )
    p.add_argument(
        "--agents-per-process",
        dest="agents_per_process",
        type=int,
        default=1,
        metavar="K",
        help="host K agents in each agent process, on one Zenoh session (agents 1..K, K+1..2K, "
        "...; default 1: one process per agent, as deployed)",
    )
    p.add_argument(
        "--arm-and-fly",
        dest="arm_and_fly",
        action="store_true",
        help="the bridge sets GUIDED/OFFBOARD, arms and takes off to [mavlink] altitude "
        'first (never by default; needs --mavlink or [vehicle] model = "mavlink")',
    )
    p.set_defaults(func=run)


def free_endpoint() -> str:
    """``tcp/127.0.0.1:<port>`` with a port that was free a moment ago."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def scenario_argv(args: argparse.Namespace) -> tuple[str, ...]:
    """The scenario path and the overrides exactly as given, for every child alike."""
    out = [str(args.scenario)]
    for attr, flag in _OVERRIDE_FLAGS:
        value = getattr(args, attr, None)
        if value is not None:
            out += [flag, repr(value) if isinstance(value, float) else str(value)]
    return tuple(out)


def override_argv(overrides: dict[str, Any]) -> tuple[str, ...]:
    """The flags that give ``overrides`` (a Scenario's ``overrides``) to a child, inverse
    of ``scenario_args.overrides_from_args``: the child's scenario hash is the same."""
    out: list[str] = []
    for attr, flag in _OVERRIDE_FLAGS:
        value = overrides.get(attr)
        if isinstance(value, dict):  # scale = { final = x }
            value = f"final={float(value['final'])!r}"
        if value is not None:
            out += [flag, repr(value) if isinstance(value, float) else str(value)]
    return tuple(out)


def agent_groups(n: int, per_process: int) -> list[tuple[int, ...]]:
    """Agents ``1..n`` in ``ceil(n / per_process)`` processes of consecutive ids
    (``--agents-per-process``; the last may hold fewer)."""
    if isinstance(per_process, bool) or not isinstance(per_process, int) or per_process < 1:
        raise UsageError(f"--agents-per-process must be an integer >= 1, found {per_process!r}")
    return [tuple(range(i, min(i + per_process, n + 1))) for i in range(1, n + 1, per_process)]


def fleet_specs(
    scenario: Scenario,
    scenario_args: tuple[str, ...],
    *,
    endpoint: str,
    fleet: str,
    secure: SecureRun | None,
    agents_per_process: int = 1,
) -> list[ChildSpec]:
    """Router, coordinator (not in consensus mode) and one agent process per id, or per
    ``agents_per_process`` ids (:func:`agent_groups`); other processes join by appending a
    spec."""
    bus = ("--connect", endpoint, "--fleet", fleet)

    def env(user: str) -> dict[str, str]:
        return {} if secure is None else secure.child_env(user)

    router_args = ("router", "--listen", endpoint, *(secure.router_args() if secure else ()))
    specs = [ChildSpec("router", router_args, phase=PHASE_ROUTER, ready=r"^router listening on ")]
    if scenario.control.coordination == "coordinator":  # consensus: no coordinator (issue 17)
        specs.append(
            ChildSpec(
                "coordinator",
                ("coordinator", *scenario_args, *bus),
                env=env("coordinator"),
                finishes=True,
                user="coordinator",
            )
        )
    for group in agent_groups(scenario.n, agents_per_process):
        name = group_name(group)  # agent-3, or agents-1-3: the log file and the prefix
        ids = str(group[0]) if len(group) == 1 else f"{group[0]}-{group[-1]}"
        specs.append(
            ChildSpec(
                name,
                ("agent", *scenario_args, "--id", ids, *bus),
                env=env(name),
                finishes=True,
                user=name,
            )
        )
    return specs


def view_spec(
    args: argparse.Namespace, *, endpoint: str, fleet: str, secure: SecureRun | None
) -> ChildSpec:
    """The live view (``shapeform view``) as one more child: up before the fleet ticks (it
    sees tick 0), read only (with ``--secure`` it logs in as the launcher's reader)."""
    parse_endpoint(args.foxglove)  # a bad [HOST:]PORT is exit 2 before anything starts
    return ChildSpec(
        "view",
        (
            "view", *scenario_argv(args), "--foxglove", args.foxglove,
            "--connect", endpoint, "--fleet", fleet,
        ),
        phase=PHASE_SERVICE,
        ready=r"^view of ",
        user=LAUNCHER_USER,
        env={} if secure is None else secure.child_env(LAUNCHER_USER),
    )  # fmt: skip


def _observer_bus(endpoint: str, secure: SecureRun | None, tls: TlsRun | None = None) -> BusConfig:
    ca = None if tls is None else str(tls.ca)
    if secure is None:
        return BusConfig(mode="client", connect=(endpoint,), tls_root_ca=ca)
    password = read_password(secure.password_file(LAUNCHER_USER), user=LAUNCHER_USER)
    return BusConfig(
        mode="client", connect=(endpoint,), user=LAUNCHER_USER, password=password, tls_root_ca=ca
    )


def _with_tls(spec: ChildSpec, tls: TlsRun) -> ChildSpec:
    """The router listens with the run's certificate; every client trusts the run's CA."""
    if spec.phase == PHASE_ROUTER:
        return dataclasses.replace(spec, args=(*spec.args, "--config", str(tls.router_config)))
    return dataclasses.replace(
        spec, env={**spec.env, ENV_VARS["config_file"]: str(tls.client_config)}
    )


def _wait_run(
    launcher: Launcher,
    observer: Observer,
    progress: Progress,
    *,
    timeout: float,
    restart: bool = False,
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
    observer: Observer, scenario: Scenario, *, stop: Any, timeout: float = 5.0
) -> None:
    """Give the localizer a moment to publish the estimate of the last tick (bounded)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.is_set():
        tick = observer.estimate_tick()
        if tick is not None and tick >= scenario.ticks:
            return
        stop.wait(0.05)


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


def _signal_exit_code(reason: str | None) -> int:
    """128 + the signal number for "SIGINT"/"SIGTERM" (130/143), else 1."""
    try:
        return 128 + int(signal.Signals[reason or ""])
    except KeyError:
        return 1


@dataclass(frozen=True)
class UpPlan:
    """What one ``up`` run starts, decided from its arguments before any process runs
    (:func:`plan_up`; DESIGN.md §2: the processes and the bus)."""

    scenario: Scenario
    fleet: str
    run_dir: Path
    endpoint: str
    specs: tuple[ChildSpec, ...]
    secure: SecureRun | None
    tls: TlsRun | None
    timeout: float  # s until the run is given up
    grace: float  # s between SIGTERM and SIGKILL
    restart: bool  # --restart on-failure
    record: Path | None
    with_bridge: bool

    @property
    def mode(self) -> str:
        """The tick mode, "lockstep" or "realtime" (``--mode`` enters the scenario)."""
        return self.scenario.bus.mode


def default_run_dir() -> Path:
    """``runs/<timestamp>`` below the working directory."""
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def plan_up(args: argparse.Namespace) -> UpPlan:
    """The children of a run from ``up``'s arguments; creates the run directory (with the
    credentials and certificates of ``--secure``/``--tls``). Raises a ShapeformError that
    names the file, key or flag."""
    scenario = scenario_from_args(args)
    fleet = fleet_from_args(args, scenario_name=scenario.name)
    per_process = args.agents_per_process
    agent_groups(scenario.n, per_process)  # a bad K is exit 2 before anything starts
    if args.secure and per_process > 1:
        raise UsageError(
            "--agents-per-process > 1 cannot be combined with --secure: the agents of one "
            "process share one session, so one bus user, but the ACL gives each agent's user "
            "only its own keys"
        )
    run_dir = args.run_dir or default_run_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    endpoint = args.router or free_endpoint()
    tls = prepare_tls(run_dir) if args.tls else None
    endpoint = endpoint if tls is None else tls_endpoint(endpoint)
    secure = prepare_secure(run_dir, fleet=fleet, n_agents=scenario.n) if args.secure else None
    specs = fleet_specs(
        scenario,
        scenario_argv(args),
        endpoint=endpoint,
        fleet=fleet,
        secure=secure,
        agents_per_process=per_process,
    )
    if args.record is not None:
        try:  # as the run directory: created, so that the recorder finds it
            Path(args.record).parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--record {args.record}: {exc.strerror}") from None
        specs.append(
            ChildSpec(
                "recorder",
                (
                    "record",
                    *scenario_argv(args),
                    "--out",
                    str(args.record),
                    "--connect",
                    endpoint,
                    "--fleet",
                    fleet,
                ),
                phase=PHASE_RECORDER,
                ready=r"^recording ",
                user="recorder",
                env={} if secure is None else secure.child_env("recorder"),
            )
        )
    if getattr(args, "foxglove", None) is not None:  # the live view, read only
        specs.append(view_spec(args, endpoint=endpoint, fleet=fleet, secure=secure))
    if scenario.target is not None:  # the localizer fuses the agents' bearings
        specs.append(
            ChildSpec(
                "localizer",
                ("localizer", *scenario_argv(args), "--connect", endpoint, "--fleet", fleet),
                phase=PHASE_SERVICE,
                ready=r"^localizer ready",
                user="localizer",
                env={} if secure is None else secure.child_env("localizer"),
            )
        )
    bridge = bridge_specs(  # with --mavlink, or for [vehicle] model = "mavlink"
        scenario,
        scenario_argv(args),
        url=args.mavlink,
        mode=args.mode or scenario.bus.mode,
        bus_args=("--connect", endpoint, "--fleet", fleet),
        tlog=run_dir / "bridge.tlog",
        env={} if secure is None else secure.child_env("bridge"),
        arm_and_fly=args.arm_and_fly,
    )
    if args.arm_and_fly and not bridge:
        raise UsageError(
            '--arm-and-fly needs the bridge: give --mavlink URL or [vehicle] model = "mavlink"'
        )
    specs += bridge
    if tls is not None:
        specs = [_with_tls(s, tls) for s in specs]
    timeout = args.timeout or 60.0 + 5.0 * scenario.control.duration + (
        scenario.mavlink.ready_timeout if scenario.vehicle.model == "mavlink" else 0.0
    )
    return UpPlan(
        scenario=scenario,
        fleet=fleet,
        run_dir=run_dir,
        endpoint=endpoint,
        specs=tuple(specs),
        secure=secure,
        tls=tls,
        timeout=timeout,
        grace=args.grace,
        restart=args.restart == "on-failure",
        record=args.record,
        with_bridge=bool(bridge),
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


def wait_up(plan: UpPlan, launcher: Launcher, observer: Observer, progress: Progress) -> str | None:
    """Until the coordinator and agents are done (and the localizer's last estimate is in);
    returns why the run stopped early, or None."""
    problem = _wait_run(launcher, observer, progress, timeout=plan.timeout, restart=plan.restart)
    if problem is None and plan.scenario.target is not None:
        _wait_final_estimate(observer, plan.scenario, stop=progress.stop)
    return problem


def run(args: argparse.Namespace) -> int:
    plan = plan_up(args)
    run_dir, scenario = plan.run_dir, plan.scenario
    terminal = TerminalWriter(sys.stderr)  # the progress line and the children's lines
    progress = Progress(terminal)
    with (
        progress.signals(),
        Launcher(run_dir, out=terminal, grace_s=plan.grace, before_line=progress.clear) as launcher,
    ):
        try:
            with started(plan, launcher, stop=progress.stop) as observer:
                problem = wait_up(plan, launcher, observer, progress)
                progress.clear()
                launcher.stop_all(above=PHASE_ROUTER)
        except ShapeformError as exc:  # a child that never got ready, a bus that never opened
            progress.clear()
            return fail(str(exc), exc=exc)
    metrics = up_results(plan, observer, launcher)
    vehicle_trouble = metrics.get("vehicle_problems") or []
    for line in vehicle_trouble:  # first, and on stderr too with --json
        print(
            f"shapeform up: VEHICLE PROBLEM: {line}", file=sys.stderr if args.json else sys.stdout
        )
    if problem:
        print(f"shapeform up: {problem} (logs in {run_dir})", file=sys.stderr)
    print(
        json.dumps(metrics)
        if args.json
        else format_metrics(metrics, title=f"up {scenario.name} ({metrics['mode']})")
    )
    if problem and progress.stop.is_set():
        return _signal_exit_code(progress.stop.reason)
    if vehicle_trouble:
        return VEHICLE_EXIT_CODE
    return 1 if problem else 0
