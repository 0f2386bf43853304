"""``shapeform up --mavlink URL``: what a plain pymavlink endpoint hears from the bridge.

A real run (router, bridge, coordinator, four agents as processes) of paper-e1 in
realtime, the bridge streaming to a pymavlink ``udpin`` endpoint in the test (no
autopilot: the agents fly their kinematic model). Every frame is decoded by pymavlink
with CRC checks; the velocities are compared with the ``agent/<i>/cmd`` messages a Zenoh
subscriber of the test captured; the bridge's tlog reads back with ``mavlogdump.py``.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from bus_tap import BusTap, bus_tap
from mavlink_sink import Heard, MavlinkSink, max_gap, rate
from shapeform.protocols.messages import Command, Setpoint
from shapeform.scenario import load_scenario

from tests.helpers import REPO, Child, free_port, shapeform_cmd
from tests.latency import LatencyProbe

E1 = REPO / "scenarios" / "paper-e1.toml"
DURATION = 6.0
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
TYPE_MASK_VELOCITY = 3527
MAV_FRAME_LOCAL_NED = 1
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MIN_RATE_HZ = 10.0
MAX_GAP_S = 0.5
#: A setpoint is matched with a command the test heard at most this long before it (s)
#: (stale_after 0.5 s plus delivery), or slightly after it (two delivery paths).
MATCH_BEFORE_S, MATCH_AFTER_S = 0.6, 0.2


def _f32(v: float) -> float:
    return float(np.float32(v))


def _unmatched(setpoints: list[Heard], commands: list[tuple[float, float, float]]) -> list[Heard]:
    """Non-zero setpoints whose (vx, vy) is no float32-rounded command heard nearby in time."""
    out = []
    for h in setpoints:
        if (h.msg.vx, h.msg.vy) == (0.0, 0.0):
            continue
        if not any(
            h.t - MATCH_BEFORE_S <= t <= h.t + MATCH_AFTER_S
            and (_f32(vx), _f32(vy)) == (h.msg.vx, h.msg.vy)
            for t, vx, vy in commands
        ):
            out.append(h)
    return out


def _check_stream(
    sink: MavlinkSink, tap: BusTap, sysid: int, max_speed: float, *, slack: float, log: str
) -> int:
    """Rate, gaps, fields and values of one agent's stream; returns its non-zero count.

    Gaps twice: on the bridge's own clock (each frame's ``time_boot_ms``: the bridge streamed
    evenly) to MAX_GAP_S, and as this process heard them to MAX_GAP_S plus ``slack``, what
    this process was itself delayed meanwhile (a LatencyProbe): a sink that was not
    scheduled is not a bridge that stalled. The bridge's loop-stall lines come with a failure.
    """
    heard = sink.of("SET_POSITION_TARGET_LOCAL_NED", target=sysid)
    times = [h.t for h in heard]
    sent = [h.msg.time_boot_ms / 1000.0 for h in heard]
    stalls = [line for line in log.splitlines() if "loop-stall" in line]
    assert rate(times) >= MIN_RATE_HZ and max_gap(sent) <= MAX_GAP_S, (
        f"sysid {sysid}: {rate(times):.1f} Hz, longest gap {max_gap(sent):.3f} s as sent, "
        f"{max_gap(times):.3f} s as heard; the bridge's loop stalls: {stalls}"
    )
    assert max_gap(times) <= MAX_GAP_S + slack, (
        f"sysid {sysid}: longest gap heard {max_gap(times):.3f} s, {max_gap(sent):.3f} s as "
        f"sent; this process was delayed up to {slack:.3f} s"
    )
    for h in heard:
        m = h.msg
        assert (m.type_mask, m.coordinate_frame, m.vz) == (
            TYPE_MASK_VELOCITY,
            MAV_FRAME_LOCAL_NED,
            0.0,
        )
        assert (m.get_srcSystem(), m.get_srcComponent(), m.target_component) == (255, 191, 1)
        assert np.hypot(m.vx, m.vy) <= max_speed * (1 + 1e-6)
    commands = [(t.t, t.msg.vx, t.msg.vy) for t in tap.of(Command, key_part=f"/agent/{sysid}/cmd")]
    nonzero = [h for h in heard if (h.msg.vx, h.msg.vy) != (0.0, 0.0)]
    assert not _unmatched(heard, commands), f"sysid {sysid}: setpoints that no command explains"
    published = {
        (_f32(s.msg.vx), _f32(s.msg.vy)) for s in tap.of(Setpoint, key_part=f"/bridge/{sysid}/")
    }
    missing = [round(h.t - heard[0].t, 3) for h in nonzero if (h.msg.vx, h.msg.vy) not in published]
    assert not missing, (
        f"sysid {sysid}: {len(missing)} of {len(nonzero)} not on bridge/<i>/setpoint, "
        f"at {missing[:20]}"
    )
    return len(nonzero)


def _dump_counts(tlog: Path, *msg_types: str, source_system: int) -> dict[str, int]:
    """Messages per type from ``source_system`` in ``tlog`` as ``mavlogdump.py`` prints them."""
    dump = subprocess.run(
        [
            sys.executable,
            str(MAVLOGDUMP),
            "--types",
            ",".join(msg_types),
            "--source-system",
            str(source_system),
            str(tlog),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    return {t: sum(f"{t} {{" in line for line in lines) for t in msg_types}


@pytest.mark.slow
def test_up_streams_every_agent_command_over_mavlink(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    scenario = load_scenario(E1, overrides={"mode": "realtime", "duration": DURATION})
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LatencyProbe() as probe, MavlinkSink(vehicles=tuple(range(1, scenario.n + 1))) as sink:
        child = spawn(
            shapeform_cmd(
                "up",
                str(E1),
                "--mode",
                "realtime",
                "--duration",
                str(DURATION),
                "--mavlink",
                sink.bridge_url,
                "--router",
                endpoint,
                "--json",
                "--run-dir",
                str(tmp_path),
            ),
            timeout=150,
        )
        with bus_tap(
            endpoint, scenario, fleet=scenario.name, keys=("agent/*/cmd", "bridge/*/setpoint")
        ) as (tap, _):
            code = child.proc.wait(timeout=140)
    assert code == 0, "\n".join(child.stderr_lines[-40:])
    metrics = json.loads(child.stdout_lines[-1])
    assert metrics["children"]["bridge"] == 0 and metrics["converged"] is True
    assert sink.bad_data == 0 and sink.heard
    assert all(h.raw[0] == 0xFD for h in sink.heard), "every frame is MAVLink 2"
    max_speed = scenario.control.law.max_speed
    log = (tmp_path / "logs" / "bridge.log").read_text(encoding="utf-8")
    slack = probe.slack()
    nonzero = {
        i: _check_stream(sink, tap, i, max_speed, slack=slack, log=log)
        for i in range(1, scenario.n + 1)
    }
    assert all(count >= MIN_RATE_HZ * DURATION / 2 for count in nonzero.values()), nonzero

    beats = sink.of("HEARTBEAT")
    assert {
        (h.msg.get_srcSystem(), h.msg.get_srcComponent(), h.msg.type, h.msg.autopilot)
        for h in beats
    } == {(255, 191, MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID)}
    intervals = np.diff([h.t for h in beats])
    assert len(beats) >= DURATION and 0.9 <= statistics.median(intervals) <= 1.1, intervals

    counts = _dump_counts(
        tmp_path / "bridge.tlog", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT", source_system=255
    )  # the bridge's own (the tlog also has the vehicles')
    assert counts == {
        "SET_POSITION_TARGET_LOCAL_NED": len(sink.of("SET_POSITION_TARGET_LOCAL_NED")),
        "HEARTBEAT": len(beats),
    }
