"""The live view with a real client (tests/viewer/fgclient.py, written against the Foxglove
WebSocket protocol): advertised channels and schemas, poses that match the States on the
bus within one tick; and slow or hostile clients (never reads, invalid JSON, unknown
channels, many connects) that change neither a lockstep run's result (it equals the Euler
run bit for bit) nor a realtime run's ticks (measured against a baseline run in the same
test, with the machine's own lateness from a LatencyProbe added)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh
from shapeform.formation.simulate import simulate_euler
from shapeform.protocols.keys import all_agents_wildcard
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for
from shapeform.viewer import outputs

from tests.app.fleet import SCENARIOS
from tests.helpers import Child, free_port, shapeform_cmd, wait_until
from tests.latency import LatencyProbe
from tests.viewer.fgclient import FoxgloveClient
from tests.viewer.hostile import Hostiles

pytestmark = pytest.mark.slow
SCENARIO = SCENARIOS / "paper-e1.toml"
EXPECTED = {
    outputs.POSES_TOPIC: ("foxglove.PosesInFrame", "protobuf", "protobuf"),
    **{t: ("foxglove.SceneUpdate", "protobuf", "protobuf") for t in outputs.SCENE_TOPICS},
    **{t: (name, "json", "jsonschema") for t, (name, _) in outputs.JSON_CHANNELS.items()},
}


def _start_up(
    spawn: Callable[..., Child], run_dir: Path, *args: str, port: int | None
) -> tuple[Child, str]:
    router = f"tcp/127.0.0.1:{free_port()}"
    view = ("--foxglove", f"127.0.0.1:{port}") if port is not None else ()
    child = spawn(
        shapeform_cmd(
            "up", str(SCENARIO), *args, "--json", "--run-dir", str(run_dir), "--router", router,
            *view,
        ),
        timeout=240,
    )  # fmt: skip
    if port is not None:
        wait_until(
            lambda: any(line.startswith("[view] view of ") for line in child.stderr_lines),
            timeout=120,
            what="the view's ready line",
        )
    return child, router


def _finish(child: Child) -> dict:
    code = child.proc.wait(timeout=240)
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    return json.loads(child.stdout_lines[-1])


def _check_advertised(client: FoxgloveClient) -> None:
    channels = client.wait_channels(set(EXPECTED), timeout=30)
    for topic, (schema_name, encoding, schema_encoding) in EXPECTED.items():
        ch = channels[topic]
        assert (ch["schemaName"], ch["encoding"]) == (schema_name, encoding), ch
        assert ch.get("schemaEncoding", schema_encoding) == schema_encoding, ch
        if encoding == "json":
            assert json.loads(ch["schema"])["title"] == schema_name


def test_poses_match_the_states_and_hostile_clients_change_no_lockstep_result(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    port = free_port()
    child, _ = _start_up(spawn, tmp_path, "--mode", "lockstep", "--duration", "4", port=port)
    client = FoxgloveClient("127.0.0.1", port)
    try:
        assert client.server_info is None or client.server_info["op"] == "serverInfo"
        _check_advertised(client)
        with Hostiles("127.0.0.1", port) as hostiles:
            client.subscribe({outputs.POSES_TOPIC, outputs.AGENTS_TOPIC, outputs.METRICS_TOPIC})
            metrics = _finish(child)
        poses = client.messages(outputs.POSES_TOPIC)
        agents = client.messages(outputs.AGENTS_TOPIC)
    finally:
        client.close()
    assert hostiles.counts["never_reads"] == 4 and hostiles.counts["garbage"] >= 20
    assert hostiles.counts["churn"] >= 20, hostiles.counts

    scenario = load_scenario(SCENARIO, overrides={"duration": 4.0, "mode": "lockstep"})
    reference = simulate_euler(
        law_for(scenario), scenario.initial, duration=4.0, dt=scenario.control.dt
    )
    z = np.array(json.loads((tmp_path / "trajectory.json").read_text())["z"])
    assert z.shape == reference.z.shape and float(np.max(np.abs(z - reference.z))) == 0.0
    assert metrics["children"]["view"] == 0 and metrics["observed"]["holds"] == 0

    # every pose is an agent's State of some tick; the ticks of one frame span <= 1
    assert len(poses) >= 10, len(poses)
    index = {(i, float(z[k, i, 0]), float(z[k, i, 1])): k for k in range(len(z)) for i in range(4)}
    for frame in poses:
        assert len(frame.message.poses) == scenario.n
        ticks = []
        for i, pose in enumerate(frame.message.poses):
            key = (i, pose.position.y, pose.position.x)  # ENU: x east, y north
            assert key in index, (frame.log_time_ns, i, pose.position)
            ticks.append(index[key])
        assert max(ticks) - min(ticks) <= 1, ticks
    rows = agents[-1].message["agents"]
    assert [r["agent"] for r in rows] == [1, 2, 3, 4] and {r["state"] for r in rows} <= {
        "running",
        "hold",
    }


def _lateness(router: str, dt_ns: int, stop: threading.Event, out: list) -> None:
    """(agent, tick, t_ns) of every State, from this test's own session."""

    def on_sample(sample: zenoh.Sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        out.append((msg["agent"], msg["tick"], msg["t_ns"]))

    with open_session(BusConfig(mode="client", connect=(router,)), retry_s=60) as session:
        sub = session.declare_subscriber(all_agents_wildcard("paper-e1", "state"), on_sample)
        stop.wait(240)
        sub.undeclare()


def _tick_figures(states: list, dt_ns: int, n: int) -> tuple[float, int]:
    """(p95 lateness of the States' send times on the grid epoch + k dt, s; ticks missed)."""
    rows = np.array(states, dtype=np.int64)
    epoch = int(np.min(rows[:, 2] - rows[:, 1] * dt_ns))
    late = (rows[:, 2] - epoch - rows[:, 1] * dt_ns) / 1e9
    first, last = int(rows[:, 1].min()), int(rows[:, 1].max())
    seen = {(int(a), int(k)) for a, k, _ in rows}
    missed = (last - first + 1) * n - len(seen)
    return float(np.percentile(late, 95)), missed


def _realtime_run(spawn, run_dir: Path, port: int | None) -> tuple[float, int, dict]:
    dt_ns = 20_000_000
    child, router = _start_up(spawn, run_dir, "--mode", "realtime", "--duration", "4", port=port)
    states: list = []
    stop = threading.Event()
    watcher = threading.Thread(target=_lateness, args=(router, dt_ns, stop, states), daemon=True)
    watcher.start()
    try:
        if port is None:
            metrics = _finish(child)
        else:
            client = FoxgloveClient("127.0.0.1", port)
            try:
                client.subscribe(set(EXPECTED))
                with Hostiles("127.0.0.1", port):
                    metrics = _finish(child)
                assert len(client.messages(outputs.POSES_TOPIC)) >= 10
            finally:
                client.close()
    finally:
        stop.set()
        watcher.join(timeout=30)
    p95, missed = _tick_figures(states, dt_ns, 4)
    return p95, missed, metrics


def test_realtime_ticks_are_not_delayed_by_the_view_and_hostile_clients(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    with LatencyProbe() as probe:
        base_p95, base_missed, base = _realtime_run(spawn, tmp_path / "base", None)
        view_p95, view_missed, viewed = _realtime_run(spawn, tmp_path / "view", free_port())
    assert base["converged"] and viewed["converged"]
    slack_s = probe.max_late()
    lost = probe.lost_periods(0.02) * 4
    assert view_missed <= base_missed + lost + 8, (view_missed, base_missed, lost)
    assert view_p95 <= 2.0 * base_p95 + slack_s + 0.005, (view_p95, base_p95, slack_s)
    time.sleep(0)  # figures for the log
    print(f"p95 lateness: base {base_p95 * 1e3:.2f} ms, with view {view_p95 * 1e3:.2f} ms; "
          f"missed {base_missed} / {view_missed}; "
          f"probe max late {slack_s * 1e3:.1f} ms")  # fmt: skip
