"""`shapeform record` as a real process on a real Zenoh router (loopback), read back with
mcap's own reader; killed mid-run, read back by `read_run`'s salvage."""

from __future__ import annotations

import json
import signal
import threading
import time

import pytest
from mcap.reader import make_reader
from shapeform.protocols import codec, keys, messages
from shapeform.recording import read_run
from shapeform.runtime.bus import Publisher, alive_senders, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario

from shapeform import cli
from tests.helpers import REPO, shapeform_cmd, wait_until

SCENARIO = REPO / "scenarios" / "paper-e1.toml"
OVERRIDES = ("--duration", "3")
FLEET = "rec-test"
AGENTS = 4
TICKS = 60
CHILD_TIMEOUT = 60.0


def _start_recorder(spawn, endpoint, out, *extra):
    child = spawn(
        shapeform_cmd("record", str(SCENARIO), *OVERRIDES, "--out", str(out), "--connect", endpoint,
                      "--fleet", FLEET, *extra),
        timeout=CHILD_TIMEOUT,
    )  # fmt: skip
    child.wait_for_line(rf"^recording {FLEET} to ", timeout=30)
    return child


def _bus_messages(count_ticks):
    """(key, message) of every State (4 agents) and Gains of `count_ticks` ticks."""
    sc = load_scenario(SCENARIO, overrides={"duration": 3.0})
    stamps = {a: codec.Stamper(keys.agent_sender(a), sc.hash) for a in range(1, AGENTS + 1)}
    coord = codec.Stamper("coordinator", sc.hash)
    out = []
    for k in range(count_ticks):
        for a in range(1, AGENTS + 1):
            key = keys.state_key(FLEET, a)
            out.append((key, stamps[a].make(messages.State, key=key, tick=k, agent=a,
                                            x=0.01 * k + a, y=-0.02 * k, vx=0.5, vy=-1.0,
                                            hold=False)))  # fmt: skip
        key = keys.gains_key(FLEET)
        out.append((key, coord.make(messages.Gains, key=key, tick=k, mode="varying",
                                    scale=0.5 - 1e-3 * k, weights=[0.1] * 6, axis_gains=[1.0] * 8,
                                    hold=False, missing=[])))  # fmt: skip
    return out


def _bus_file_count(path):
    try:
        run = read_run(path)
    except (OSError, ValueError):
        return 0
    return sum(c.message_count for c in run.channels if not c.derived)


def test_record_sigterm_reads_back_with_mcap(spawn, zenoh_router, tmp_path):
    _, endpoint = zenoh_router
    out = tmp_path / "run.mcap"
    child = _start_recorder(spawn, endpoint, out)
    published = _bus_messages(TICKS)
    with (
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
        Publisher(session) as pub,
    ):
        assert "recorder" in wait_until(
            lambda: alive_senders(session, FLEET, timeout=1.0), timeout=10
        )
        for i, (key, msg) in enumerate(published):
            pub.put(key, msg)
            if i == 100:
                session.put(keys.state_key(FLEET, 1), b'{"not": "a state"')  # malformed
        wait_until(lambda: _bus_file_count(out) >= len(published) + 1, timeout=15, interval=0.1,
                   what="every message durable in the file")  # fmt: skip
    assert child.terminate(timeout=20) == 0
    assert any("1 malformed" in line for line in child.stdout_lines), child.stdout_lines

    expected: dict[str, list[int]] = {}
    for key, msg in published:
        expected.setdefault(key, []).append(msg.seq)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        bus = {t: c for t, c in channels.items() if not t.startswith("foxglove/")}
        assert sorted(bus) == sorted(expected)
        for topic, channel in bus.items():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert schema.name == messages.schema_name(keys.parse_key(topic).msg_type)
            assert json.loads(schema.data)["title"] == schema.name
        seqs: dict[str, list[int]] = {}
        broken = []
        for _, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic in bus:
                try:
                    seqs.setdefault(channel.topic, []).append(json.loads(message.data)["seq"])
                except (ValueError, KeyError):
                    broken.append(
                        (channel.topic, message.sequence, message.publish_time == message.log_time)
                    )
        assert seqs == expected  # every message published, once, in order
        assert broken == [(keys.state_key(FLEET, 1), 0, True)]
        attachments = {a.name: a for a in reader.iter_attachments()}
        assert attachments["scenario.toml"].data == SCENARIO.read_bytes()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    sc = load_scenario(SCENARIO, overrides={"duration": 3.0})
    assert meta["shapeform.scenario"]["hash"] == sc.hash
    assert json.loads(meta["shapeform.scenario"]["overrides"]) == {"duration": 3.0}
    assert meta["shapeform.scenario"]["fleet"] == FLEET
    assert meta["shapeform.run"]["malformed"] == "1"
    assert meta["shapeform.gaps"]["missing_total"] == "0"


def test_record_sigkill_keeps_every_complete_chunk(spawn, zenoh_router, tmp_path):
    _, endpoint = zenoh_router
    out = tmp_path / "killed.mcap"
    child = _start_recorder(spawn, endpoint, out)
    stop = threading.Event()

    def publish() -> None:
        with (
            open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
            Publisher(session) as pub,
        ):
            for key, msg in _bus_messages(2000):
                if stop.is_set():
                    return
                pub.put(key, msg)
                time.sleep(0.0005)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        before = wait_until(lambda: _bus_file_count(out) >= 200 and _bus_file_count(out),
                            timeout=20, interval=0.05,
                            what="messages durable before the kill")  # fmt: skip
        child.proc.send_signal(signal.SIGKILL)
        child.proc.wait(timeout=10)
    finally:
        stop.set()
        thread.join(10)
    run = read_run(out)
    assert run.truncated and run.cut_notice() is not None
    assert run.scenario is not None and run.scenario.toml_text == SCENARIO.read_text()
    counted = sum(c.message_count for c in run.channels if not c.derived)
    assert counted >= int(before)  # type: ignore[call-overload]
    per_key: dict[str, list[int]] = {}
    for m in run.iter_messages(topics=[c.topic for c in run.channels if not c.derived]):
        per_key.setdefault(m.topic, []).append(m.decoded["seq"])
    assert sum(map(len, per_key.values())) == counted
    for topic, got in per_key.items():  # up to the cut, nothing missing
        assert got == list(range(len(got))), topic


def test_record_check_does_not_connect(tmp_path, capsys):
    out = tmp_path / "never.mcap"
    argv = ["record", str(SCENARIO), "--out", str(out), "--connect", "tcp/127.0.0.1:1", "--check"]
    assert cli.main(argv) == 0
    assert "shapeform/paper-e1/**" in capsys.readouterr().out and not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--fleet", "bad/fleet"], "fleet name 'bad/fleet' contains '/'"),
        (["--fleet", "a*"], "fleet name 'a*' contains '*'"),
        (["--stop-after", "0"], "--stop-after must be > 0 s"),
        (["--scale", "banana"], "--scale"),
    ],
)
def test_record_refuses_bad_arguments(tmp_path, capsys, args, message):
    assert (
        cli.main(["record", str(SCENARIO), "--out", str(tmp_path / "x.mcap"), *args, "--check"])
        == 2
    )
    assert message in capsys.readouterr().err


def test_record_refuses_a_missing_directory(tmp_path, capsys):
    assert (
        cli.main(["record", str(SCENARIO), "--out", str(tmp_path / "no" / "x.mcap"), "--check"])
        == 2
    )
    err = capsys.readouterr().err
    assert f"directory {tmp_path / 'no'} does not exist" in err
