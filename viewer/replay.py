"""``shapeform replay RUN.mcap --foxglove [HOST:]PORT``: a recording served as the live view,
at the recorded timing (DESIGN.md §3: log time = receive time).

The bus messages of the file are fed, in log-time order and paced by their log times
divided by ``speed``, through the same Inbox and core (`viewer.model.FleetView`) as the
live view, so that the same channels come out; each frame carries the log time of the
message that completed it as its timestamp (a past run shows its own clock). Derived
channels and other fleets' keys are skipped. No bus session is opened: nothing is
republished, so no live process can act on a replayed run. It waits for a client to
subscribe before the first message (at most ``wait_client_s``; None: until one does).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

from shapeform.protocols.codec import Inbox
from shapeform.recording.reader import RunFile
from shapeform.runtime.lifecycle import StopFlag, stop_on_signals
from shapeform.viewer.endpoint import DEFAULT_RATE_HZ, MAX_RATE_HZ, Endpoint
from shapeform.viewer.errors import ViewConfigError
from shapeform.viewer.model import FleetView, scenario_view
from shapeform.viewer.server import ViewServer

__all__ = ["ViewReplayConfig", "ViewReplayReport", "view_pass", "main"]


@dataclass(frozen=True, kw_only=True)
class ViewReplayConfig:
    """One replay into the view. Times are seconds."""

    run: RunFile
    scenario: Any  # scenario.Scenario of the recording (analysis.recording.scenario_of)
    fleet: str  # the recorded fleet
    endpoint: Endpoint
    speed: float = 1.0
    loop: bool = False
    frame_hz: float = DEFAULT_RATE_HZ
    wait_client_s: float | None = None
    clock: Callable[[], float] = time.monotonic
    stream: TextIO = field(default_factory=lambda: sys.stdout)


@dataclass
class ViewReplayReport:
    messages: int = 0  # bus messages fed to the view
    frames: int = 0
    skipped: int = 0  # derived channels, other fleets, refused payloads
    passes: int = 0
    recorded_span_s: float = 0.0
    wall_s: float = 0.0
    interrupted: bool = False


#: After the last frame, how long the server stays up so that clients receive it (s).
FLUSH_S = 0.5


def view_pass(
    config: ViewReplayConfig,
    server: ViewServer,
    stop: StopFlag,
    report: ViewReplayReport,
) -> None:
    """Feeds every bus message of the file once, paced by log time / speed."""
    sc, run = config.scenario, config.run
    inbox = Inbox(config.fleet, sc.hash, n_agents=sc.n)
    view = FleetView(scenario_view(sc))
    derived = {c.topic for c in run.channels if c.derived}
    period_ns = int(1e9 / config.frame_hz)
    first: int | None = None
    last_frame = -(1 << 62)
    log_ns = 0
    start = config.clock()
    for message in run.iter_messages(decode=False):
        if message.topic in derived:
            report.skipped += 1
            continue
        log_ns = message.log_time_ns
        if first is None:
            first = log_ns
        delay = start + (log_ns - first) / 1e9 / config.speed - config.clock()
        if (delay > 0 and stop.wait(delay)) or stop.is_set():
            report.interrupted = True
            break
        msg = inbox.decode(message.topic, message.data)
        if msg is None:
            report.skipped += 1
            continue
        report.messages += 1
        view.update(msg)
        if log_ns - last_frame >= period_ns and view.pending:
            frame = view.frame(log_ns)
            server.publish(frame.messages, log_time_ns=log_ns)
            report.frames += 1
            last_frame = log_ns
        report.recorded_span_s = max(report.recorded_span_s, (log_ns - first) / 1e9)
    if view.pending and first is not None:
        frame = view.frame(log_ns)
        server.publish(frame.messages, log_time_ns=log_ns)
        report.frames += 1
    report.passes += 1


def _wait_client(server: ViewServer, config: ViewReplayConfig, stop: StopFlag) -> bool:
    deadline = None if config.wait_client_s is None else config.clock() + config.wait_client_s
    while not server.watched():
        if stop.is_set() or (deadline is not None and config.clock() >= deadline):
            return server.watched()
        stop.wait(0.05)
    return True


def main(config: ViewReplayConfig) -> int:
    """Serve the recording to Foxglove (once, or until SIGINT/SIGTERM with ``loop``); 0."""
    if not config.speed > 0:
        raise ViewConfigError(f"--speed must be > 0, found {config.speed}")
    if not 0.0 < config.frame_hz <= MAX_RATE_HZ:
        raise ViewConfigError(
            f"--frame-hz must be in (0, {MAX_RATE_HZ:g}], found {config.frame_hz}"
        )
    report = ViewReplayReport()
    name = f"shapeform replay {config.run.path.name}"
    with (
        stop_on_signals(second_interrupts=True) as stop,
        ViewServer(config.endpoint, name=name) as server,
    ):
        print(
            f"replaying {config.run.path} ({config.fleet}) to Foxglove on {server.url}; "
            "waiting for a client to subscribe",
            file=config.stream,
            flush=True,
        )
        watched = _wait_client(server, config, stop)
        started = config.clock()
        while not stop.is_set():
            if report.passes:
                server.server.clear_session()  # time starts again: clients reset
            view_pass(config, server, stop, report)
            if not config.loop or report.messages == 0:
                break
        report.wall_s = config.clock() - started
        if watched and not report.interrupted:
            # the SDK writes to clients from its own threads: stopping the server at once
            # can drop the last frames still queued (seen: the final 8 ticks of a run)
            stop.wait(FLUSH_S)
    print(
        f"replayed {report.messages} messages of {config.run.path} as {report.frames} view "
        f"frames in {report.wall_s:.3f} s ({report.passes} pass(es), recorded span "
        f"{report.recorded_span_s:.3f} s, speed {config.speed:g}, {report.skipped} skipped"
        f"{'' if watched else ', no client subscribed'}"
        f"{', interrupted' if report.interrupted else ''})",
        file=config.stream,
        flush=True,
    )
    return 0
