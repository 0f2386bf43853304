"""Per-sender sequence gap counting: messages lost between a sender and the recorder.

Pure logic, no I/O. A *stream* is one (sender, key, boot): senders number their messages
per key (protocols: "per-sender, per-key sequence number ... per boot"), and every process
start draws a new boot id and restarts its numbers, so a new boot is a restart, never a
gap. `key` may be left empty for senders with one sequence over all keys.

Within a stream, the first message received sets the baseline (the recorder may start
after the sender; what came before is not counted). Then a message with sequence `s` and
highest sequence seen so far `h`:

* ``s == h + 1``: in order;
* ``s > h + 1``: ``s - h - 1`` messages are counted *missing* (one *gap event*);
* ``s <= h``: if `s` was counted missing, it arrived *late*: it is no longer missing;
  otherwise it is *stale* (a duplicate, or older than the baseline).

Missing sequence numbers are remembered individually up to `window` per stream, so late
arrivals can be taken back; older ones stay counted as missing.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

from shapeform.recording.errors import RecordConfigError

__all__ = ["GapCounter", "GapReport", "StreamGaps", "DEFAULT_WINDOW"]

#: Missing sequence numbers remembered per stream for late arrivals.
DEFAULT_WINDOW = 4096


@dataclass(frozen=True)
class StreamGaps:
    """Counts of one (sender, key, boot) stream."""

    sender: str
    key: str
    boot: str
    first_sequence: int
    last_sequence: int  # highest sequence received
    received: int
    missing: int
    gap_events: int
    late: int
    stale: int


@dataclass(frozen=True)
class GapReport:
    """All streams, ordered by sender and key, then first appearance."""

    streams: tuple[StreamGaps, ...]

    @property
    def missing_total(self) -> int:
        return sum(s.missing for s in self.streams)

    @property
    def gap_events_total(self) -> int:
        return sum(s.gap_events for s in self.streams)

    @property
    def restarts(self) -> int:
        """New boots seen after a sender's first: restarts, not gaps."""
        return len({(s.sender, s.boot) for s in self.streams}) - len(
            {s.sender for s in self.streams}
        )

    def to_metadata(self) -> dict[str, str]:
        """The ``shapeform.gaps`` metadata map (decimal strings, streams as JSON)."""
        return {
            "missing_total": str(self.missing_total),
            "gap_events_total": str(self.gap_events_total),
            "late_total": str(sum(s.late for s in self.streams)),
            "stale_total": str(sum(s.stale for s in self.streams)),
            "senders": str(len({s.sender for s in self.streams})),
            "restarts": str(self.restarts),
            "streams": json.dumps([asdict(s) for s in self.streams], separators=(",", ":")),
        }

    @classmethod
    def from_metadata(cls, data: Mapping[str, str]) -> GapReport:
        """Inverse of `to_metadata`."""
        rows = json.loads(data.get("streams", "[]"))
        return cls(tuple(StreamGaps(**row) for row in rows))


@dataclass
class _Stream:
    first: int
    last: int
    received: int = 1
    missing: int = 0
    gap_events: int = 0
    late: int = 0
    stale: int = 0
    pending: set[int] = field(default_factory=set)


class GapCounter:
    """Counts sequence gaps per (sender, key, boot). Not thread-safe (one writer thread),
    except `missing_total`."""

    def __init__(self, *, window: int = DEFAULT_WINDOW) -> None:
        if window < 0:
            raise RecordConfigError(f"window must be >= 0, found {window}")
        self._window = window
        self._streams: dict[tuple[str, str, str | int], _Stream] = {}
        self._missing_total = 0

    @property
    def missing_total(self) -> int:
        """Messages currently counted missing, over all streams (safe to read from any
        thread)."""
        return self._missing_total

    def observe(self, sender: str, boot: str | int, sequence: int, *, key: str = "") -> int:
        """Records one message; returns how many messages it revealed as missing."""
        if sequence < 0:
            raise RecordConfigError(f"sender {sender!r}: sequence must be >= 0, found {sequence}")
        ident = (sender, key, boot)
        stream = self._streams.get(ident)
        if stream is None:
            self._streams[ident] = _Stream(first=sequence, last=sequence)
            return 0
        stream.received += 1
        expected = stream.last + 1
        if sequence == expected:
            stream.last = sequence
            return 0
        if sequence > expected:
            return self._gap(stream, expected, sequence)
        if sequence in stream.pending:
            stream.pending.discard(sequence)
            stream.missing -= 1
            stream.late += 1
            self._missing_total -= 1
        else:
            stream.stale += 1
        return 0

    def _gap(self, stream: _Stream, expected: int, sequence: int) -> int:
        lost = sequence - expected
        stream.missing += lost
        self._missing_total += lost
        stream.gap_events += 1
        stream.last = sequence
        if lost <= self._window:
            stream.pending.update(range(expected, sequence))
            if len(stream.pending) > self._window:  # forget the oldest
                stream.pending = set(sorted(stream.pending)[-self._window :])
        return lost

    def report(self) -> GapReport:
        """A snapshot of every stream's counts."""
        rows = [
            StreamGaps(
                sender=sender,
                key=key,
                boot=str(boot),
                first_sequence=s.first,
                last_sequence=s.last,
                received=s.received,
                missing=s.missing,
                gap_events=s.gap_events,
                late=s.late,
                stale=s.stale,
            )
            for (sender, key, boot), s in self._streams.items()
        ]
        rows.sort(key=lambda r: (r.sender, r.key))  # stable: boots keep their order
        return GapReport(tuple(rows))
