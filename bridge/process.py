"""``shapeform bridge``: the agents' commands to autopilots over MAVLink, as its own process.

DESIGN.md §2 ("bridge") and §3 ("MAVLink"). One loop thread runs ``BridgeRunner``: it
streams every agent's newest command as SET_POSITION_TARGET_LOCAL_NED (velocity only,
type_mask 3527, MAV_FRAME_LOCAL_NED, ``vz = 0`` but for an arm-and-fly climb) at
``setpoint_hz``, zero velocity when a
command is missing or older than ``stale_after`` (never silence), heartbeats at 1 Hz, and
reads telemetry back. :class:`BridgeProcess` is the bridge on the process skeleton
(``runtime.process.serve``): its bus side, ``bridge.bus.BridgeBus``, moves commands in and
setpoints, vehicle positions and Status out; it adds the MAVLink links, the tlog and the
loop. Presence: the liveliness token ``alive/bridge``. SIGTERM/SIGINT send one
zero-velocity setpoint to every vehicle, publish a last Status and close the links, the
tlog and the session.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from shapeform.bridge.bus import BridgeBus
from shapeform.bridge.config import BridgeConfig
from shapeform.bridge.core import BridgeCore
from shapeform.bridge.errors import BridgeConfigError
from shapeform.bridge.link import LinkSet, TlogWriter, check_urls
from shapeform.bridge.loopwatch import LoopWatch
from shapeform.bridge.runner import BridgeRunner
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import serve
from shapeform.scenario import Scenario

__all__ = ["READY_LINE", "BridgeProcessConfig", "BridgeProcess", "bridge_config_for", "main"]

#: Printed on stdout once the links are open, the session subscribed and present.
READY_LINE = "bridge ready"
_log = logging.getLogger(__name__)


def bridge_config_for(
    scenario: Scenario, *, url: str | None = None, **options: object
) -> BridgeConfig:
    """The BridgeConfig of a scenario: its ``[mavlink]`` table, ``max_speed`` from
    ``[control]``; ``url`` (``--mavlink``) beats the table's ``url`` and ``endpoints``.
    Raises ``bridge.link.LinkError`` (a BridgeConfigError) for a connection string that
    can never work, before anything opens."""
    cfg = BridgeConfig.from_table(
        scenario.mavlink,
        n_agents=scenario.n,
        max_speed=scenario.control.law.max_speed,
        url=url,
        **options,
    )
    check_urls(cfg.unique_endpoints)
    return cfg


@dataclass(frozen=True, kw_only=True)
class BridgeProcessConfig:
    """Everything the bridge process needs (built by the CLI, or by tests directly).

    ``clock`` is monotonic seconds (the core's clock: command ages, rates), ``wall_ns``
    ns since the Unix epoch (message headers, the tlog uses the wall clock itself).
    """

    scenario: Scenario
    bus: BusConfig
    fleet: str
    bridge: BridgeConfig
    arm_and_fly: bool = False
    tlog_path: Path | None = None
    status_period_s: float = 1.0
    connect_retry_s: float = 10.0
    clock: Callable[[], float] = time.monotonic
    wall_ns: Callable[[], int] = time.time_ns
    stop: StopFlag = field(default_factory=StopFlag)

    def __post_init__(self) -> None:
        if not (isinstance(self.status_period_s, int | float) and 0 < self.status_period_s < 1e9):
            raise BridgeConfigError(
                f"status_period_s must be a finite number > 0 s, found {self.status_period_s!r}"
            )
        expected = tuple(range(1, self.scenario.n + 1))
        if self.bridge.agents != expected:
            raise BridgeConfigError(
                f"the bridge drives agents {list(self.bridge.agents)}, but the scenario "
                f"{self.scenario.name!r} has agents {list(expected)}"
            )

    @property
    def clocks(self) -> Clocks:
        """``clock`` and ``wall_ns`` as the skeleton takes them."""
        return Clocks(self.clock, self.wall_ns)


def _describe(config: BridgeProcessConfig, links: LinkSet) -> str:
    """The ready line; each link as it is now ("open", "connecting (why, retrying)")."""
    cfg = config.bridge
    return (
        f"{READY_LINE}: {len(cfg.agents)} agents (sysids {list(cfg.sysids)}); "
        f"setpoints at {cfg.setpoint_hz:g} Hz, zero velocity after {cfg.stale_after:g} s "
        f"without a command; fleet {config.fleet!r}"
        + (" (arm-and-fly)" if config.arm_and_fly else "")
        + f"; links: {links.describe()}"
    )


class BridgeProcess(BridgeBus):
    """The bridge on an open session: its bus side (``BridgeBus``), the MAVLink links, the
    tlog and the loop (use :func:`main` to run it)."""

    def __init__(self, config: BridgeProcessConfig, session: zenoh.Session) -> None:
        cfg = config.bridge
        core = BridgeCore(cfg, arm_and_fly=config.arm_and_fly)
        watch = LoopWatch(clock=config.clock)
        with ExitStack() as opened:
            tlog = None
            if config.tlog_path is not None:
                tlog = opened.enter_context(TlogWriter(config.tlog_path))
            links = opened.enter_context(
                LinkSet(
                    cfg.unique_endpoints,
                    source_system=cfg.own_sysid,
                    source_component=cfg.own_compid,
                    clock=config.clock,
                )
            )
            super().__init__(
                config,
                session,
                core,
                link_figures=lambda: {**links.figures(), **watch.figures()},
            )
            self.go_live()
            self._opened = opened.pop_all()
        self.config = config
        self.links = links
        self.runner = BridgeRunner(
            core, links, tlog=tlog, hooks=self.hooks(), clock=config.clock, watch=watch
        )

    def run(self) -> int:
        """Stream until ``config.stop``; zero velocity to every vehicle at the end; 0."""
        self.status("starting")
        print(_describe(self.config, self.links), flush=True)
        try:
            while not self.stop.is_set():
                self.runner.run_once()
                self.maybe_status()
        finally:
            self._last_words()
        counters = self.core.counters()
        self.log.info(
            "bridge stopped: %d setpoints (%d zero-velocity holds), %d heartbeats sent; "
            "%d commands accepted, %d rejected by the core, bus rejects %s",
            counters["setpoints_sent"],
            counters["hold_setpoints"],
            counters["heartbeats_sent"],
            counters["commands_accepted"],
            counters["commands_rejected"],
            self.inbox.counts() or "none",
        )
        return 0

    def _last_words(self) -> None:
        """Zero velocity to every vehicle (written to the links and the tlog), a last Status."""
        runner = self.runner
        out = self.core.final_zero(runner.clock())
        for packet in out.packets:
            runner.links.write(packet.endpoint, packet.data)
        if runner.tlog is not None:
            runner.tlog.write_all(p.data for p in out.packets)
        for sent in out.setpoints:
            self.on_setpoint(sent)
        self.status("stopping", reason="stop requested: zero velocity sent to every vehicle")

    def release(self) -> None:
        """The queued publications (up to 1 s), then the links and the tlog."""
        try:
            super().release()
        finally:
            self._opened.close()


def main(config: BridgeProcessConfig) -> int:
    """Run the bridge until SIGTERM/SIGINT (or ``config.stop``); 0 on a clean stop.

    A link that is refused, drops or does not resolve is retried inside (link-down /
    link-open events on bridge/status), never raised. Raises ``bridge.link.LinkError``
    only for a connection string that can never work (``bridge_config_for`` catches it
    first) and ``runtime.errors.BusOpenError`` when no session can be opened.
    """
    return serve(config, lambda session: BridgeProcess(config, session))
