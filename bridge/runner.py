"""The bridge's I/O loop: ``BridgeCore`` <-> ``LinkSet``, with the tlog and callbacks.

One thread runs ``BridgeRunner.run``: it steps the core when something is due, writes its
packets, waits on the links until the next deadline, feeds what arrives to the core,
tells the core each link that opened or failed (``core.on_link``: "link-open" /
"link-down" events), and hands setpoints, reports and events to the callbacks (where the
bus glue publishes them). Commands come in through ``core.set_command`` from any thread.
A link that is not open never stops the loop: ``LinkSet`` retries it and drops (and
counts) what is written to it meanwhile. ``bridge.loopwatch.LoopWatch`` times every phase;
two setpoint batches further apart than ``STALL_S`` are a "loop-stall" event naming where
the time went.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from shapeform.bridge.config import BridgeConfig
from shapeform.bridge.core import BridgeCore, BridgeEvent, SentSetpoint, VehicleReport
from shapeform.bridge.link import LinkSet, RetryPolicy, TlogWriter
from shapeform.bridge.loopwatch import LoopWatch
from shapeform.runtime.lifecycle import StopFlag

__all__ = ["RunnerHooks", "BridgeRunner", "run_bridge"]

_MAX_WAIT = 0.05  # s: the longest the loop blocks, so that stop requests are prompt


def _ignore(_: object) -> None:
    return None


@dataclass(frozen=True)
class RunnerHooks:
    """Callbacks, called on the runner's thread; keep them short."""

    on_setpoint: Callable[[SentSetpoint], None] = _ignore
    on_report: Callable[[VehicleReport], None] = _ignore
    on_event: Callable[[BridgeEvent], None] = _ignore


class BridgeRunner:
    """Moves the core's bytes over the links until stopped."""

    def __init__(
        self,
        core: BridgeCore,
        links: LinkSet,
        *,
        tlog: TlogWriter | None = None,
        hooks: RunnerHooks | None = None,
        clock: Callable[[], float] = time.monotonic,
        watch: LoopWatch | None = None,
    ) -> None:
        self.core = core
        self.links = links
        self.tlog = tlog
        self.hooks = hooks or RunnerHooks()
        self.clock = clock
        self.watch = watch or LoopWatch(clock=clock)

    def run(self, stop: threading.Event | StopFlag, *, duration: float | None = None) -> None:
        """Loop until ``stop`` is set (or ``duration`` s have passed)."""
        end = None if duration is None else self.clock() + duration
        while not stop.is_set() and (end is None or self.clock() < end):
            self.run_once()

    def run_once(self) -> None:
        watch = self.watch
        watch.mark("between")  # the caller's time since the last iteration (Status, ...)
        out = self.core.step(self.clock())
        watch.mark("step")
        for packet in out.packets:
            self.links.write(packet.endpoint, packet.data)
        watch.mark("write")
        if out.setpoints and (stall := watch.batch_sent()) is not None:
            self.hooks.on_event(BridgeEvent(stall.at, "loop-stall", None, None, stall.describe()))
        if self.tlog is not None:
            self.tlog.write_all(p.data for p in out.packets)
        watch.mark("tlog")
        for sent in out.setpoints:
            self.hooks.on_setpoint(sent)
        watch.mark("publish")
        wait = min(_MAX_WAIT, max(0.0, self.core.next_due(self.clock()) - self.clock()))
        watch.asked_wait(wait)
        polled = self.links.poll(wait)
        watch.mark("poll")
        for url, data in polled:
            got = self.core.receive(data, self.clock(), endpoint=url)
            if self.tlog is not None:
                self.tlog.write_all(got.packets)
            for report in got.reports:
                self.hooks.on_report(report)
        watch.mark("receive")
        for change in self.links.drain_changes():
            self.core.on_link(change.url, up=change.up, reason=change.reason, now=self.clock())
        for event in self.core.drain_events():
            self.hooks.on_event(event)
        watch.mark("events")


def run_bridge(
    config: BridgeConfig,
    *,
    stop: threading.Event | StopFlag,
    arm_and_fly: bool = False,
    tlog_path: str | os.PathLike[str] | None = None,
    hooks: RunnerHooks | None = None,
    duration: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    core: BridgeCore | None = None,
    retry: RetryPolicy | None = None,
) -> BridgeCore:
    """Open the links (and the tlog), run until ``stop``, close everything; return the core.

    Pass ``core`` to keep a handle for ``set_command`` from other threads while it runs;
    ``retry`` for the links' backoff (default ``RetryPolicy()``). Raises ``LinkError``
    only for a connection string that can never work.
    """
    core = core or BridgeCore(config, arm_and_fly=arm_and_fly)
    with LinkSet(
        config.unique_endpoints,
        source_system=config.own_sysid,
        source_component=config.own_compid,
        policy=retry,
        clock=clock,
    ) as links:
        tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        try:
            BridgeRunner(core, links, tlog=tlog, hooks=hooks, clock=clock).run(
                stop, duration=duration
            )
        finally:
            if tlog is not None:
                tlog.close()
    return core
