"""``shapeform replay RUN.mcap``: the recorded bus traffic published again (DESIGN.md §3).

Samples are republished byte for byte, in log-time order, with their original relative
timing (receive times) divided by ``speed``.

**Safety rule.** By default the traffic goes to the fleet ``replay-<fleet>``: the key
prefix ``shapeform/<fleet>/`` is rewritten to ``shapeform/replay-<fleet>/``, so a live
bridge, coordinator or agent of ``<fleet>`` never acts on replayed commands. Replaying
onto the recorded fleet itself is refused unless asked for explicitly
(``allow_recorded_fleet``). The payloads are not changed: their headers still carry the
original fleet's scenario hash, senders and sequence numbers (a consumer of the replay
fleet subscribes knowingly and checks the hash against the recorded scenario; with
``loop`` the sequence numbers start again at each pass).

Derived channels (the Foxglove views the recorder computed) are not bus traffic and are
skipped, as is anything recorded outside ``shapeform/<fleet>/``. A cut file is replayed up
to its last complete chunk, with `RunFile.cut_notice()` printed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import zenoh
from shapeform.protocols.keys import PREFIX, validate_fleet
from shapeform.recorder.errors import RecorderError
from shapeform.recording.reader import RunFile, read_run, recorded_fleet
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import StopFlag, stop_on_signals

__all__ = [
    "REPLAY_PREFIX",
    "ReplayConfig",
    "ReplayError",
    "ReplayReport",
    "target_fleet",
    "rewrite_key",
    "replay_pass",
    "main",
]

#: The replay fleet of ``<fleet>`` is ``replay-<fleet>``.
REPLAY_PREFIX = "replay-"

Publish = Callable[[str, bytes], None]


class ReplayError(RecorderError, ValueError):
    """A replay that cannot be done as asked (the message names the file or the fleet)."""


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """One replay. ``fleet`` None: ``replay-<recorded fleet>``. Times are seconds."""

    path: Path
    bus: BusConfig
    speed: float = 1.0
    fleet: str | None = None
    loop: bool = False
    allow_recorded_fleet: bool = False
    wait_subscribers_s: float = (
        1.0  # before the first message, wait this long at most for a subscriber
    )
    connect_retry_s: float = 10.0
    clock: Callable[[], float] = time.monotonic
    stream: TextIO = field(default_factory=lambda: sys.stdout)
    err: TextIO = field(default_factory=lambda: sys.stderr)


@dataclass
class ReplayReport:
    """What was replayed: messages per (rewritten) topic, and what was skipped."""

    counts: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)  # recorded topic -> messages
    passes: int = 0
    recorded_span_s: float = 0.0  # log-time span of one pass
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def target_fleet(
    recorded: str, requested: str | None, *, allow_recorded_fleet: bool = False
) -> str:
    """``requested`` or ``replay-<recorded>``; refuses the recorded fleet itself unless allowed."""
    target = validate_fleet(requested or REPLAY_PREFIX + recorded)
    if target == recorded and not allow_recorded_fleet:
        raise ReplayError(
            f"refusing to replay onto the recorded fleet {recorded!r}: live processes of that "
            f"fleet (a bridge!) would act on the replayed commands; use the default "
            f"{REPLAY_PREFIX + recorded!r}, another --fleet, or --allow-recorded-fleet"
        )
    return target


def rewrite_key(topic: str, source: str, target: str) -> str | None:
    """``shapeform/<source>/rest`` -> ``shapeform/<target>/rest``; None for other topics."""
    head = f"{PREFIX}/{source}/"
    if not topic.startswith(head) or len(topic) == len(head):
        return None
    return f"{PREFIX}/{target}/{topic[len(head) :]}"


def replay_pass(
    run: RunFile,
    publish: Publish,
    *,
    source: str,
    target: str,
    speed: float,
    stop: StopFlag,
    clock: Callable[[], float] = time.monotonic,
    report: ReplayReport | None = None,
) -> ReplayReport:
    """Publishes every bus message of `run` once, paced by log time / `speed`."""
    report = report if report is not None else ReplayReport()
    derived = {c.topic for c in run.channels if c.derived}
    first_log: int | None = None
    start = clock()
    for message in run.iter_messages(decode=False):
        key = None if message.topic in derived else rewrite_key(message.topic, source, target)
        if key is None:
            report.skipped[message.topic] = report.skipped.get(message.topic, 0) + 1
            continue
        if first_log is None:
            first_log = message.log_time_ns
        due = start + (message.log_time_ns - first_log) / 1e9 / speed
        delay = due - clock()
        if (delay > 0 and stop.wait(delay)) or stop.is_set():
            report.interrupted = True
            break
        publish(key, message.data)
        report.counts[key] = report.counts.get(key, 0) + 1
        report.recorded_span_s = max(
            report.recorded_span_s, (message.log_time_ns - first_log) / 1e9
        )
    report.passes += 1
    return report


class _Publishers:
    """One declared Zenoh publisher per replayed key (JSON with the schema name)."""

    def __init__(self, session: zenoh.Session, schemas: dict[str, str | None]) -> None:
        self._session = session
        self._schemas = schemas
        self._publishers: dict[str, zenoh.Publisher] = {}

    def declare(self, key: str, schema: str | None) -> zenoh.Publisher:
        publisher = self._publishers.get(key)
        if publisher is None:
            encoding = (
                zenoh.Encoding.APPLICATION_JSON.with_schema(schema)
                if schema
                else zenoh.Encoding.ZENOH_BYTES
            )
            publisher = self._session.declare_publisher(
                key, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[key] = publisher
        return publisher

    def put(self, key: str, payload: bytes) -> None:
        self.declare(key, self._schemas.get(key)).put(payload)

    def matching(self) -> bool:
        # zenoh's stub says bool; zenoh-python 1.x returns a MatchingStatus (tested here)
        return any(
            p.matching_status.matching  # type: ignore[attr-defined]
            for p in self._publishers.values()
        )

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()


@contextmanager
def _publishers(
    session: zenoh.Session, run: RunFile, source: str, target: str
) -> Iterator[_Publishers]:
    schemas: dict[str, str | None] = {}
    for channel in run.channels:
        key = None if channel.derived else rewrite_key(channel.topic, source, target)
        if key is not None:
            schemas[key] = channel.schema_name
    pubs = _Publishers(session, schemas)
    try:
        for key, schema in schemas.items():
            pubs.declare(key, schema)
        yield pubs
    finally:
        pubs.close()


def _wait_for_subscribers(pubs: _Publishers, config: ReplayConfig, stop: StopFlag) -> None:
    deadline = config.clock() + config.wait_subscribers_s
    while not pubs.matching() and not stop.is_set() and config.clock() < deadline:
        stop.wait(0.01)


def _describe(report: ReplayReport, run: RunFile, target: str, speed: float) -> list[str]:
    lines = [
        f"replayed {report.total} messages on {len(report.counts)} channels from {run.path} to "
        f"fleet {target} in {report.wall_s:.3f} s ({report.passes} pass(es), recorded span "
        f"{report.recorded_span_s:.3f} s, speed {speed:g}"
        f"{', interrupted' if report.interrupted else ''})"
    ]
    lines += [f"  {key}  {count}" for key, count in sorted(report.counts.items())]
    if report.skipped:
        skipped = ", ".join(f"{t} ({n})" for t, n in sorted(report.skipped.items()))
        lines.append(f"skipped (derived or outside the fleet): {skipped}")
    return lines


def main(config: ReplayConfig) -> int:
    """Replay `config.path` (once, or until SIGINT/SIGTERM with `loop`); 0 when done."""
    if not config.speed > 0:
        raise ReplayError(f"--speed must be > 0, found {config.speed}")
    run = read_run(config.path)
    notice = run.cut_notice()
    if notice:
        print(f"replay: {notice}", file=config.err, flush=True)
    source = recorded_fleet(run)
    target = target_fleet(source, config.fleet, allow_recorded_fleet=config.allow_recorded_fleet)
    if run.message_count == 0:  # bad input, said before any bus is tried
        raise ReplayError(
            f"{run.path}: nothing to replay: no bus message is readable"
            f" ({run.corrupt_chunks} corrupt chunks skipped)"
        )
    report = ReplayReport()
    with (
        stop_on_signals(second_interrupts=True) as stop,
        open_session(config.bus, retry_s=config.connect_retry_s) as session,
    ):
        with _publishers(session, run, source, target) as pubs:
            print(
                f"replaying {run.path} ({source}) to fleet {target}", file=config.stream, flush=True
            )
            _wait_for_subscribers(pubs, config, stop)
            started = config.clock()
            while not stop.is_set():
                replay_pass(run, pubs.put, source=source, target=target, speed=config.speed,
                            stop=stop, clock=config.clock, report=report)  # fmt: skip
                if not config.loop or report.total == 0:
                    break
            report.wall_s = config.clock() - started
    for line in _describe(report, run, target, config.speed):
        print(line, file=config.stream, flush=True)
    return 0
