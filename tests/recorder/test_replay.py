"""`shapeform replay`: a recording published again, under the replay fleet, in order and
with its relative timing; the key rewriting and the safety rule.

The pacing is checked exactly on an injected clock (``replay_pass``); the replay process
on the bus is checked for order and content, and for timing within 10 % of the span plus
what a ``LatencyProbe`` saw this machine delay us meanwhile (tests/latency.py)."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh
from shapeform.protocols import codec, keys, messages
from shapeform.recorder.process import classify
from shapeform.recorder.replay import (
    ReplayError,
    ReplayReport,
    replay_pass,
    rewrite_key,
    target_fleet,
)
from shapeform.recording import RunWriter, read_run, recorded_fleet
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import StopFlag

from shapeform import cli
from tests.helpers import REPO, shapeform_cmd
from tests.latency import LatencyProbe

FLEET = "rp"
SCENARIO_TOML = (REPO / "scenarios" / "paper-e1.toml").read_text()
T0 = 1_750_000_000_000_000_000
#: Irregular log-time offsets (s) of the messages: bursts and pauses over 1.6 s.
OFFSETS = sorted(
    {round(0.02 * k + (0.3 if k > 30 else 0.0) + (0.25 if k > 55 else 0.0), 3) for k in range(60)}
)
SPEED = 2.0


def _write_recording(path, *, cut: bool = False):
    """A recording of States on 3 keys and a derived channel; returns [(key, payload, log_ns)]."""
    stamps = {a: codec.Stamper(keys.agent_sender(a), "ab12") for a in (1, 2, 3)}
    rows = []
    writer = RunWriter(path, fsync=False).start()
    writer.add_scenario(SCENARIO_TOML, "ab12", fleet=FLEET)
    writer.register_channel("foxglove/poses", "foxglove.PosesInFrame", {"type": "object"},
                            metadata={"shapeform.derived": "true"})  # fmt: skip
    for k, offset in enumerate(OFFSETS):
        agent = k % 3 + 1
        key = keys.state_key(FLEET, agent)
        msg = stamps[agent].make(messages.State, key=key, tick=k // 3, agent=agent, x=float(k),
                                 y=0.0, vx=0.0, vy=0.0, hold=False)  # fmt: skip
        payload = codec.encode(msg)
        log = T0 + int(offset * 1e9)
        name, schema = classify(key)  # type: ignore[misc]
        writer.register_channel(key, name, schema)
        writer.write(key, payload, log_time_ns=log, publish_time_ns=msg.t_ns, sequence=msg.seq)
        writer.write("foxglove/poses", b"{}", log_time_ns=log, publish_time_ns=log, sequence=k)
        rows.append((key, payload, log))
    if cut:  # as after a kill: complete chunks on disk, no summary or footer
        writer.flush()
        return rows
    writer.close()
    return rows


def test_replay_publishes_in_order_with_relative_timing(spawn, zenoh_router, tmp_path):
    _, endpoint = zenoh_router
    path = tmp_path / "run.mcap"
    rows = _write_recording(path)
    got: list[tuple[str, bytes, float]] = []
    lock = threading.Lock()
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))
            if len(got) == len(rows):
                done.set()

    with (
        LatencyProbe() as probe,
        open_session(BusConfig(mode="client", connect=(endpoint,))) as session,
    ):
        sub = session.declare_subscriber(f"shapeform/replay-{FLEET}/**", on_sample)
        live = session.declare_subscriber(
            f"shapeform/{FLEET}/**", lambda s: got.append(("LIVE", b"", 0.0))
        )
        child = spawn(shapeform_cmd("replay", str(path), "--speed", str(SPEED), "--connect",
                                    endpoint, "--wait-subscribers", "5"), timeout=60)  # fmt: skip
        assert done.wait(30), (len(got), child.stdout_lines, child.stderr_lines)
        assert child.proc.wait(timeout=20) == 0, child.stderr_lines
        sub.undeclare()
        live.undeclare()
    assert [(k, p) for k, p, _ in got] == [
        (k.replace(f"/{FLEET}/", f"/replay-{FLEET}/"), p) for k, p, _ in rows
    ]
    span = (rows[-1][2] - rows[0][2]) / 1e9 / SPEED
    slack = probe.slack(factor=3)  # replay process -> router -> this subscriber
    for (_, _, log), (_, _, arrived) in zip(rows, got, strict=True):
        expected = (log - rows[0][2]) / 1e9 / SPEED
        assert abs((arrived - got[0][2]) - expected) <= 0.1 * span + slack, (
            expected,
            arrived - got[0][2],
            slack,
        )
    out = "\n".join(child.stdout_lines)
    assert f"replayed {len(rows)} messages on 3 channels" in out
    assert f"shapeform/replay-{FLEET}/agent/1/state  20" in out
    assert "skipped (derived or outside the fleet): foxglove/poses (60)" in out


class _FakeTime:
    """A clock that moves only when the replay waits: ``stop.wait(delay)`` advances it."""

    def __init__(self) -> None:
        self.now = 100.0

    def clock(self) -> float:
        return self.now

    def wait(self, delay: float) -> bool:
        self.now += delay
        return False

    def is_set(self) -> bool:
        return False


def test_replay_pass_paces_each_message_at_its_log_time_over_speed(tmp_path):
    path = tmp_path / "run.mcap"
    rows = _write_recording(path)
    fake = _FakeTime()
    sent: list[tuple[str, float]] = []
    replay_pass(read_run(path), lambda k, p: sent.append((k, fake.now)), source=FLEET,
                target="x", speed=SPEED, stop=fake, clock=fake.clock)  # type: ignore[arg-type]  # fmt: skip
    assert len(sent) == len(rows)
    for (_, _, log), (_, at) in zip(rows, sent, strict=True):
        assert at - 100.0 == pytest.approx((log - rows[0][2]) / 1e9 / SPEED, abs=1e-9)


def test_replay_pass_loops_and_stops(tmp_path):
    path = tmp_path / "run.mcap"
    rows = _write_recording(path)
    run = read_run(path)
    stop = StopFlag()
    sent: list[str] = []
    report = ReplayReport()
    for _ in range(2):
        replay_pass(
            run,
            lambda k, p: sent.append(k),
            source=FLEET,
            target="x",
            speed=1e6,
            stop=stop,
            report=report,
        )
    assert report.passes == 2 and report.total == 2 * len(rows) == len(sent)
    stop.set()
    again = replay_pass(run, lambda k, p: None, source=FLEET, target="x", speed=1e6, stop=stop)
    assert again.total == 0 and again.interrupted


def test_replay_of_a_cut_file_replays_the_complete_chunks(tmp_path):
    path = tmp_path / "cut.mcap"
    _write_recording(path, cut=True)
    run = read_run(path)
    assert run.truncated and run.cut_notice() and recorded_fleet(run) == FLEET
    stop = StopFlag()
    report = replay_pass(run, lambda k, p: None, source=FLEET, target="x", speed=1e6, stop=stop)
    assert report.total == len(OFFSETS)


def test_rewrite_key_and_fleets():
    assert (
        rewrite_key("shapeform/f/agent/1/cmd", "f", "replay-f") == "shapeform/replay-f/agent/1/cmd"
    )
    assert rewrite_key("shapeform/ff/agent/1/cmd", "f", "replay-f") is None
    assert rewrite_key("foxglove/poses", "f", "replay-f") is None
    assert target_fleet("f", None) == "replay-f"
    assert target_fleet("f", "other") == "other"
    assert target_fleet("f", "f", allow_recorded_fleet=True) == "f"
    with pytest.raises(ReplayError, match="refusing to replay onto the recorded fleet 'f'"):
        target_fleet("f", "f")


def test_replay_command_refuses_the_recorded_fleet(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    _write_recording(path)
    assert cli.main(["replay", str(path), "--fleet", FLEET, "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "a bridge" in capsys.readouterr().err
    assert cli.main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert cli.main(["replay", str(path), "--speed", "0"]) == 2
    assert "--speed must be a finite number > 0" in capsys.readouterr().err


def test_replay_loop_runs_until_sigterm(spawn, zenoh_router, tmp_path):
    _, endpoint = zenoh_router
    path = tmp_path / "run.mcap"
    rows = _write_recording(path)
    count = [0]
    enough = threading.Event()

    def on_sample(_sample: zenoh.Sample) -> None:
        count[0] += 1
        if count[0] > 2 * len(rows):
            enough.set()

    with open_session(BusConfig(mode="client", connect=(endpoint,))) as session:
        sub = session.declare_subscriber("shapeform/looped/**", on_sample)
        child = spawn(shapeform_cmd("replay", str(path), "--loop", "--speed", "20", "--fleet",
                                    "looped", "--connect", endpoint, "--wait-subscribers", "5"),
                      timeout=60)  # fmt: skip
        assert enough.wait(30), (count, child.stdout_lines, child.stderr_lines)
        assert child.terminate(timeout=20) == 0
        sub.undeclare()
    report = child.stdout_lines[1]
    assert "to fleet looped" in report and "interrupted" in report, child.stdout_lines
    passes = int(report.split(" pass(es)")[0].rsplit("(", 1)[1])
    assert passes >= 3


def test_replay_command_on_a_cut_file_prints_the_notice(zenoh_router, tmp_path, capsys):
    _, endpoint = zenoh_router
    path = tmp_path / "cut.mcap"
    _write_recording(path, cut=True)
    argv = ["replay", str(path), "--speed", "50", "--wait-subscribers", "0", "--connect", endpoint]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "replay: " in captured.err and "was cut" in captured.err
    assert f"replayed {len(OFFSETS)} messages on 3 channels" in captured.out
