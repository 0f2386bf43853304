"""``shapeform replay RUN.mcap --foxglove [HOST:]PORT`` with a real client (tests/viewer/
fgclient.py): a lockstep recording served as the live view at its recorded timing; every
pose is an agent's State of the recording, the frames carry the recording's log times in
order, the run's own metrics come out on foxglove/metrics; a bad endpoint is one line and
exit 2 (issue 18)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.recording.reader import read_run
from shapeform.viewer import outputs

from tests.app.fleet import SCENARIOS
from tests.helpers import Child, free_port, shapeform_cmd, wait_until
from tests.viewer.fgclient import FoxgloveClient

pytestmark = pytest.mark.slow
SCENARIO = SCENARIOS / "paper-e1.toml"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """A 2 s lockstep E1 run recorded to MCAP, and its trajectory (ticks, agents, 2)."""
    import subprocess

    run_dir = tmp_path_factory.mktemp("recorded")
    mcap = run_dir / "run.mcap"
    router = f"tcp/127.0.0.1:{free_port()}"
    cmd = shapeform_cmd(
        "up", str(SCENARIO), "--mode", "lockstep", "--duration", "2", "--json",
        "--run-dir", str(run_dir), "--router", router, "--record", str(mcap),
    )  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    z = np.array(json.loads((run_dir / "trajectory.json").read_text())["z"])
    return mcap, z


def test_a_recording_is_served_as_the_view_at_its_recorded_timing(
    spawn: Callable[..., Child], recording: tuple[Path, np.ndarray]
) -> None:
    mcap, z = recording
    port = free_port()
    child = spawn(
        shapeform_cmd("replay", str(mcap), "--foxglove", f"127.0.0.1:{port}", "--speed", "2"),
        timeout=240,
    )
    wait_until(
        lambda: any("waiting for a client" in line for line in child.stdout_lines),
        timeout=120,
        what="the replay's ready line",
    )
    client = FoxgloveClient("127.0.0.1", port)
    try:
        client.subscribe({outputs.POSES_TOPIC, outputs.METRICS_TOPIC})
        assert child.proc.wait(timeout=240) == 0, "\n".join(child.stderr_lines[-20:])
        poses = client.messages(outputs.POSES_TOPIC)
        metrics = client.messages(outputs.METRICS_TOPIC)
    finally:
        client.close()
    replayed = [line for line in child.stdout_lines if line.startswith("replayed ")]
    assert replayed, child.stdout_lines
    sent = re.search(r" as (\d+) view frames ", replayed[0])
    assert sent, replayed[0]
    frames_sent = int(sent.group(1))

    # every pose is a recorded State (ENU: x east, y north); one frame spans <= 1 tick.
    # Frames come at 20 Hz of *recorded* time, and a lockstep recording's log times run as
    # fast as the machine ran the ticks: how many ticks a frame spans is the run's own.
    assert frames_sent >= 2 and len(poses) >= frames_sent - 1, (len(poses), frames_sent)
    ticks_per_frame = len(z) / frames_sent
    n = z.shape[1]
    index = {(i, float(z[k, i, 0]), float(z[k, i, 1])): k for k in range(len(z)) for i in range(n)}
    frame_ticks = []
    for frame in poses:
        ticks = [index[(i, p.position.y, p.position.x)] for i, p in enumerate(frame.message.poses)]
        assert max(ticks) - min(ticks) <= 1, ticks
        frame_ticks.append(max(ticks))
    # to the end of the recording (the last frame is flushed before the server stops)
    assert frame_ticks == sorted(frame_ticks), frame_ticks
    assert frame_ticks[-1] >= len(z) - 2 - ticks_per_frame, (frame_ticks, ticks_per_frame)

    # the frames carry the recording's own log times, in order, inside its span
    run = read_run(mcap)
    log_times = [m.log_time_ns for m in run.iter_messages(decode=False)]
    stamps = [frame.log_time_ns for frame in poses]
    assert stamps == sorted(stamps)
    assert min(log_times) <= stamps[0] and stamps[-1] <= max(log_times), (stamps[0], stamps[-1])
    # the recorded timing: frames arrive about as far apart (at --speed 2) as they were
    recorded_s = (stamps[-1] - stamps[0]) / 1e9
    received_s = (poses[-1].recv_ns - poses[0].recv_ns) / 1e9
    assert received_s >= 0.5 * recorded_s / 2, (received_s, recorded_s)
    assert metrics and "scale" in json.dumps(metrics[-1].message)


@pytest.mark.parametrize(
    ("endpoint", "match"),
    [("127.0.0.1:99999", "--foxglove"), ("not a host:1", "--foxglove")],
)
def test_a_bad_endpoint_is_one_line_and_exit_2(
    spawn: Callable[..., Child], recording: tuple[Path, np.ndarray], endpoint: str, match: str
) -> None:
    child = spawn(shapeform_cmd("replay", str(recording[0]), "--foxglove", endpoint), timeout=60)
    assert child.proc.wait(timeout=60) == 2
    wait_until(lambda: child.stderr_lines, timeout=10, what="stderr")
    assert len(child.stderr_lines) == 1 and match in child.stderr_lines[0], child.stderr_lines
    assert "Traceback" not in "\n".join(child.stderr_lines)
