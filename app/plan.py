"""What one ``up`` run starts, decided before any process runs (DESIGN.md §2).

:class:`UpOptions` is what a run is asked for (``shapeform up``'s flags and ``sf.up``'s
keywords are two spellings of it); :func:`plan_up` turns it into an :class:`UpPlan`: the
scenario, the fleet, the run directory, the router's endpoint and one :class:`ChildSpec`
per process (router, coordinator, agents, and the recorder, view, localizer and bridge when
asked for), with the credentials and certificates of ``secure``/``tls`` made in the run
directory. Every child gets the same scenario file and the same overrides as flags, so the
same scenario hash; bad options raise a ShapeformError naming the flag, before anything
starts.
"""

from __future__ import annotations

import dataclasses
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapeform.agent.mavlink_vehicle import LOCKSTEP_REFUSAL
from shapeform.app.launcher import PHASE_RECORDER, PHASE_ROUTER, PHASE_SERVICE, ChildSpec
from shapeform.app.secure import LAUNCHER_USER, SecureRun, prepare_secure
from shapeform.app.tls import TlsRun, prepare_tls, tls_endpoint
from shapeform.bridge.errors import BridgeConfigError
from shapeform.bridge.process import READY_LINE as BRIDGE_READY
from shapeform.bridge.process import bridge_config_for
from shapeform.protocols.keys import group_name, validate_fleet
from shapeform.runtime.config import ENV_VARS
from shapeform.scenario import Scenario, load_scenario
from shapeform.viewer.endpoint import parse_endpoint

from shapeform.errors import UsageError

__all__ = [
    "OVERRIDE_FLAGS",
    "UpOptions",
    "UpPlan",
    "plan_up",
    "override_argv",
    "agent_groups",
    "fleet_specs",
    "bridge_specs",
    "free_endpoint",
    "default_run_dir",
]

#: Scenario overrides and the flag that gives each to a child.
OVERRIDE_FLAGS = (
    ("scale", "--scale"),
    ("normalize", "--normalize"),
    ("duration", "--duration"),
    ("rate_hz", "--rate-hz"),
    ("gain", "--gain"),
    ("max_speed", "--max-speed"),
    ("mode", "--mode"),
    ("coordination", "--coordination"),
)


@dataclass(frozen=True, kw_only=True)
class UpOptions:
    """One ``up`` run as asked for: ``shapeform up``'s flags, ``sf.up``'s keywords.

    ``scenario`` is the file every child loads, ``overrides`` the scenario changes
    (``load_scenario``'s form: ``{"scale": {"final": 0.3}, "mode": "realtime"}``) that reach
    each child as flags. Times are seconds; ``timeout`` None: 60 + 5 x duration (+ the
    vehicles' ``ready_timeout``).
    """

    scenario: Path
    overrides: Mapping[str, Any] = field(default_factory=dict)
    fleet: str | None = None  # None: the scenario's name
    run_dir: Path | None = None  # None: runs/<timestamp>
    router: str | None = None  # the router's listen endpoint; None: a free loopback port
    timeout: float | None = None
    restart: bool = False  # start a child again when it fails (at most RESTART_LIMIT times)
    grace: float = 5.0  # s between SIGTERM and SIGKILL
    record: Path | None = None  # also run the recorder into this MCAP file
    foxglove: str | None = None  # also run the live view on this [HOST:]PORT
    mavlink: str | None = None  # also run the bridge to autopilots at this pymavlink URL
    agents_per_process: int = 1
    arm_and_fly: bool = False  # never the default: the bridge arms and takes off first
    secure: bool = False  # router with user/password auth and an ACL
    tls: bool = False  # TLS links with a CA and router certificate made for this run


@dataclass(frozen=True)
class UpPlan:
    """What one ``up`` run starts (:func:`plan_up`)."""

    scenario: Scenario
    fleet: str
    run_dir: Path
    endpoint: str
    specs: tuple[ChildSpec, ...]
    secure: SecureRun | None
    tls: TlsRun | None
    timeout: float  # s until the run is given up
    grace: float  # s between SIGTERM and SIGKILL
    restart: bool  # restart failed children
    record: Path | None
    with_bridge: bool

    @property
    def mode(self) -> str:
        """The tick mode, "lockstep" or "realtime" (an override of the scenario's)."""
        return self.scenario.bus.mode


