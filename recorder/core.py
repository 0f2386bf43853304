"""`Recorder`: records every bus sample into a `RunWriter`, off the bus callback thread.

The bus glue calls `on_sample(key, payload, recv_ns)` from the Zenoh callback thread(s).
That call only puts the sample on a queue (bounded; a full queue drops and counts) and
returns; one writer thread turns samples into MCAP messages (DESIGN.md §3, "MCAP"):

* the channel of a key is made on first sight from `classify(key)` ->
  ``(type name "shapeform.<Type>", JSON schema)``; a key `classify` does not know
  (None) is recorded raw on a channel without a schema, marked
  ``shapeform.unclassified``, and counted;
* `header(payload)` -> ``(publish_time_ns, sequence, sender, boot)`` gives the publish
  time and sequence of the message and feeds the gap counter (per sender, key and
  boot). A payload whose header cannot be read (None, an exception, or out-of-range
  numbers) is *still recorded*, raw, on its key's channel, with publish time = log time
  and sequence 0 (MCAP's "not available" values), and counted as malformed: the file
  holds everything received; readers decode it leniently;
* with a `PoseTracker`, the State messages also feed the Foxglove view channels.

`close()` stops accepting samples, drains the queue, writes ``shapeform.gaps`` and the
counters into ``shapeform.run``, and closes the writer (summary and footer).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from shapeform.recording.errors import RecordConfigError, WriterStateError
from shapeform.recording.gaps import DEFAULT_WINDOW, GapCounter
from shapeform.recording.names import (
    CHANNEL_META_DERIVED,
    CHANNEL_META_UNCLASSIFIED,
    META_GAPS,
    META_RUN,
)
from shapeform.recording.positions import DerivedMessage, PoseTracker
from shapeform.recording.writer import RunWriter

__all__ = [
    "Recorder",
    "RecorderStats",
    "Classifier",
    "HeaderReader",
    "DEFAULT_MAX_QUEUE",
]

#: ``key -> (schema name, JSON schema dict)``, or None for a key of unknown type.
Classifier = Callable[[str], tuple[str, Mapping[str, Any]] | None]
#: ``payload -> (publish_time_ns since the Unix epoch, sequence, sender, boot)``, or None.
#: Sequences are counted per (sender, key, boot) (protocols numbers them per key).
HeaderReader = Callable[[bytes], tuple[int, int, str, str | int] | None]

#: Samples the queue holds before `on_sample` drops (about 50 MB of State messages with
#: Python's per-object overhead; 1.3 s at 100k msg/s).
DEFAULT_MAX_QUEUE = 1 << 17

_U64 = 1 << 64
_STOP = object()


@dataclass(frozen=True)
class RecorderStats:
    """Counters of a recorder. ``received = written + queued`` while running."""

    received: int  # samples accepted by on_sample
    written: int  # bus samples written to the file
    queued: int
    dropped_queue_full: int
    dropped_after_close: int
    malformed: int  # written raw: header unreadable
    unclassified: int  # written raw: key of unknown type
    derived: int  # Foxglove view messages written
    gaps_missing: int  # per-sender sequence gaps, messages
    queue_high_water: int


@dataclass(frozen=True)
class _Route:
    channel_id: int
    classified: bool
    positions: bool


class Recorder:
    """Records samples into `writer` from a writer thread. Use as a context manager.

    Args:
        writer: a started `RunWriter`; the recorder closes it in `close()`.
        classify: see `Classifier`.
        header: see `HeaderReader`.
        positions: optional Foxglove view (`recording.positions.pose_tracker`).
        clock: receive-time clock (ns since the Unix epoch) for `on_sample` without
            `recv_ns`.
        max_queue: samples queued before `on_sample` drops.
        idle_s: writer-thread wake-up period when idle (closes due chunks).
    """

    def __init__(
        self,
        writer: RunWriter,
        *,
        classify: Classifier,
        header: HeaderReader,
        positions: PoseTracker | None = None,
        clock: Callable[[], int] = time.time_ns,
        max_queue: int = DEFAULT_MAX_QUEUE,
        idle_s: float = 0.1,
        gap_window: int = DEFAULT_WINDOW,
    ) -> None:
        if max_queue <= 0:
            raise RecordConfigError(f"max_queue must be > 0 samples, found {max_queue}")
        if not writer.is_open:
            raise WriterStateError("Recorder needs a started, open RunWriter")
        self._writer = writer
        self._classify = classify
        self._header = header
        self._tracker = positions
        self._clock = clock
        self._max_queue = max_queue
        self._idle_s = idle_s
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._gaps = GapCounter(window=gap_window)
        self._routes: dict[str, _Route] = {}
        self._derived_ids: dict[str, int] = {}
        self._derived_seq: dict[str, int] = {}
        self._drop_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._accepting = True
        self._closed = False
        self._failure: BaseException | None = None
        self._processed = 0
        self._dropped_full = 0
        self._dropped_closed = 0
        self._malformed = 0
        self._unclassified = 0
        self._derived = 0
        self._high_water = 0
        writer.add_close_metadata(META_GAPS, lambda: self._gaps.report().to_metadata())
        writer.add_close_metadata(META_RUN, self._run_fields)

    # -- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> Recorder:
        """Starts the writer thread."""
        if self._thread is not None or self._closed:
            raise WriterStateError("Recorder.start() called twice, or after close()")
        self._thread = threading.Thread(target=self._run, name="shapeform-recorder", daemon=True)
        self._thread.start()
        return self

    def close(self, *, timeout_s: float | None = None) -> RecorderStats:
        """Stops accepting, drains the queue, closes the writer; returns the final counts.

        Raises `WriterStateError` (after closing the file as well as it can) if the
        writer thread failed, or did not drain within `timeout_s`.
        """
        if self._closed:
            return self.stats()
        self._closed = True
        self._accepting = False
        thread = self._thread
        if thread is None:
            self._drain_inline()
        else:
            self._queue.put(_STOP)
            thread.join(timeout_s)
            if thread.is_alive():
                raise WriterStateError(f"recorder writer thread did not drain within {timeout_s} s")
        self._writer.close()
        if self._failure is not None:
            raise WriterStateError(
                f"recorder writer thread failed: {self._failure!r}"
            ) from self._failure
        return self.stats()

    def _drain_inline(self) -> None:
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is not _STOP:
                self._process(*item)

    # -- the bus side -------------------------------------------------------------------

    def on_sample(self, key: str, payload: bytes, recv_ns: int | None = None) -> bool:
        """Queues one sample; thread-safe and non-blocking. Returns False if dropped.

        Args:
            key: the sample's key expression (becomes the channel topic).
            payload: the sample's bytes.
            recv_ns: receive time, ns since the Unix epoch (default: the clock now).
        """
        q = self._queue
        depth = q.qsize()
        if not self._accepting or depth >= self._max_queue:
            with self._drop_lock:
                if self._accepting:
                    self._dropped_full += 1
                else:
                    self._dropped_closed += 1
            return False
        q.put((key, payload, self._clock() if recv_ns is None else recv_ns))
        if depth >= self._high_water:
            self._high_water = depth + 1
        return True

    # -- the writer thread ----------------------------------------------------------------

    def _run(self) -> None:
        q, idle, writer = self._queue, self._idle_s, self._writer
        try:
            while True:
                try:
                    item = q.get(timeout=idle)
                except queue.Empty:
                    writer.flush_if_due()
                    continue
                if item is _STOP:
                    return
                self._process(*item)
        except BaseException as exc:  # surfaced by close()
            self._failure = exc
            self._accepting = False

    def _process(self, key: str, payload: bytes, recv_ns: int) -> None:
        route = self._routes.get(key)
        if route is None:
            route = self._route(key)
        publish_ns, sequence, ok = recv_ns, 0, route.classified
        if route.classified:
            publish_ns, sequence, ok = self._stamp(key, payload, recv_ns)
        else:
            self._unclassified += 1
        self._writer.write_to(
            route.channel_id,
            payload,
            log_time_ns=recv_ns,
            publish_time_ns=publish_ns,
            sequence=sequence,
        )
        self._processed += 1
        tracker = self._tracker
        if ok and route.positions and tracker is not None:
            for message in tracker.observe(key, payload, recv_ns):
                self._write_derived(tracker, message)

    def _stamp(self, key: str, payload: bytes, recv_ns: int) -> tuple[int, int, bool]:
        try:
            found = self._header(payload)
        except Exception:
            found = None
        if found is not None:
            publish_ns, sequence, sender, boot = found
            if (
                type(publish_ns) is int
                and type(sequence) is int
                and 0 <= publish_ns < _U64
                and sequence >= 0
            ):
                self._gaps.observe(sender, boot, sequence, key=key)
                return publish_ns, sequence, True
        self._malformed += 1
        return recv_ns, 0, False

    def _route(self, key: str) -> _Route:
        try:
            found = self._classify(key)
        except Exception:
            found = None
        if found is None:
            channel_id = self._writer.register_channel(
                key, None, None, metadata={CHANNEL_META_UNCLASSIFIED: "true"}
            )
            route = _Route(channel_id, classified=False, positions=False)
        else:
            name, schema = found
            channel_id = self._writer.register_channel(key, name, schema)
            wants = self._tracker is not None and name == self._tracker.type_name
            route = _Route(channel_id, classified=True, positions=wants)
        self._routes[key] = route
        return route

    def _write_derived(self, tracker: PoseTracker, message: DerivedMessage) -> None:
        channel_id = self._derived_ids.get(message.topic)
        if channel_id is None:
            for topic, schema in tracker.schemas():
                if topic == message.topic:
                    channel_id = self._writer.register_encoded_channel(
                        topic,
                        schema_name=schema.name,
                        schema_encoding=schema.encoding,
                        schema_data=schema.data,
                        message_encoding=schema.message_encoding,
                        metadata={CHANNEL_META_DERIVED: "true"},
                    )
                    self._derived_ids[topic] = channel_id
        if channel_id is None:
            return
        self._derived += 1
        sequence = self._derived_seq.get(message.topic, 0) + 1
        self._derived_seq[message.topic] = sequence
        self._writer.write_to(
            channel_id,
            message.payload,
            log_time_ns=message.time_ns,
            publish_time_ns=message.time_ns,
            sequence=sequence,
        )

    # -- counters -------------------------------------------------------------------------

    def stats(self) -> RecorderStats:
        """A snapshot of the counters (exact after `close()`)."""
        queued = self._queue.qsize()
        return RecorderStats(
            received=self._processed + queued,
            written=self._processed,
            queued=queued,
            dropped_queue_full=self._dropped_full,
            dropped_after_close=self._dropped_closed,
            malformed=self._malformed,
            unclassified=self._unclassified,
            derived=self._derived,
            gaps_missing=self._gaps.missing_total,
            queue_high_water=self._high_water,
        )

    def _run_fields(self) -> dict[str, str]:
        s = self.stats()
        fields = {
            "received": s.written,
            "dropped_queue_full": s.dropped_queue_full,
            "dropped_after_close": s.dropped_after_close,
            "malformed": s.malformed,
            "unclassified": s.unclassified,
            "derived": s.derived,
            "queue_high_water": s.queue_high_water,
        }
        if self._tracker is not None:
            fields["position_errors"] = self._tracker.extract_errors
        return {k: str(v) for k, v in fields.items()}
