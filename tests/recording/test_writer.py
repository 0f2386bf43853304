"""RunWriter: real MCAP files read back with mcap's own reader."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader
from shapeform.recording import ChannelError, RunWriter, WriterStateError, read_run
from shapeform.recording.names import (
    META_RUN,
    META_SCENARIO,
    SCENARIO_ATTACHMENT,
    SCENARIO_MEDIA_TYPE,
)

from tests.recorder.recorder_helpers import SCENARIO_TOML, STATE_SCHEMA, FakeClock, state_payload

T0 = 1_700_000_000_000_000_000
TOPICS = [f"shapeform/f1/agent/{i}/state" for i in (1, 2, 3)]
GAINS_SCHEMA = {"title": "shapeform.Gains", "type": "object"}


def _write_run(path, n_per_topic=40, clock=None):
    """Writes n messages per topic and a gains channel; returns what was written."""
    written = []
    with RunWriter(path, clock=clock or FakeClock()) as w:
        w.add_scenario(SCENARIO_TOML, "deadbeef")
        for topic in TOPICS:
            w.register_channel(topic, "shapeform.State", STATE_SCHEMA)
        w.register_channel("shapeform/f1/coordinator/gains", "shapeform.Gains", GAINS_SCHEMA)
        for seq in range(n_per_topic):
            for i, topic in enumerate(TOPICS, start=1):
                log = T0 + seq * 20_000_000 + i
                pub = log - 1_000 * i
                payload = state_payload(i, seq, t_ns=pub)
                w.write(topic, payload, log_time_ns=log, publish_time_ns=pub, sequence=seq)
                written.append((topic, log, pub, seq, payload))
        w.write(
            "shapeform/f1/coordinator/gains",
            b'{"tick":1}',
            log_time_ns=T0 + 5,
            publish_time_ns=T0 + 4,
            sequence=1,
        )
        written.append(("shapeform/f1/coordinator/gains", T0 + 5, T0 + 4, 1, b'{"tick":1}'))
    return sorted(written, key=lambda r: r[1])


def test_round_trip_with_mcap_reader(tmp_path):
    path = tmp_path / "run.mcap"
    written = _write_run(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert sorted(channels) == sorted([*TOPICS, "shapeform/f1/coordinator/gains"])
        for channel in channels.values():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert schema.name == json.loads(schema.data)["title"]
        assert summary.schemas[channels[TOPICS[0]].schema_id].name == "shapeform.State"
        counts = summary.statistics.channel_message_counts
        assert {channels[t].id: counts[channels[t].id] for t in TOPICS} == {
            channels[t].id: 40 for t in TOPICS
        }
        got = [
            (channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, channel, m in reader.iter_messages(log_time_order=True)
        ]
    assert got == written


def test_one_schema_record_shared_by_channels_of_a_type(tmp_path):
    path = tmp_path / "run.mcap"
    _write_run(path, n_per_topic=2)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert sorted(s.name for s in summary.schemas.values()) == [
        "shapeform.Gains",
        "shapeform.State",
    ]


def test_scenario_attachment_and_metadata(tmp_path):
    path = tmp_path / "run.mcap"
    _write_run(path, n_per_topic=1)
    with open(path, "rb") as f:
        reader = make_reader(f)
        attachments = list(reader.iter_attachments())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert [(a.name, a.media_type, a.data) for a in attachments] == [
        (SCENARIO_ATTACHMENT, SCENARIO_MEDIA_TYPE, SCENARIO_TOML.encode())
    ]
    assert metadata[META_SCENARIO]["name"] == "paper-e1"
    assert metadata[META_SCENARIO]["hash"] == "deadbeef"
    assert metadata[META_RUN]["message_count"] == "4"
    assert metadata[META_RUN]["channel_count"] == "4"
    run = read_run(path)
    assert run.scenario is not None
    assert (run.scenario.name, run.scenario.hash, run.scenario.toml_text) == (
        "paper-e1",
        "deadbeef",
        SCENARIO_TOML,
    )
    assert run.scenario.attachment_intact


def test_read_run_matches_what_was_written(tmp_path):
    path = tmp_path / "run.mcap"
    written = _write_run(path)
    run = read_run(path)
    assert not run.truncated and run.cut_notice() is None and run.unreadable_bytes == 0
    got = [
        (m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data) for m in run.iter_messages()
    ]
    assert got == written
    first = next(run.iter_messages(topics=[TOPICS[1]]))
    assert first.schema_name == "shapeform.State" and first.decoded["agent"] == 2
    assert run.channel(TOPICS[0]).message_count == 40


def test_a_chunk_is_closed_at_least_once_a_second(tmp_path):
    """2.5 s of injected clock, one message every 10 ms, 1 MiB chunks that never fill."""
    path = tmp_path / "run.mcap"
    clock = FakeClock()
    with RunWriter(path, clock=clock, flush_interval_ns=1_000_000_000) as w:
        w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
        for seq in range(250):
            w.write(
                TOPICS[0],
                state_payload(1, seq, t_ns=T0),
                log_time_ns=T0 + seq * 10_000_000,
                publish_time_ns=T0,
                sequence=seq,
            )
            clock.advance(10_000_000)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    for chunk in chunks:
        assert chunk.message_end_time - chunk.message_start_time <= 1_000_000_000
        assert chunk.compression == "zstd"


def test_flush_if_due_closes_the_open_chunk_without_a_write(tmp_path):
    path = tmp_path / "run.mcap"
    clock = FakeClock()
    w = RunWriter(path, clock=clock).start()
    w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
    w.write(TOPICS[0], b"{}", log_time_ns=T0, publish_time_ns=T0, sequence=0)
    size_before = path.stat().st_size
    assert not w.flush_if_due()
    clock.advance(600_000_000)
    assert w.flush_if_due()
    assert path.stat().st_size > size_before  # the chunk reached the file
    partial = read_run(path)
    assert partial.truncated and partial.message_count == 1
    w.close()
    assert not read_run(path).truncated


def test_an_exception_inside_the_block_still_closes_the_file(tmp_path):
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="boom"), RunWriter(path) as w:
        w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
        w.write(TOPICS[0], b"{}", log_time_ns=T0, publish_time_ns=T0, sequence=3)
        raise RuntimeError("boom")
    run = read_run(path)
    assert not run.truncated
    assert [m.sequence for m in run.iter_messages()] == [3]
    assert run.run["message_count"] == "1"


def test_failing_close_metadata_is_reported_not_fatal(tmp_path):
    path = tmp_path / "run.mcap"
    with RunWriter(path) as w:
        w.add_close_metadata("shapeform.gaps", lambda: 1 / 0)
        w.add_close_metadata("shapeform.extra", lambda: {"k": "v"})
    run = read_run(path)
    assert not run.truncated
    assert "ZeroDivisionError" in run.run["close_errors"]
    assert run.metadata["shapeform.extra"] == {"k": "v"}


def test_sequence_is_stored_modulo_2_32(tmp_path):
    path = tmp_path / "run.mcap"
    with RunWriter(path) as w:
        w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
        w.write(TOPICS[0], b"{}", log_time_ns=T0, publish_time_ns=T0, sequence=(1 << 32) + 5)
    assert [m.sequence for m in read_run(path).iter_messages()] == [5]


def test_register_channel_is_cached_per_topic(tmp_path):
    with RunWriter(tmp_path / "run.mcap") as w:
        first = w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
        assert w.register_channel(TOPICS[0], "shapeform.State", dict(STATE_SCHEMA)) == first
        assert w.register_channel(TOPICS[1], "shapeform.State", STATE_SCHEMA) != first
        assert w.channel_id(TOPICS[0]) == first


@pytest.mark.parametrize(
    ("action", "error", "match"),
    [
        (
            lambda w: w.register_channel(TOPICS[0], "shapeform.Other", {"type": "object"}),
            ChannelError,
            "registered with schema 'shapeform.State'",
        ),
        (
            lambda w: w.register_channel("k", "shapeform.X", None),
            ChannelError,
            "both schema_name and schema",
        ),
        (
            lambda w: w.write(
                "shapeform/f1/nope", b"{}", log_time_ns=1, publish_time_ns=1, sequence=0
            ),
            ChannelError,
            "has no channel",
        ),
        (
            lambda w: w.write(TOPICS[0], b"{}", log_time_ns=-1, publish_time_ns=1, sequence=0),
            ValueError,
            "times must be ns",
        ),
    ],
)
def test_bad_calls_raise_named_errors(tmp_path, action, error, match):
    with RunWriter(tmp_path / "run.mcap") as w:
        w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)
        with pytest.raises(error, match=match):
            action(w)


def test_use_after_close_raises(tmp_path):
    w = RunWriter(tmp_path / "run.mcap").start()
    w.close()
    w.close()  # idempotent
    with pytest.raises(WriterStateError, match="closed"):
        w.register_channel(TOPICS[0], "shapeform.State", STATE_SCHEMA)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"chunk_size": 0}, "chunk_size"),
        ({"flush_interval_ns": 2_000_000_000}, "at least once a second"),
    ],
)
def test_bad_options_raise(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        RunWriter(tmp_path / "run.mcap", **kwargs)


def test_the_scenario_is_durable_before_the_file_is_closed(tmp_path):
    path = tmp_path / "run.mcap"
    w = RunWriter(path).start()
    w.add_scenario(SCENARIO_TOML, "deadbeef")
    live = read_run(path)  # as after a kill right now
    assert (
        live.truncated
        and live.scenario.toml_text == SCENARIO_TOML
        and live.scenario.attachment_intact
    )
    w.close()


def test_recorder_needs_an_open_writer(tmp_path):
    from shapeform.recorder import Recorder

    w = RunWriter(tmp_path / "run.mcap")
    with pytest.raises(WriterStateError, match="started, open RunWriter"):
        Recorder(w, classify=lambda k: None, header=lambda p: None)
