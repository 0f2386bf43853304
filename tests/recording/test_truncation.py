"""Cut files: truncated at many offsets, and real recorder processes killed or stopped."""

from __future__ import annotations

import os
import signal

import pytest
from mcap.reader import make_reader
from shapeform.recording import NotAnMcapFileError, RunWriter, read_run

from tests.helpers import PYTHON, wait_until
from tests.recorder.recorder_helpers import SCENARIO_TOML, STATE_SCHEMA, state_payload

T0 = 1_700_000_000_000_000_000
TOPIC = "shapeform/f1/agent/1/state"
CHILD_TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """A complete file with many small chunks; returns (bytes, chunk indexes, messages)."""
    path = tmp_path_factory.mktemp("whole") / "run.mcap"
    with RunWriter(path, chunk_size=2048) as w:
        w.add_scenario(SCENARIO_TOML, "cafe")
        w.register_channel(TOPIC, "shapeform.State", STATE_SCHEMA)
        for seq in range(300):
            t = T0 + seq * 1_000_000
            w.write(
                TOPIC,
                state_payload(1, seq, t_ns=t - 5),
                log_time_ns=t,
                publish_time_ns=t - 5,
                sequence=seq,
            )
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    return data, chunks


def _cut_offsets(data, chunks):
    offsets = {0, 3, 8, 12, 30, len(data) - 1, len(data) - 8, len(data) - 20}
    for c in chunks[::3]:
        start, end = c.chunk_start_offset, c.chunk_start_offset + c.chunk_length
        offsets |= {start, start + 1, start + 9, (start + end) // 2, end - 1, end, end + 5}
    last = chunks[-1]
    offsets.add(last.chunk_start_offset + last.chunk_length + last.message_index_length + 40)
    return sorted(o for o in offsets if 0 <= o < len(data))


def test_truncated_files_yield_every_complete_chunk(whole, tmp_path):
    data, chunks = whole
    for offset in _cut_offsets(data, chunks):
        path = tmp_path / f"cut-{offset}.mcap"
        path.write_bytes(data[:offset])
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= offset]
        expected = [
            seq
            for seq in range(300)
            if any(
                c.message_start_time <= T0 + seq * 1_000_000 <= c.message_end_time for c in complete
            )
        ]
        run = read_run(path)
        got = list(run.iter_messages())
        assert run.truncated, offset
        assert [m.sequence for m in got] == expected, offset
        assert all(
            m.log_time_ns == T0 + m.sequence * 1_000_000 and m.publish_time_ns == m.log_time_ns - 5
            for m in got
        )
        assert run.message_count == len(expected)
        assert run.readable_bytes <= offset and run.unreadable_bytes == offset - run.readable_bytes
        assert "was cut" in run.cut_notice()
        if offset >= chunks[0].chunk_start_offset:  # the attachment precedes the first chunk
            assert run.scenario is not None and run.scenario.toml_text == SCENARIO_TOML


def test_a_cut_inside_a_chunk_reports_the_partial_chunk_unreadable(whole, tmp_path):
    data, chunks = whole
    c = chunks[5]
    offset = c.chunk_start_offset + c.chunk_length // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:offset])
    run = read_run(path)
    assert run.readable_bytes == c.chunk_start_offset
    assert run.unreadable_bytes == offset - c.chunk_start_offset
    assert run.chunk_count == 5
    assert run.gaps is None and run.run is None  # closing metadata never written
    assert "shapeform.gaps" in run.cut_notice()


def test_a_cut_in_the_summary_keeps_all_messages_and_metadata(whole, tmp_path):
    data, chunks = whole
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:-30])
    run = read_run(path)
    assert run.truncated
    assert [m.sequence for m in run.iter_messages()] == list(range(300))
    assert run.run is not None and run.run["message_count"] == "300"


def test_a_corrupt_chunk_is_skipped_and_reported(whole, tmp_path):
    data, chunks = whole
    c = chunks[2]
    broken = bytearray(data[: chunks[6].chunk_start_offset])
    broken[c.chunk_start_offset + c.chunk_length - 3] ^= 0xFF  # inside the compressed data
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(bytes(broken))
    run = read_run(path)
    assert run.corrupt_chunks == 1 and run.chunk_count == 5
    lost = {
        seq
        for seq in range(300)
        if c.message_start_time <= T0 + seq * 1_000_000 <= c.message_end_time
    }
    got = [m.sequence for m in run.iter_messages()]
    assert lost and not lost & set(got)
    assert "corrupt chunk" in run.cut_notice()


def test_empty_and_tiny_files_are_cut_runs(tmp_path):
    for size in (0, 5):
        path = tmp_path / f"tiny{size}.mcap"
        path.write_bytes(bytes([137, 77, 67, 65, 80, 48, 13, 10])[:size])
        run = read_run(path)
        assert run.truncated and run.message_count == 0 and list(run.iter_messages()) == []


def test_not_an_mcap_file_is_refused(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_text("name = 'not mcap'\n")
    with pytest.raises(NotAnMcapFileError, match="not an MCAP file"):
        read_run(path)


def _child_cmd(mode, out):
    return [PYTHON, "-m", "tests.recorder.recorder_child", mode, str(out)]


def _durable(child, at_least):
    """The last "durable N" the child printed, once N >= at_least."""
    counts = [int(line.split()[1]) for line in child.stdout_lines if line.startswith("durable ")]
    return counts[-1] if counts and counts[-1] >= at_least else None


def test_sigkill_loses_at_most_the_open_chunk(tmp_path, spawn):
    out = tmp_path / "killed.mcap"
    child = spawn(_child_cmd("writer", out), timeout=CHILD_TIMEOUT_S)
    durable = wait_until(
        lambda: _durable(child, 2000), timeout=CHILD_TIMEOUT_S, what="2000 durable messages"
    )
    os.kill(child.pid, signal.SIGKILL)
    assert child.proc.wait(timeout=CHILD_TIMEOUT_S) == -signal.SIGKILL
    run = read_run(out)
    seqs = [m.sequence for m in run.iter_messages()]
    assert run.truncated and "was cut" in run.cut_notice()
    assert len(seqs) >= durable and seqs == list(range(len(seqs)))
    assert run.scenario is not None and run.scenario.hash == "sha-test"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_closes_the_file_with_summary(tmp_path, spawn, signum):
    out = tmp_path / "stopped.mcap"
    child = spawn(_child_cmd("recorder", out), timeout=CHILD_TIMEOUT_S)
    child.wait_for_line("^ready$", timeout=CHILD_TIMEOUT_S)
    os.kill(child.pid, signum)
    assert child.proc.wait(timeout=CHILD_TIMEOUT_S) == 0, child.stderr_lines
    child.wait_for_line(f"^stopped True {signal.Signals(signum).name} ", timeout=CHILD_TIMEOUT_S)
    run = read_run(out)
    assert not run.truncated and run.cut_notice() is None
    assert run.run is not None and run.gaps is not None
    bus = sum(c.message_count for c in run.channels if not c.derived)
    assert int(run.run["received"]) == bus >= 200
    assert run.gaps.missing_total == 0 and run.channel("foxglove/poses").message_count > 0
