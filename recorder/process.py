"""``shapeform record``: every sample of one fleet into one MCAP file (DESIGN.md §2, §3).

The recorder subscribes to ``shapeform/<fleet>/**`` and nothing else: it never puts a
sample (the secure ACL lets the ``recorder`` user read only; its one declaration besides
the subscriber is its liveliness token ``alive/recorder``). Each sample is handed to
`Recorder.on_sample` from Zenoh's callback thread with its receive time; the writer
thread turns it into an MCAP message (`recorder.core`). The scenario (text, hash and the
command-line overrides that entered the hash) is stored in the file before the
subscription starts, with the Foxglove position channels derived from the States.

It runs on the process skeleton as a reader (``runtime.process.BusClient``: it sends
nothing). Once subscribed it prints one line ``recording <fleet> to <path>`` (launchers and
tests wait for it). SIGINT/SIGTERM (or ``stop_after_s``) stop it: the subscription and the
token go first, then the queue is drained and the file finished (summary, index,
``shapeform.gaps``), the session closes, and a summary line is printed; a second signal
interrupts a stuck finish (the file is then cut, as after a kill).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, TextIO

import msgspec
import zenoh
from shapeform.protocols import keys, messages
from shapeform.protocols.keys import fleet_wildcard, validate_fleet
from shapeform.recorder.core import DEFAULT_MAX_QUEUE, Recorder, RecorderStats
from shapeform.recording.errors import RecordConfigError
from shapeform.recording.positions import pose_tracker
from shapeform.recording.writer import RunWriter
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import Clocks, StopFlag
from shapeform.runtime.process import BusClient, serve
from shapeform.scenario import Scenario

__all__ = [
    "RecordConfig",
    "RecordProcess",
    "SampleSink",
    "classify",
    "header",
    "main",
    "check",
    "READY_LINE",
]

#: The line printed once subscribed: ``recording <fleet> to <path>``.
READY_LINE = "recording {fleet} to {path}"
#: Sender name of the recorder (its liveliness token and bus user).
SENDER = "recorder"

_log = logging.getLogger(__name__)


class _Header(msgspec.Struct):
    """The common header fields the recorder needs (the others are ignored)."""

    t_ns: int
    seq: int
    sender: str
    boot: int


_HEADER = msgspec.json.Decoder(_Header)


@lru_cache(maxsize=len(messages.MESSAGE_TYPES))
def _schema(msg_type: type[messages.Message]) -> tuple[str, Mapping[str, Any]]:
    return messages.schema_name(msg_type), messages.json_schema(msg_type)


def classify(key: str) -> tuple[str, Mapping[str, Any]] | None:
    """Schema name and JSON schema of the type ``key`` carries (``protocols.keys``), or None
    for a key that is not a shapeform data key (recorded raw, without a schema)."""
    info = keys.try_parse_key(key)
    if info is None:
        return None
    return _schema(info.msg_type)


def header(payload: bytes) -> tuple[int, int, str, int] | None:
    """``(t_ns, seq, sender, boot)`` of a payload's common header; None if unreadable
    (recorded raw and counted malformed)."""
    try:
        h = _HEADER.decode(payload)
    except msgspec.DecodeError:
        return None
    return h.t_ns, h.seq, h.sender, h.boot


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    """Everything one recorder process needs (built by the CLI, or by tests directly).

    ``fleet`` is validated on construction. ``stop_after_s`` None: until a signal.
    """

    scenario: Scenario
    out: Path
    bus: BusConfig
    fleet: str
    stop_after_s: float | None = None
    connect_retry_s: float = 10.0
    max_queue: int = DEFAULT_MAX_QUEUE
    positions: bool = True  # derive the Foxglove position channels
    stream: TextIO = field(default_factory=lambda: sys.stdout)
    stop: StopFlag = field(default_factory=StopFlag)
    clocks: Clocks = field(default_factory=Clocks)

    def __post_init__(self) -> None:
        validate_fleet(self.fleet)


def check(config: RecordConfig) -> str:
    """Validates `config` without connecting; returns a one-line description.

    Raises RecordConfigError (or the protocols error of a bad fleet) naming the problem.
    """
    fleet = config.fleet
    out = Path(config.out)
    parent = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise RecordConfigError(f"--out {out}: is a directory; give a file name such as run.mcap")
    if not parent.is_dir():
        raise RecordConfigError(f"--out {out}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise RecordConfigError(f"--out {out}: directory {parent} is not writable")
    if config.stop_after_s is not None and not config.stop_after_s > 0:
        raise RecordConfigError(f"--stop-after must be > 0 s, found {config.stop_after_s}")
    if config.max_queue <= 0:
        raise RecordConfigError(f"max_queue must be > 0 samples, found {config.max_queue}")
    return (
        f"record {config.scenario.name} (hash {config.scenario.hash}): would subscribe to "
        f"{fleet_wildcard(fleet)} on {config.bus.describe()} and write {out}"
    )


class SampleSink:
    """The Zenoh subscriber callback: every PUT sample to `Recorder.on_sample`.

    Never raises into Zenoh and never blocks; DELETE samples and callback errors are
    counted, not recorded.
    """

    def __init__(self, recorder: Recorder, *, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self._recorder = recorder
        self._clock_ns = clock_ns
        self.deletes = 0
        self.errors = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                self.deletes += 1
                return
            self._recorder.on_sample(
                str(sample.key_expr), sample.payload.to_bytes(), self._clock_ns()
            )
        except Exception:  # a callback must never raise into zenoh
            self.errors += 1


def _summary(path: Path, stats: RecorderStats, sink: SampleSink) -> str:
    return (
        f"recorded {stats.written} messages to {path} (dropped {stats.dropped_queue_full} "
        f"on a full queue, {stats.malformed} malformed, {stats.unclassified} unclassified, "
        f"{stats.gaps_missing} missing by sequence, {sink.deletes} deletes ignored, "
        f"{sink.errors} callback errors)"
    )


class RecordProcess(BusClient):
    """The recorder on an open session: the file, its writer thread and the subscription
    (use :func:`main` to run it)."""

    log = _log

    def __init__(self, config: RecordConfig, session: zenoh.Session) -> None:
        super().__init__(config, session, sender=SENDER)
        self.config = config
        scenario, fleet = config.scenario, config.fleet
        with ExitStack() as opened:
            writer = opened.enter_context(RunWriter(config.out))
            writer.add_scenario(
                scenario.text, scenario.hash, name=scenario.name,
                overrides=scenario.overrides, fleet=fleet,
            )  # fmt: skip
            edges = [(int(a) + 1, int(b) + 1) for a, b in scenario.graph.edges]
            feed = (
                pose_tracker(edges, fleet=fleet, scenario_hash=scenario.hash, n_agents=scenario.n)
                if config.positions
                else None
            )
            self.recorder = opened.enter_context(
                Recorder(writer, classify=classify, header=header, positions=feed,
                         max_queue=config.max_queue)
            )  # fmt: skip
            self.sink = SampleSink(self.recorder)
            self.subscribe_raw(fleet_wildcard(fleet), self.sink)
            self.go_live()
            self._opened = opened.pop_all()
        self.stats: RecorderStats | None = None

    def run(self) -> int:
        cfg = self.config
        print(READY_LINE.format(fleet=cfg.fleet, path=cfg.out), file=cfg.stream, flush=True)
        self.stop.wait(cfg.stop_after_s)
        return 0

    def release(self) -> None:
        """Drain the queue and finish the file (the subscription is gone already)."""
        self._opened.close()
        self.stats = self.recorder.stats()


def main(config: RecordConfig) -> int:
    """Record until SIGINT/SIGTERM (or `stop_after_s`); 0 when the file was finished."""
    check(config)
    runs: list[RecordProcess] = []

    def build(session: zenoh.Session) -> RecordProcess:
        runs.append(RecordProcess(config, session))
        return runs[-1]

    code = serve(config, build, second_interrupts=True)
    (run,) = runs
    if run.stats is not None:
        print(_summary(Path(config.out), run.stats, run.sink), file=config.stream, flush=True)
    return code
