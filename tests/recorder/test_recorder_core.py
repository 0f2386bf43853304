"""Recorder core: queue + writer thread, classification, malformed payloads, gaps, views."""

from __future__ import annotations

import json
import threading
import time

import pytest
from shapeform.recorder import Recorder
from shapeform.recording import PoseTracker, RunWriter, WriterStateError, foxglove, read_run

from tests.recorder.recorder_helpers import (
    FakeClock,
    classify,
    header,
    position_of,
    state_payload,
)
from tests.recording.foxglove_decode import read_views

T0 = 1_700_000_000_000_000_000
FLEET = "shapeform/f1"
WAIT_S = 10.0


def _key(agent):
    return f"{FLEET}/agent/{agent}/state"


def test_every_sample_is_recorded_with_sender_time_and_sequence(tmp_path):
    path = tmp_path / "run.mcap"
    with RunWriter(path) as w, Recorder(w, classify=classify, header=header) as rec:
        for seq in range(100):
            for agent in (1, 2):
                rec.on_sample(
                    _key(agent), state_payload(agent, seq, t_ns=T0 + seq), T0 + 10 * seq + agent
                )
    run = read_run(path)
    got = [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence) for m in run.iter_messages()]
    expected = [(_key(a), T0 + 10 * s + a, T0 + s, s) for s in range(100) for a in (1, 2)]
    assert got == expected
    assert run.run["received"] == "200" and run.run["malformed"] == "0"
    assert run.gaps.missing_total == 0


def test_malformed_and_unclassified_samples_are_recorded_raw_and_counted(tmp_path):
    path = tmp_path / "run.mcap"

    def fussy_header(payload):
        if payload == b"raise":
            raise ValueError("bad")
        found = header(payload)
        if found and found[1] == 99:
            return found[0], -1, found[2], found[3]  # out of range: malformed
        return found

    with RunWriter(path) as w, Recorder(w, classify=classify, header=fussy_header) as rec:
        rec.on_sample(_key(1), b"{not json", T0 + 1)
        rec.on_sample(_key(1), b"raise", T0 + 2)
        rec.on_sample(_key(1), state_payload(1, 99, t_ns=T0), T0 + 3)
        rec.on_sample(f"{FLEET}/mystery", b"\x00\x01", T0 + 4)
        rec.on_sample(_key(1), state_payload(1, 5, t_ns=T0), T0 + 5)
        stats = rec.close()
    assert (stats.written, stats.malformed, stats.unclassified) == (5, 3, 1)
    run = read_run(path)
    messages = list(run.iter_messages())
    assert [m.data for m in messages][:2] == [b"{not json", b"raise"]
    for m in messages[:3]:  # MCAP's "not available": publish time = log time, sequence 0
        assert (m.publish_time_ns, m.sequence) == (m.log_time_ns, 0)
    assert messages[0].decoded is None
    mystery = run.channel(f"{FLEET}/mystery")
    assert mystery.schema_name is None and mystery.metadata == {"shapeform.unclassified": "true"}
    assert messages[4].sequence == 5
    assert run.run["malformed"] == "3" and run.run["unclassified"] == "1"


def test_gaps_reach_the_file(tmp_path):
    path = tmp_path / "run.mcap"
    with RunWriter(path) as w, Recorder(w, classify=classify, header=header) as rec:
        for seq in [0, 1, 2, 5, 6]:  # 3 and 4 lost
            rec.on_sample(_key(1), state_payload(1, seq, t_ns=T0 + seq), T0 + seq)
        for seq in [0, 1]:  # agent 2 restarted: a new boot, not a gap
            rec.on_sample(_key(2), state_payload(2, 40 + seq, t_ns=T0, boot="a"), T0 + 10 + seq)
            rec.on_sample(_key(2), state_payload(2, seq, t_ns=T0, boot="b"), T0 + 20 + seq)
    gaps = read_run(path).gaps
    assert gaps.missing_total == 2 and gaps.gap_events_total == 1 and gaps.restarts == 1


def test_on_sample_is_thread_safe(tmp_path):
    path = tmp_path / "run.mcap"
    threads, per_thread = 8, 500
    with RunWriter(path) as w, Recorder(w, classify=classify, header=header) as rec:

        def produce(agent):
            for seq in range(per_thread):
                rec.on_sample(_key(agent), state_payload(agent, seq, t_ns=T0), time.time_ns())

        workers = [threading.Thread(target=produce, args=(a,)) for a in range(1, threads + 1)]
        for t in workers:
            t.start()
        for t in workers:
            t.join(WAIT_S)
        stats = rec.close()
    assert stats.written == threads * per_thread and stats.dropped_queue_full == 0
    run = read_run(path)
    assert run.message_count == threads * per_thread
    for agent in range(1, threads + 1):
        seqs = [m.sequence for m in run.iter_messages(topics=[_key(agent)])]
        assert sorted(seqs) == list(range(per_thread))
    assert run.gaps.missing_total == 0


