"""Recorder throughput: the highest State-message rate recorded with zero loss.

A producer process publishes real ``protocols`` State messages (about 300 bytes of JSON)
at 1k, 10k and 50k msg/s for a few seconds each; a receiver thread in this process hands
every message to `Recorder.on_sample` one by one, as the Zenoh callback will, and the
recorder writes the MCAP file. Zero loss: every message sent is in the file, nothing was
dropped, no sequence gap. The message source is pluggable (`Source`): ``pipe`` (a local
pipe: the recorder alone) and ``zenoh`` (``benchmarks/recorder_zenoh.py``: a Python
router process, the producer publishing on the bus, the record path's Zenoh subscriber
in this process; the baseline of what Zenoh itself delivers is a raw counting subscriber
in another process, measured in its own run at the same rate). Goal: zero loss at 50k msg/s.

Usage: ``.venv/bin/python benchmarks/recorder.py [--rates 1000,10000,50000]
[--seconds 3] [--agents 10] [--sources pipe,zenoh] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import struct
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Protocol

# Run as a script, this file's directory comes first on sys.path, and this file's name
# would shadow the `recorder` package.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from shapeform.protocols import codec, keys, messages  # noqa: E402
from shapeform.recorder import Recorder  # noqa: E402
from shapeform.recorder.process import classify, header  # noqa: E402
from shapeform.recording import RunWriter, read_run  # noqa: E402

sys.path.append(str(_HERE))  # the sibling module, now that `recorder` is imported
from recorder_zenoh import ZenohSource  # noqa: E402

__all__ = ["RATES", "GOAL_RATE", "Source", "PipeSource", "ZenohSource", "measure", "main"]

RATES = (1_000, 10_000, 50_000)
GOAL_RATE = 50_000
FLEET = "bench"
SCENARIO_HASH = "0123456789abcdef" * 4
BATCH_PERIOD_S = 0.001  # the producer sends what is due every millisecond
#: A rate is *sustained* when, besides zero loss, the source reached 95 % of it and the
#: recorder's queue never held more than 100 ms of messages (no growing backlog).
SUSTAINED_FRACTION = 0.95
SUSTAINED_BACKLOG_S = 0.1
_FRAME = struct.Struct("<HI")  # agent id, payload length
_DATA, _END = b"D", b"E"  # pipe message kinds: frames, or the producer's final count
_END_BODY = struct.Struct("<Qd")  # messages sent, seconds spent sending

Deliver = Callable[[str, bytes, int], object]


@dataclass(frozen=True)
class SourceReport:
    sent: int  # messages the producer published
    delivered: int  # messages handed to the recorder
    producer_s: float  # producer's sending time
    baseline: int | None = None  # messages a raw subscriber counted alongside (zenoh)


class Source(Protocol):
    """Publishes `rate_hz` State messages per second for `seconds`, delivering each to
    `deliver(key, payload, recv_ns)`; returns once all sent messages were delivered."""

    name: str

    def run(
        self, *, rate_hz: float, seconds: float, agents: int, deliver: Deliver
    ) -> SourceReport: ...


def _produce(conn: Connection, rate_hz: float, seconds: float, agents: int) -> None:
    """Producer process: paced batches of encoded State messages on a pipe."""
    stamps = [codec.Stamper(keys.agent_sender(a), SCENARIO_HASH) for a in range(1, agents + 1)]
    state_keys = [keys.state_key(FLEET, a) for a in range(1, agents + 1)]
    total = int(rate_hz * seconds)
    sent, start = 0, time.perf_counter()
    while sent < total:
        due = min(total, int((time.perf_counter() - start) * rate_hz) + 1)
        frames = []
        for n in range(sent, due):
            i = n % agents
            msg = stamps[i].make(
                messages.State, key=state_keys[i], tick=n // agents, agent=i + 1,
                x=1.0 + 1e-4 * n, y=-2.0 - 1e-4 * n, vx=0.5, vy=-0.25, hold=False,
            )  # fmt: skip
            payload = codec.encode(msg, validate=False)
            frames.append(_FRAME.pack(i + 1, len(payload)) + payload)
        sent = due
        if frames:
            conn.send_bytes(_DATA + b"".join(frames))
        time.sleep(BATCH_PERIOD_S)
    conn.send_bytes(_END + _END_BODY.pack(sent, time.perf_counter() - start))
    conn.close()


class PipeSource:
    """A producer process and a `multiprocessing` pipe (stand-in for the Zenoh bus)."""

    name = "pipe"

    def run(self, *, rate_hz: float, seconds: float, agents: int, deliver: Deliver) -> SourceReport:
        ctx = mp.get_context("spawn")
        ours, theirs = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_produce, args=(theirs, rate_hz, seconds, agents), daemon=True)
        proc.start()
        theirs.close()
        try:
            return self._receive(ours, agents, deliver)
        finally:
            proc.join(10)
            if proc.is_alive():
                proc.kill()

    @staticmethod
    def _receive(conn: Connection, agents: int, deliver: Deliver) -> SourceReport:
        key_of = {a: keys.state_key(FLEET, a) for a in range(1, agents + 1)}
        delivered, now = 0, time.time_ns
        while True:
            data = conn.recv_bytes()
            if data[:1] == _END:
                sent, producer_s = _END_BODY.unpack_from(data, 1)
                return SourceReport(sent, delivered, producer_s)
            view, pos = memoryview(data), 1
            while pos < len(data):
                agent, length = _FRAME.unpack_from(view, pos)
                pos += _FRAME.size
                deliver(key_of[agent], bytes(view[pos : pos + length]), now())
                pos += length
                delivered += 1


@dataclass(frozen=True)
class Result:
    rate: int
    seconds: float
    sent: int
    delivered: int
    written: int
    in_file: int
    dropped: int
    gaps_missing: int
    achieved_rate: float  # messages delivered per second of producer time
    queue_peak: int
    drain_s: float  # time from the last delivery to the file being closed
    recorder_cpu_s: float  # this process's CPU time (receiver + writer threads)
    file_bytes: int
    zero_loss: bool  # every message sent is in the file; no drop, no gap
    sustained: bool  # zero loss, rate reached, backlog under SUSTAINED_BACKLOG_S
    source: str = "pipe"
    baseline_delivered: int | None = None  # raw Zenoh subscriber's count, its own run (zenoh)
    baseline_rate: float | None = None  # the same per second of that run's producer time


def measure(source: Source, rate: int, *, seconds: float, agents: int, workdir: Path) -> Result:
    """One run at `rate`; the file is written in `workdir`."""
    path = workdir / f"bench-{rate}.mcap"
    cpu0 = time.process_time()
    with RunWriter(path, fsync=False) as writer:
        rec = Recorder(writer, classify=classify, header=header).start()
        report = source.run(rate_hz=rate, seconds=seconds, agents=agents, deliver=rec.on_sample)
        t_end = time.perf_counter()
        stats = rec.close()
        drain_s = time.perf_counter() - t_end
    cpu = time.process_time() - cpu0
    run = read_run(path)
    in_file = sum(c.message_count for c in run.channels if not c.derived)
    dropped = stats.dropped_queue_full + stats.dropped_after_close
    lossless = report.sent == report.delivered == stats.written == in_file and dropped == 0
    achieved = report.delivered / report.producer_s if report.producer_s > 0 else 0.0
    baseline = getattr(report, "baseline", None)
    baseline_s = getattr(report, "baseline_s", 0.0)  # the baseline's own run
    zero_loss = lossless and stats.gaps_missing == 0
    sustained = (
        zero_loss
        and achieved >= SUSTAINED_FRACTION * rate
        and stats.queue_high_water <= max(100, SUSTAINED_BACKLOG_S * rate)
    )
    return Result(
        rate=rate,
        seconds=seconds,
        sent=report.sent,
        delivered=report.delivered,
        written=stats.written,
        in_file=in_file,
        dropped=dropped,
        gaps_missing=stats.gaps_missing,
        achieved_rate=achieved,
        queue_peak=stats.queue_high_water,
        drain_s=drain_s,
        recorder_cpu_s=cpu,
        file_bytes=path.stat().st_size,
        zero_loss=zero_loss,
        sustained=sustained,
        source=source.name,
        baseline_delivered=baseline,
        baseline_rate=None if baseline is None or baseline_s <= 0 else baseline / baseline_s,
    )


def _table(results: list[Result]) -> str:
    cols = (
        "source",
        "rate",
        "sent",
        "in file",
        "dropped",
        "gaps",
        "achieved/s",
        "raw sub/s",
        "q peak",
        "drain s",
    )
    rows = [" ".join(f"{c:>10}" for c in cols) + "  cpu s     MB  zero loss  sustained"]
    for r in results:
        raw = (
            "-" if r.baseline_rate is None else f"{round(r.baseline_rate)} ({r.baseline_delivered})"
        )
        cells = (
            r.source,
            r.rate,
            r.sent,
            r.in_file,
            r.dropped,
            r.gaps_missing,
            round(r.achieved_rate),
            raw,
        )
        rows.append(
            " ".join(f"{c:>10}" for c in cells)
            + f" {r.queue_peak:>10} {r.drain_s:>10.3f}  {r.recorder_cpu_s:>5.2f} "
            f"{r.file_bytes / 1e6:>6.2f}"
            + f"  {'yes' if r.zero_loss else 'NO':>9}  {'yes' if r.sustained else 'no':>9}"
        )
    return "\n".join(rows)


def _summary(results: list[Result], source: str) -> dict[str, Any]:
    best = max((r.rate for r in results if r.zero_loss), default=0)
    sustained = max((r.rate for r in results if r.sustained), default=0)
    return {
        "source": source,
        "goal_rate": GOAL_RATE,
        "max_zero_loss_rate": best,
        "max_sustained_rate": sustained,
        "goal_met": sustained >= GOAL_RATE,
    }


def _run_source(
    name: str, rates: list[int], args: argparse.Namespace, workdir: Path
) -> list[Result]:
    def run_all(source: Source) -> list[Result]:
        return [
            measure(source, r, seconds=args.seconds, agents=args.agents, workdir=workdir)
            for r in rates
        ]

    if name == "pipe":
        return run_all(PipeSource())
    if name == "zenoh":
        with ZenohSource(fleet=FLEET, scenario_hash=SCENARIO_HASH) as source:
            return run_all(source)
    raise SystemExit(f"--sources: unknown source {name!r}; expected pipe or zenoh")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default=",".join(map(str, RATES)), help="msg/s, comma-separated")
    parser.add_argument("--seconds", type=float, default=3.0, help="duration of each rate")
    parser.add_argument("--agents", type=int, default=10, help="senders (one key each)")
    parser.add_argument(
        "--sources", default="pipe,zenoh", help="pipe and/or zenoh, comma-separated"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    rates = [int(r) for r in args.rates.split(",") if r]
    results: list[Result] = []
    summaries = []
    with tempfile.TemporaryDirectory(prefix="shapeform-bench-") as tmp:
        for name in (s for s in args.sources.split(",") if s):
            found = _run_source(name, rates, args, Path(tmp))
            results += found
            summaries.append(_summary(found, name))
    if args.json:
        print(json.dumps({"benchmark": "recorder", "sources": summaries,
                          "results": [asdict(r) for r in results]}, indent=2))  # fmt: skip
        return 0
    print(_table(results))
    for summary in summaries:
        verdict = "met" if summary["goal_met"] else "NOT met"
        print(
            f"{summary['source']}: highest rate with zero loss: "
            f"{summary['max_zero_loss_rate']} msg/s; "
            f"sustained (no backlog): {summary['max_sustained_rate']} msg/s; "
            f"goal {GOAL_RATE} msg/s {verdict}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
