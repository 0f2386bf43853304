"""Child process of the recorder tests (bounded lifetime; the test kills it by PID).

``python -m tests.recorder.recorder_child writer OUT``: a RunWriter loop that prints
"durable N" after each flush, until killed or its deadline.

``python -m tests.recorder.recorder_child recorder OUT``: a Recorder fed by a thread;
stops on SIGINT/SIGTERM and closes the file.
"""

from __future__ import annotations

import sys
import threading
import time

from shapeform.recorder import Recorder
from shapeform.recording import PoseTracker, RunWriter
from shapeform.runtime.lifecycle import stop_on_signals

from tests.recorder.recorder_helpers import (
    SCENARIO_TOML,
    classify,
    header,
    position_of,
    state_payload,
)

MAX_SECONDS = 20.0
BATCH = 50


def run_writer(out: str) -> int:
    deadline = time.monotonic() + MAX_SECONDS
    with RunWriter(out, chunk_size=4096) as writer:
        writer.add_scenario(SCENARIO_TOML, "sha-test")
        writer.register_channel("shapeform/t/agent/1/state", "shapeform.State", {"type": "object"})
        seq = 0
        while time.monotonic() < deadline:
            for _ in range(BATCH):
                t = 1_700_000_000_000_000_000 + seq * 1000
                writer.write(
                    "shapeform/t/agent/1/state",
                    state_payload(1, seq, t_ns=t),
                    log_time_ns=t,
                    publish_time_ns=t - 7,
                    sequence=seq,
                )
                seq += 1
            writer.flush()
            print(f"durable {seq}", flush=True)
            time.sleep(0.002)
    return 0


def run_recorder(out: str) -> int:
    feed = PoseTracker(position_of, edges=[(1, 2)])
    with stop_on_signals(second_interrupts=True) as stop, RunWriter(out) as writer:
        writer.add_scenario(SCENARIO_TOML, "sha-test")
        with Recorder(writer, classify=classify, header=header, positions=feed) as rec:
            done = threading.Event()
            sent = [0]

            def feed_samples() -> None:
                while not done.is_set():
                    agent = sent[0] % 2 + 1
                    rec.on_sample(
                        f"shapeform/t/agent/{agent}/state",
                        state_payload(agent, sent[0] // 2, t_ns=time.time_ns()),
                        time.time_ns(),
                    )
                    sent[0] += 1
                    if sent[0] == 200:
                        print("ready", flush=True)
                    time.sleep(0.0005)

            feeder = threading.Thread(target=feed_samples, daemon=True)
            feeder.start()
            stopped = stop.wait(MAX_SECONDS)
            done.set()
            feeder.join(5)
        print(
            f"stopped {stopped} {stop.signal.name if stop.signal else None} sent {sent[0]}",
            flush=True,
        )
    return 0 if stopped else 3


if __name__ == "__main__":
    mode, out = sys.argv[1], sys.argv[2]
    sys.exit(run_writer(out) if mode == "writer" else run_recorder(out))