def test_a_full_queue_drops_and_counts(tmp_path):
    path = tmp_path / "run.mcap"
    w = RunWriter(path).start()
    rec = Recorder(w, classify=classify, header=header, max_queue=10)  # not started: nothing drains
    accepted = [rec.on_sample(_key(1), state_payload(1, s, t_ns=T0), T0 + s) for s in range(25)]
    assert accepted.count(True) == 10
    stats = rec.close()
    assert (stats.written, stats.dropped_queue_full) == (10, 15)
    assert not rec.on_sample(_key(1), b"{}", T0)
    assert rec.stats().dropped_after_close == 1
    assert read_run(path).run["dropped_queue_full"] == "15"


def test_an_idle_recorder_still_closes_chunks(tmp_path):
    path = tmp_path / "run.mcap"
    clock = FakeClock()
    w = RunWriter(path, clock=clock).start()
    with Recorder(w, classify=classify, header=header, idle_s=0.01) as rec:
        rec.on_sample(_key(1), state_payload(1, 0, t_ns=T0), T0)
        clock.advance(2_000_000_000)  # no more samples: the idle wake-up must flush
        deadline = time.monotonic() + WAIT_S
        while read_run(path).message_count == 0:
            assert time.monotonic() < deadline, "chunk not flushed by the idle writer thread"
            time.sleep(0.01)
    assert read_run(path).message_count == 1


def test_writer_thread_failure_is_raised_at_close_and_the_file_closed(tmp_path):
    path = tmp_path / "run.mcap"

    def bad_classify(key):
        if key.endswith("/bad"):
            return "shapeform.Bad", {"not-json": object()}
        return classify(key)

    w = RunWriter(path).start()
    rec = Recorder(w, classify=bad_classify, header=header).start()
    rec.on_sample(_key(1), state_payload(1, 0, t_ns=T0), T0)
    rec.on_sample(f"{FLEET}/bad", b"{}", T0 + 1)
    with pytest.raises(WriterStateError, match="writer thread failed"):
        rec.close()
    run = read_run(path)
    assert not run.truncated and run.message_count == 1


def test_foxglove_views_come_from_state_messages(tmp_path):
    path = tmp_path / "run.mcap"
    feed = PoseTracker(position_of, edges=[(1, 2), (2, 3), (1, 3)], period_ns=100_000_000)
    with RunWriter(path) as w, Recorder(w, classify=classify, header=header, positions=feed) as rec:
        for tick in range(20):  # 20 ticks of 50 ms, three agents
            for agent in (1, 2, 3):
                rec.on_sample(
                    _key(agent), state_payload(agent, tick, t_ns=T0), T0 + tick * 50_000_000 + agent
                )
        rec.on_sample(
            _key(1),
            json.dumps(
                {
                    "t_ns": 1,
                    "seq": 20,
                    "sender": "agent/1",
                    "boot": "boot-a",
                    "agent": 1,
                    "x": "nan?",
                }
            ).encode(),
            T0 + 10**9,
        )
    run = read_run(path)
    poses = run.channel("foxglove/poses")
    graph = run.channel("foxglove/graph")
    assert (poses.schema_name, graph.schema_name) == (
        "foxglove.PosesInFrame",
        "foxglove.SceneUpdate",
    )
    assert poses.derived and graph.derived and poses.message_encoding == "protobuf"
    assert poses.message_count == 10  # one per 100 ms of log time
    views = read_views(path)  # the mcap reader, decoding with the schemas in the file
    last = views["foxglove/poses"][-1]
    assert [p.position.y for p in last.poses] == [1.25, 2.5, 3.75]  # north = state x
    edges = views["foxglove/graph"][-1].entities[0]
    assert edges.id == "formation-edges" and len(edges.lines[0].points) == 6
    assert run.run["position_errors"] == "1"


def test_schemas_of_the_views_are_stored_for_foxglove(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    feed = PoseTracker(position_of)
    with RunWriter(path) as w, Recorder(w, classify=classify, header=header, positions=feed) as rec:
        rec.on_sample(_key(1), state_payload(1, 0, t_ns=T0), T0)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schema = next(s for s in summary.schemas.values() if s.name == "foxglove.PosesInFrame")
    assert schema.encoding == "protobuf"
    assert schema.data == foxglove.POSES_IN_FRAME.data  # the SDK's own descriptor
    assert "foxglove/graph" not in {c.topic for c in summary.channels.values()}  # no edges given
