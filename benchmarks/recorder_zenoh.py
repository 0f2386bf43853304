"""The Zenoh message source of ``benchmarks/recorder.py``: the record path on a real bus.

A Python router (``shapeform router``, its own process) on a free loopback port; a
producer process publishing real ``protocols`` State messages (congestion control
BLOCK, as ``runtime.bus.Publisher``) at the requested rate; in the benchmark process a
Zenoh subscriber on ``shapeform/<fleet>/**`` whose callback hands each sample to the
recorder exactly as ``recorder.process.SampleSink`` does. The baseline is measured
independently, in its own run at the same offered rate: the producer with only a process
whose subscriber counts (the raw Zenoh delivery rate on the same machine). With the
producer's congestion control BLOCK, a subscriber that does not keep up slows the
producer, so the achieved rates of the two runs can differ; counted alongside the
recorder (as before) the counter saw exactly what the recorder saw, and recorder / raw was
1 by construction.
"""

from __future__ import annotations

import multiprocessing as mp
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from types import TracebackType
from typing import Any

import zenoh
from shapeform.protocols import codec, keys, messages
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

__all__ = ["ZenohSource", "ZenohReport"]

Deliver = Callable[[str, bytes, int], object]
BATCH_PERIOD_S = 0.001
#: A delivery is over when no sample came for this long after the producer finished.
QUIET_S = 1.5
_END = struct.Struct("<Qd")  # messages sent, seconds spent sending


@dataclass(frozen=True)
class ZenohReport:
    sent: int
    delivered: int  # to the recorder
    producer_s: float
    baseline: int  # counted by the raw subscriber process, in its own run
    baseline_sent: int  # what the producer sent in that run
    baseline_s: float  # its sending time in that run


def _bus(endpoint: str) -> BusConfig:
    return BusConfig(mode="client", connect=(endpoint,))


def _produce(conn: Connection, endpoint: str, fleet: str, sha: str, rate_hz: float, seconds: float,
             agents: int) -> None:  # fmt: skip
    """Producer process: waits for "go", then publishes paced batches of States."""
    stamps = [codec.Stamper(keys.agent_sender(a), sha) for a in range(1, agents + 1)]
    state_keys = [keys.state_key(fleet, a) for a in range(1, agents + 1)]
    with open_session(_bus(endpoint), retry_s=10) as session:
        pubs = [
            session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
            for k in state_keys
        ]
        deadline = time.monotonic() + 10
        while not all(p.matching_status.matching for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.01)
        conn.send("ready")
        conn.recv()  # "go"
        total = int(rate_hz * seconds)
        sent, start = 0, time.perf_counter()
        while sent < total:
            due = min(total, int((time.perf_counter() - start) * rate_hz) + 1)
            for n in range(sent, due):
                i = n % agents
                msg = stamps[i].make(
                    messages.State, key=state_keys[i], tick=n // agents, agent=i + 1,
                    x=1.0 + 1e-4 * n, y=-2.0 - 1e-4 * n, vx=0.5, vy=-0.25, hold=False,
                )  # fmt: skip
                pubs[i].put(codec.encode(msg, validate=False))
            sent = due
            time.sleep(BATCH_PERIOD_S)
        conn.send_bytes(_END.pack(sent, time.perf_counter() - start))
        for p in pubs:
            p.undeclare()


def _count(conn: Connection, endpoint: str, fleet: str) -> None:
    """Baseline process: a subscriber that only counts; replies its count when asked."""
    count = [0]
    last = [time.monotonic()]

    def on_sample(_sample: zenoh.Sample) -> None:
        count[0] += 1
        last[0] = time.monotonic()

    with open_session(_bus(endpoint), retry_s=10) as session:
        sub = session.declare_subscriber(keys.fleet_wildcard(fleet), on_sample)
        conn.send("ready")
        expected = conn.recv()
        while count[0] < expected and time.monotonic() - last[0] < QUIET_S:
            time.sleep(0.05)
        conn.send(count[0])
        sub.undeclare()


