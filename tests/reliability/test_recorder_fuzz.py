"""Fuzz the recorder (issue "Fuzzing": every key a process subscribes to; the recorder
subscribes to all of them): malformed payloads from tests/reliability/garbage.py on every
key of the fleet, unknown keys under the fleet's prefix, and DELETE samples, through the
recorder's real Zenoh callback (`recorder.process.SampleSink`), the real `Recorder` with the
process's own `classify`, `header` and `pose_tracker`, and a real `RunWriter`.

Expected: no callback error, every PUT recorded byte for byte in arrival order (the file
holds what the bus carried, garbage included), read back by the `mcap` reader with CRCs
checked; the Foxglove views derived from States hold finite positions of the scenario's
agents only (a forged or garbled State must not add or move a pose).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import msgspec
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from shapeform.protocols.codec import encode
from shapeform.protocols.keys import PREFIX
from shapeform.recorder import Recorder
from shapeform.recorder.process import SampleSink, classify, header
from shapeform.recording import RunWriter, foxglove, read_run
from shapeform.recording.positions import pose_tracker

from tests.recording.foxglove_decode import proto_decoder
from tests.reliability.fuzz_harness import FLEET, Stream, _Sample, scenario
from tests.reliability.garbage import garbage

EXAMPLES = 120
BATCH = 10
T0 = 1_800_000_000_000_000_000

_SC = scenario()
_STREAM = Stream.build(_SC)
_KEYS = sorted({k for k, _ in _STREAM.messages})
_SENDERS = sorted({m.sender for _, m in _STREAM.messages})
_segment = st.text("abcdefghijklmnopqrstuvwxyz0123456789_-", min_size=1, max_size=8)


class _Delete(_Sample):
    def __init__(self, key: str) -> None:
        super().__init__(key, b"")
        self.kind = zenoh.SampleKind.DELETE


def test_garbage_on_every_key_is_recorded_verbatim_and_never_moves_a_pose(tmp_path) -> None:
    fuzz_recorder(tmp_path / "fuzz.mcap")


def fuzz_recorder(path: Path) -> dict[str, Any]:
    """The campaign (asserts as it goes); returns its figures (benchmarks/reliability.py)."""
    fed: list[tuple[str, bytes]] = []
    clock = iter(range(T0, T0 + 10**15, 1_000_000))  # 1 ms apart: every State may emit a view
    history = {k: [m for key, m in _STREAM.messages if key == k] for k in _KEYS}
    with RunWriter(path) as writer:
        writer.add_scenario(_SC.text, _SC.hash, name=_SC.name, fleet=FLEET)
        edges = [(int(a) + 1, int(b) + 1) for a, b in _SC.graph.edges]
        recorder = Recorder(
            writer,
            classify=classify,
            header=header,
            positions=pose_tracker(edges, fleet=FLEET, scenario_hash=_SC.hash, n_agents=_SC.n),
        )
        sink = SampleSink(recorder, clock_ns=lambda: next(clock))
        deletes = 0
        with recorder:
            for key, msg in _STREAM.messages:  # the clean run first: real poses to protect
                sink(_Sample(key, encode(msg)))
                fed.append((key, encode(msg)))
            clean_until = T0 + len(fed) * 1_000_000  # log time of the first garbage sample

            @settings(
                max_examples=EXAMPLES,
                deadline=None,
                database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
            )
            @given(data=st.data())
            def one_batch(data: st.DataObject) -> None:
                nonlocal deletes
                for _ in range(BATCH):
                    what = data.draw(st.sampled_from(["garbage"] * 8 + ["unknown-key", "delete"]))
                    if what == "delete":
                        sink(_Delete(data.draw(st.sampled_from(_KEYS))))
                        deletes += 1
                        continue
                    if what == "unknown-key":
                        key = "/".join(
                            [PREFIX, FLEET] + data.draw(st.lists(_segment, min_size=1, max_size=4))
                        )
                        payload = data.draw(st.binary(max_size=200))
                    else:
                        key = data.draw(st.sampled_from(_KEYS))
                        _, key, payload = data.draw(
                            garbage(key, history[key][-1], history[key], _SENDERS, _SC.n)
                        )
                    sink(_Sample(key, payload))
                    fed.append((key, payload))

            one_batch()
            # control: the next authentic State of agent 1 moves its pose (the check can fail)
            last = _STREAM.last(f"{PREFIX}/{FLEET}/agent/1/state")
            moved = msgspec.structs.replace(
                last, tick=last.tick + 1, seq=last.seq + 1, x=last.x + 0.25
            )
            control_at = T0 + len(fed) * 1_000_000  # the sink stamps PUTs only, 1 ms apart
            sink(_Sample(f"{PREFIX}/{FLEET}/agent/1/state", encode(moved)))
            fed.append((f"{PREFIX}/{FLEET}/agent/1/state", encode(moved)))
        stats = recorder.stats()

    assert sink.errors == 0 and sink.deletes == deletes
    assert stats.written == len(fed) and stats.dropped_queue_full == 0
    assert len(fed) >= len(_STREAM.messages) + EXAMPLES * BATCH * 0.7

    run = read_run(path)
    assert not run.truncated
    bus = [
        (m.topic, m.data)
        for m in run.iter_messages(decode=False)
        if not m.topic.startswith("foxglove/")
    ]
    assert bus == fed  # byte for byte, in arrival order
    for topic in {k for k, _ in fed}:  # typed channel for a shapeform key, raw for an unknown one
        ch = run.channel(topic)
        assert (
            ch is not None
            and not ch.derived
            and (ch.schema_name is not None) == (classify(topic) is not None)
        )

    clean = {m.agent: (m.x, m.y) for k, m in _STREAM.messages if k.endswith("/state")}
    views = [m for m in run.iter_messages(decode=False) if m.topic == "foxglove/poses"]
    assert any(m.log_time_ns < clean_until for m in views), (
        "the clean States must produce the Foxglove view"
    )
    after = [m for m in views if m.log_time_ns >= clean_until]
    by_garbage = sum(1 for m in after if m.log_time_ns != control_at)
    assert by_garbage == 0 and [m.log_time_ns for m in after] == [
        control_at
    ]  # the control made the only one
    schema = foxglove.POSES_IN_FRAME  # protobuf, decoded with the SDK's descriptor
    view = proto_decoder(schema.name, schema.data)(after[0].data)
    assert len(view.poses) == _SC.n, view  # only the scenario's agents
    expected = {**clean, 1: (moved.x, moved.y)}
    for agent, pose in enumerate(view.poses, start=1):
        p = pose.position
        assert all(math.isfinite(v) for v in (p.x, p.y, p.z))
        assert (p.y, p.x) == expected[agent], (agent, p)  # ENU: x east, y north

    with open(path, "rb") as f:  # the plain mcap reader (indexed, CRCs checked) agrees
        assert sum(1 for _ in make_reader(f).iter_messages()) == len(fed) + stats.derived
    return {
        "payloads": len(fed) - len(_STREAM.messages) - 1,
        "deletes": deletes,
        "callback_errors": sink.errors,
        "malformed": stats.malformed,
        "unclassified": stats.unclassified,
        "recorded_verbatim": True,
        "views_moved_by_garbage": by_garbage,
    }
