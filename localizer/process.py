"""``shapeform localizer``: bearings in, target estimates out, as its own OS process (DESIGN.md §2).

Subscribes to ``shapeform/<fleet>/agent/*/bearing``. Every payload goes through
:class:`protocols.codec.Inbox` (malformed, non-finite, foreign, forged and out-of-order
bearings are dropped and counted, never raised). Accepted bearings are grouped by tick
(:mod:`localizer.grouping`); each closed tick yields one ``Estimate`` on
``localizer/estimate`` (:func:`localizer.estimator.estimate_fields`) with the tick's
number. A ``Status`` with the reject counters goes to ``localizer/status`` every
``status_period_s``. Presence: the liveliness token ``alive/localizer``. SIGTERM/SIGINT
close the open ticks, publish a last Status and close the session.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh
from shapeform.localizer.errors import LocalizerConfigError
from shapeform.localizer.estimator import DEFAULT_BLOCK, BlockFusion, estimate_fields
from shapeform.localizer.grouping import TickBearings, TickGrouper
from shapeform.protocols.errors import MessageError
from shapeform.protocols.keys import all_agents_wildcard, estimate_key, localizer_status_key
from shapeform.protocols.messages import Bearing, Estimate
from shapeform.protocols.vocabulary import clip_text
from shapeform.runtime.bus import Receiver
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import BusProcess, StatusExtra, serve
from shapeform.scenario import Scenario

__all__ = ["SENDER", "READY_LINE", "MAX_BATCH", "LocalizerConfig", "Localizer", "main"]

SENDER = "localizer"
#: Printed on stdout once subscribed and present (launchers and tests wait for it).
READY_LINE = "localizer ready"
#: Bearings taken from the queue per loop turn, so that a flood cannot starve estimates and Status.
MAX_BATCH = 1000
_log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LocalizerConfig:
    """Everything the localizer process needs (built by the CLI, or by tests directly).

    Times are seconds; ``clock`` is monotonic seconds (grace and status timing),
    ``wall_ns`` ns since the Unix epoch (message headers). The scenario's ``[target]`` is
    not needed (sigma and positions come with each bearing); without one the agents send
    no bearings and the localizer only reports its Status.
    """

    scenario: Scenario
    bus: BusConfig
    fleet: str
    grace_s: float = 0.5
    block: int = DEFAULT_BLOCK
    status_period_s: float = 1.0
    poll_s: float = 0.02
    connect_retry_s: float = 10.0
    clock: Callable[[], float] = time.monotonic
    wall_ns: Callable[[], int] = time.time_ns
    stop: StopFlag = field(default_factory=StopFlag)

    def __post_init__(self) -> None:
        for name in ("grace_s", "status_period_s", "poll_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and value < float("inf")):
                raise LocalizerConfigError(f"{name} must be a finite number > 0 s, found {value!r}")
        if isinstance(self.block, bool) or not isinstance(self.block, int) or self.block < 1:
            raise LocalizerConfigError(f"block must be an integer >= 1 tick, found {self.block!r}")

    @property
    def clocks(self) -> Clocks:
        """``clock`` and ``wall_ns`` as the skeleton takes them."""
        return Clocks(self.clock, self.wall_ns)


class Localizer(BusProcess):
    """One localizer on an open session: a queue of bearings, the grouper and the fusion
    (its core), Estimates and Status out (use :func:`main` to run it)."""

    log = _log

    def __init__(self, config: LocalizerConfig, session: zenoh.Session) -> None:
        sc = config.scenario
        super().__init__(
            config, session, sender=SENDER, status_key=localizer_status_key(config.fleet)
        )
        self.config = config
        self.receiver = Receiver(self.inbox, clock_ns=config.wall_ns)
        self.grouper = TickGrouper(sc.n, grace_s=config.grace_s)
        self.fusion = BlockFusion(block=config.block)
        self._estimate_key = estimate_key(config.fleet)
        self._drops: dict[str, int] = {}
        self.published = 0
        self.last: dict[str, Any] | None = None
        self.bearings_key = all_agents_wildcard(config.fleet, "bearing")
        self.subscribe(self.bearings_key, self.receiver)
        self.go_live()

    def run(self) -> int:
        """Until ``config.stop`` is set; 0 on a clean stop."""
        cfg = self.config
        print(f"{READY_LINE}: fleet {cfg.fleet!r}, subscribed to {self.bearings_key}", flush=True)
        while not self.stop.is_set():
            self._drain()
            self._emit(self.grouper.ready(now=cfg.clock()))
            self.maybe_status()
        self._emit(self.grouper.flush())
        self.publish_status("stopping", reason="stop requested")
        return 0

    def _drain(self) -> None:
        """Take queued bearings (waiting up to ``poll_s`` for the first, at most MAX_BATCH)."""
        for count in range(MAX_BATCH):
            item = self.receiver.get(timeout=self.config.poll_s if count == 0 else 0.0)
            if item is None:
                return
            msg = item.msg
            if isinstance(msg, Bearing):
                dropped = self.grouper.add(
                    tick=msg.tick,
                    agent=msg.agent,
                    x=msg.x,
                    y=msg.y,
                    bearing=msg.bearing_rad,
                    sigma=msg.sigma_rad,
                    now=self.config.clock(),
                )
                if dropped is not None:
                    self._drops[dropped] = self._drops.get(dropped, 0) + 1

    def _emit(self, groups: list[TickBearings]) -> None:
        for group in groups:
            fields = estimate_fields(group, self.fusion)
            key = self._estimate_key
            try:
                self.pub.put(key, self.stamper.make(Estimate, key=key, tick=group.tick, **fields))
            except MessageError as exc:  # a number the wire refuses: say so instead
                _log.warning(
                    "tick %d: estimate not publishable (%s); publishing unobservable",
                    group.tick,
                    exc,
                )
                msg = self.stamper.make(
                    Estimate,
                    key=key,
                    tick=group.tick,
                    observable=False,
                    reason=clip_text(f"estimate not publishable: {exc}"),
                    sensors=group.count,
                )
                self.pub.put(key, msg)
            self.published += 1
            self.last = fields | {"tick": group.tick}
            self.tick = group.tick  # the Status's tick: the last estimated one

    def rejected(self) -> dict[str, int]:
        """Codec rejects and the grouper's drops, by reason."""
        return {**self.inbox.counts(), **self._drops}

    def status_extra(self) -> StatusExtra:
        extra: StatusExtra = {
            "estimates": self.published,
            "bearings_accepted": self.inbox.accepted,
            "open_ticks": len(self.grouper.open_ticks),
            "fused_ticks": self.fusion.result.ticks if self.fusion.result else 0,
        }
        last = self.last
        if last is not None:
            extra["last_tick"] = int(last["tick"])
            if last.get("fused_x") is not None:
                extra["fused_x_m"], extra["fused_y_m"] = last["fused_x"], last["fused_y"]
        return extra

    def publish_status(self, state: str, *, reason: str | None = None) -> None:
        super().publish_status(state, reason=reason)
        last = self.last
        if last is not None and last.get("fused_x") is not None:
            _log.info(
                "tick %d: fused target (%.4f, %.4f) m over %s ticks; rejected %s",
                self.tick,
                last["fused_x"],
                last["fused_y"],
                self.fusion.result.ticks if self.fusion.result else 0,
                self.rejected(),
            )


def main(config: LocalizerConfig) -> int:
    """Run the localizer until SIGTERM/SIGINT (or ``config.stop``); 0 on a clean stop."""
    return serve(config, lambda session: Localizer(config, session))