def _free_endpoint() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


class ZenohSource:
    """Use as a ``with`` block: the router runs for the whole benchmark."""

    name = "zenoh"

    def __init__(self, *, fleet: str, scenario_hash: str) -> None:
        self.fleet = fleet
        self.sha = scenario_hash
        self.endpoint = _free_endpoint()
        self._router: subprocess.Popen[str] | None = None

    def __enter__(self) -> ZenohSource:
        self._router = subprocess.Popen(
            [sys.executable, "-m", "shapeform", "router", "--listen", self.endpoint],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
        )  # fmt: skip
        assert self._router.stdout is not None
        line = self._router.stdout.readline()
        if not line.startswith("router listening on"):
            raise RuntimeError(f"router on {self.endpoint} did not start: {line!r}")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        if self._router is not None:
            self._router.terminate()
            try:
                self._router.wait(10)
            except subprocess.TimeoutExpired:
                self._router.kill()

    def _producer(
        self, ctx: Any, rate_hz: float, seconds: float, agents: int
    ) -> tuple[Any, Connection]:
        ours, theirs = ctx.Pipe()
        args = (theirs, self.endpoint, self.fleet, self.sha, rate_hz, seconds, agents)
        return ctx.Process(target=_produce, daemon=True, args=args), ours

    def run_baseline(
        self, *, rate_hz: float, seconds: float, agents: int
    ) -> tuple[int, int, float]:
        """The producer with only the counting subscriber: (counted, sent, producer s)."""
        ctx = mp.get_context("spawn")
        base_ours, base_theirs = ctx.Pipe()
        baseline = ctx.Process(
            target=_count, args=(base_theirs, self.endpoint, self.fleet), daemon=True
        )
        producer, prod_ours = self._producer(ctx, rate_hz, seconds, agents)
        try:
            baseline.start()
            if base_ours.recv() != "ready":
                raise RuntimeError("baseline subscriber did not start")
            producer.start()
            if prod_ours.recv() != "ready":
                raise RuntimeError("producer did not start")
            time.sleep(0.5)  # the subscription propagated to the router
            prod_ours.send("go")
            sent, producer_s = _END.unpack(prod_ours.recv_bytes())
            base_ours.send(sent)
            return base_ours.recv(), sent, producer_s
        finally:
            for proc in (producer, baseline):
                proc.join(10)
                if proc.is_alive():
                    proc.kill()

    def run(self, *, rate_hz: float, seconds: float, agents: int, deliver: Deliver) -> ZenohReport:
        """The recorder's run (its subscriber alone), then the baseline's own run."""
        ctx = mp.get_context("spawn")
        producer, prod_ours = self._producer(ctx, rate_hz, seconds, agents)
        delivered = [0]
        last = [time.monotonic()]
        lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:  # as recorder.process.SampleSink
            deliver(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
            with lock:
                delivered[0] += 1
            last[0] = time.monotonic()

        try:
            with open_session(_bus(self.endpoint), retry_s=10) as session:
                sub = session.declare_subscriber(keys.fleet_wildcard(self.fleet), on_sample)
                producer.start()
                if prod_ours.recv() != "ready":
                    raise RuntimeError("producer did not start")
                time.sleep(0.5)  # the subscription propagated to the router
                prod_ours.send("go")
                sent, producer_s = _END.unpack(prod_ours.recv_bytes())
                while delivered[0] < sent and time.monotonic() - last[0] < QUIET_S:
                    time.sleep(0.05)
                sub.undeclare()
        finally:
            producer.join(10)
            if producer.is_alive():
                producer.kill()
        counted, base_sent, base_s = self.run_baseline(
            rate_hz=rate_hz, seconds=seconds, agents=agents
        )
        return ZenohReport(sent, delivered[0], producer_s, counted, base_sent, base_s)