def free_endpoint() -> str:
    """``tcp/127.0.0.1:<port>`` with a port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def default_run_dir() -> Path:
    """``runs/<timestamp>`` below the working directory."""
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def override_argv(overrides: Mapping[str, Any]) -> tuple[str, ...]:
    """The flags that give ``overrides`` to a child (the inverse of the CLI's
    ``overrides_from_args``): the child's scenario hash is the launcher's."""
    out: list[str] = []
    for attr, flag in OVERRIDE_FLAGS:
        value = overrides.get(attr)
        if isinstance(value, dict):  # scale = { final = x }
            value = f"final={float(value['final'])!r}"
        if value is not None:
            out += [flag, repr(value) if isinstance(value, float) else str(value)]
    return tuple(out)


def agent_groups(n: int, per_process: int) -> list[tuple[int, ...]]:
    """Agents ``1..n`` in ``ceil(n / per_process)`` processes of consecutive ids (the last
    may hold fewer)."""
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
    if scenario.control.coordination == "coordinator":  # consensus: no coordinator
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


def bridge_specs(
    scenario: Scenario,
    scenario_args: tuple[str, ...],
    *,
    url: str | None,
    bus_args: tuple[str, ...],
    env: dict[str, str],
    tlog: Path | None,
    arm_and_fly: bool = False,
) -> list[ChildSpec]:
    """The bridge child: none unless ``url`` or mavlink vehicles. Raises BridgeConfigError
    for mavlink vehicles in lockstep or a fleet without a link (before any process starts)."""
    mavlink_vehicles = scenario.vehicle.model == "mavlink"
    if url is None and not mavlink_vehicles:
        return []
    if mavlink_vehicles and scenario.bus.mode == "lockstep":
        raise BridgeConfigError(LOCKSTEP_REFUSAL)
    bridge_config_for(scenario, url=url)  # the same errors the child would print
    args = ["bridge", *scenario_args, *bus_args]
    args += ["--mavlink", url] if url is not None else []
    args += ["--tlog", str(tlog)] if tlog is not None else []
    args += ["--arm-and-fly"] if arm_and_fly else []
    ready = f"^{BRIDGE_READY}"
    spec = ChildSpec(
        "bridge", tuple(args), phase=PHASE_SERVICE, env=env, ready=ready, user="bridge"
    )
    return [spec]


def _service(
    name: str,
    args: tuple[str, ...],
    *,
    ready: str,
    phase: int,
    user: str,
    secure: SecureRun | None,
) -> ChildSpec:
    env = {} if secure is None else secure.child_env(user)
    return ChildSpec(name, args, phase=phase, ready=ready, user=user, env=env)


def _services(
    options: UpOptions, scenario: Scenario, scenario_args: tuple[str, ...], bus: tuple[str, ...],
    secure: SecureRun | None,
) -> list[ChildSpec]:  # fmt: skip
    """The recorder, the live view and the localizer, as asked for."""
    specs = []
    if options.record is not None:
        try:  # as the run directory: created, so that the recorder finds it
            Path(options.record).parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--record {options.record}: {exc.strerror}") from None
        args = ("record", *scenario_args, "--out", str(options.record), *bus)
        specs.append(_service("recorder", args, ready=r"^recording ", phase=PHASE_RECORDER,
                              user="recorder", secure=secure))  # fmt: skip
    if options.foxglove is not None:  # read only; up before the fleet ticks (it sees tick 0)
        parse_endpoint(options.foxglove)  # a bad [HOST:]PORT is exit 2 before anything starts
        args = ("view", *scenario_args, "--foxglove", options.foxglove, *bus)
        specs.append(_service("view", args, ready=r"^view of ", phase=PHASE_SERVICE,
                              user=LAUNCHER_USER, secure=secure))  # fmt: skip
    if scenario.target is not None:  # the localizer fuses the agents' bearings
        args = ("localizer", *scenario_args, *bus)
        specs.append(_service("localizer", args, ready=r"^localizer ready", phase=PHASE_SERVICE,
                              user="localizer", secure=secure))  # fmt: skip
    return specs


def _with_tls(spec: ChildSpec, tls: TlsRun) -> ChildSpec:
    """The router listens with the run's certificate; every client trusts the run's CA."""
    if spec.phase == PHASE_ROUTER:
        return dataclasses.replace(spec, args=(*spec.args, "--config", str(tls.router_config)))
    return dataclasses.replace(
        spec, env={**spec.env, ENV_VARS["config_file"]: str(tls.client_config)}
    )


def _check(options: UpOptions, scenario: Scenario) -> None:
    agent_groups(scenario.n, options.agents_per_process)  # a bad K is exit 2 at once
    if options.secure and options.agents_per_process > 1:
        raise UsageError(
            "--agents-per-process > 1 cannot be combined with --secure: the agents of one "
            "process share one session, so one bus user, but the ACL gives each agent's user "
            "only its own keys"
        )


def plan_up(options: UpOptions) -> UpPlan:
    """The children of a run; creates the run directory (with the credentials and
    certificates of ``secure``/``tls``). Raises a ShapeformError naming the flag."""
    scenario = load_scenario(options.scenario, overrides=dict(options.overrides))
    fleet = validate_fleet(options.fleet or scenario.name)
    _check(options, scenario)
    run_dir = options.run_dir or default_run_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    endpoint = options.router or free_endpoint()
    tls = prepare_tls(run_dir) if options.tls else None
    endpoint = endpoint if tls is None else tls_endpoint(endpoint)
    secure = prepare_secure(run_dir, fleet=fleet, n_agents=scenario.n) if options.secure else None
    scenario_args = (str(options.scenario), *override_argv(options.overrides))
    bus = ("--connect", endpoint, "--fleet", fleet)
    specs = fleet_specs(scenario, scenario_args, endpoint=endpoint, fleet=fleet, secure=secure,
                        agents_per_process=options.agents_per_process)  # fmt: skip
    specs += _services(options, scenario, scenario_args, bus, secure)
    bridge = bridge_specs(  # with mavlink, or for [vehicle] model = "mavlink"
        scenario, scenario_args, url=options.mavlink, bus_args=bus,
        tlog=run_dir / "bridge.tlog", env={} if secure is None else secure.child_env("bridge"),
        arm_and_fly=options.arm_and_fly,
    )  # fmt: skip
    if options.arm_and_fly and not bridge:
        raise UsageError(
            '--arm-and-fly needs the bridge: give --mavlink URL or [vehicle] model = "mavlink"'
        )
    specs += bridge
    if tls is not None:
        specs = [_with_tls(s, tls) for s in specs]
    timeout = options.timeout or 60.0 + 5.0 * scenario.control.duration + (
        scenario.mavlink.ready_timeout if scenario.vehicle.model == "mavlink" else 0.0
    )
    return UpPlan(
        scenario=scenario, fleet=fleet, run_dir=run_dir, endpoint=endpoint, specs=tuple(specs),
        secure=secure, tls=tls, timeout=timeout, grace=options.grace, restart=options.restart,
        record=options.record, with_bridge=bool(bridge),
    )  # fmt: skip
