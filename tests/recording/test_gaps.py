"""Per-sender sequence gap counting (pure logic)."""

from __future__ import annotations

import pytest
from shapeform.recording import GapCounter, GapReport


def _feed(counter, sender, boot, seqs):
    return [counter.observe(sender, boot, s) for s in seqs]


def _stream(report, sender, boot):
    return next(s for s in report.streams if (s.sender, s.boot) == (sender, boot))


def test_in_order_stream_has_no_gaps():
    c = GapCounter()
    _feed(c, "agent/1", "b1", range(100))
    s = _stream(c.report(), "agent/1", "b1")
    assert (s.received, s.missing, s.gap_events, s.first_sequence, s.last_sequence) == (
        100,
        0,
        0,
        0,
        99,
    )


def test_first_message_sets_the_baseline():
    c = GapCounter()
    _feed(c, "agent/1", "b1", [500, 501, 502])
    assert c.report().missing_total == 0


def test_gaps_are_counted_in_messages_and_events():
    c = GapCounter()
    assert _feed(c, "agent/1", "b1", [0, 1, 4, 5, 9]) == [0, 0, 2, 0, 3]
    s = _stream(c.report(), "agent/1", "b1")
    assert (s.missing, s.gap_events, s.received) == (5, 2, 5)
    assert c.missing_total == 5


def test_late_arrival_is_taken_back_duplicate_is_stale():
    c = GapCounter()
    _feed(c, "agent/1", "b1", [0, 1, 3, 2, 2, 3])
    s = _stream(c.report(), "agent/1", "b1")
    assert (s.missing, s.late, s.stale) == (0, 1, 2)
    assert c.missing_total == 0


def test_restart_with_new_boot_is_not_a_gap():
    c = GapCounter()
    _feed(c, "agent/1", "boot-a", range(50))
    _feed(c, "agent/1", "boot-b", range(10))  # the process restarted: sequence from 0
    report = c.report()
    assert report.missing_total == 0 and report.restarts == 1
    assert [s.boot for s in report.streams] == ["boot-a", "boot-b"]


def test_senders_are_independent():
    c = GapCounter()
    for seq in range(10):
        c.observe("agent/1", "b", seq)
        if seq % 2 == 0:
            c.observe("agent/2", "b", seq)
    report = c.report()
    assert _stream(report, "agent/1", "b").missing == 0
    assert _stream(report, "agent/2", "b").missing == 4


def test_window_bounds_what_can_be_taken_back():
    c = GapCounter(window=3)
    _feed(c, "s", "b", [0, 10])  # 9 missing, more than the window: not tracked
    _feed(c, "s", "b", [5])
    s = _stream(c.report(), "s", "b")
    assert (s.missing, s.late, s.stale) == (9, 0, 1)


def test_report_round_trips_through_metadata():
    c = GapCounter()
    _feed(c, "agent/1", "b1", [0, 2, 3])
    _feed(c, "agent/2", "b9", [7, 8, 12])
    report = c.report()
    meta = report.to_metadata()
    assert (
        meta["missing_total"] == "4" and meta["gap_events_total"] == "2" and meta["senders"] == "2"
    )
    assert all(isinstance(v, str) for v in meta.values())
    assert GapReport.from_metadata(meta) == report


def test_negative_sequence_is_refused():
    with pytest.raises(ValueError, match="sender 'agent/1': sequence must be >= 0, found -1"):
        GapCounter().observe("agent/1", "b", -1)


def test_sequences_are_counted_per_key():
    """protocols numbers messages per sender and key: interleaved keys are not gaps."""
    c = GapCounter()
    for seq in range(20):
        c.observe("agent-1", 7, seq, key="shapeform/f/agent/1/state")
        c.observe("agent-1", 7, seq, key="shapeform/f/agent/1/cmd")
    c.observe("agent-1", 7, 25, key="shapeform/f/agent/1/cmd")
    report = c.report()
    assert report.missing_total == 5 and report.restarts == 0
    assert [(s.key, s.missing) for s in report.streams] == [
        ("shapeform/f/agent/1/cmd", 5),
        ("shapeform/f/agent/1/state", 0),
    ]
    assert report.streams[0].boot == "7"
