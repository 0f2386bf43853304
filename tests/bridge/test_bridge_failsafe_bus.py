"""The bridge process never goes silent: killed peers and bad commands give zero velocity.

Router, ``shapeform bridge``, coordinator and four agents (paper-e1, realtime) as real
processes; a pymavlink ``udpin`` endpoint in the test hears the setpoints (no autopilot).
SIGKILL of the coordinator (by PID): the agents HOLD and the setpoints go to zero within
0.5 s and keep streaming; forged and malformed commands are dropped and counted in
``bridge/status``; SIGKILL of every agent: the bridge's commands go stale and it streams
zero velocity (``Setpoint.stale``); SIGTERM: a last zero setpoint, a "stopping" Status,
exit 0.

The time bounds are nominal figures plus what a ``LatencyProbe`` saw this process delayed
meanwhile, times the hops of the chain (tests/latency.py): a loaded machine widens them,
a bridge that stalls on its own still fails.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

import pytest
from bus_tap import BusTap, bus_tap
from mavlink_sink import MavlinkSink, max_gap, rate
from shapeform.protocols.codec import Stamper, encode
from shapeform.protocols.keys import cmd_key
from shapeform.protocols.messages import Command, Setpoint, Status

from tests.app.fleet import SCENARIOS, Fleet
from tests.helpers import Child, shapeform_cmd, start_router, wait_until
from tests.latency import LatencyProbe

ARGS = ("--mode", "realtime", "--duration", "30")
ZERO_WITHIN_S = 0.5
KEEP_STREAMING_S = 1.5
MAX_GAP_S = 0.5  # nominal 20 Hz; PX4 needs > 2 Hz
HOPS = 3  # coordinator or agent -> agent -> bridge -> sink: each may be delayed


def _setpoints(sink: MavlinkSink, sysid: int, since: float = 0.0) -> list:
    return sink.of("SET_POSITION_TARGET_LOCAL_NED", target=sysid, since=since)


def _zero(h: object) -> bool:
    m = h.msg  # type: ignore[attr-defined]
    return (m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0)


def _streams_zero_after(sink: MavlinkSink, sysids: range, t: float, slack: float) -> None:
    """Zero within ZERO_WITHIN_S (+ ``slack``) of ``t`` for every sysid, and zero, steady
    (no gap over MAX_GAP_S + ``slack``), from then on."""
    wait_until(
        lambda: all(len(_setpoints(sink, i, t)) >= KEEP_STREAMING_S * 20 for i in sysids),
        timeout=10,
        what="setpoints after the kill",
    )
    for i in sysids:
        after = _setpoints(sink, i, t)
        first = next(k for k, h in enumerate(after) if _zero(h))
        assert after[first].t - t <= ZERO_WITHIN_S + slack, (
            f"sysid {i}: zero only after {after[first].t - t:.3f} s (slack {slack:.3f} s)"
        )
        assert all(_zero(h) for h in after[first:]), f"sysid {i}: non-zero after the hold"
        times = [h.t for h in _setpoints(sink, i, t - 1.0)]
        assert max_gap(times) <= MAX_GAP_S + slack, (
            f"sysid {i}: {rate(times):.1f} Hz, longest gap {max_gap(times):.3f} s "
            f"(slack {slack:.3f} s)"
        )


def _send_bad_commands(session: object, fleet: Fleet) -> None:
    """A forged command (agent-2 on agent 1's key, 3 m/s) and a payload that is not JSON."""
    key = cmd_key(fleet.fleet, 1)
    forged = Stamper("agent-2", fleet.scenario.hash).make(
        Command, key=key, tick=10**6, agent=1, vx=3.0, vy=0.0, saturated=False, hold=False
    )
    session.put(key, encode(forged))  # type: ignore[attr-defined]
    session.put(key, b"{not json")  # type: ignore[attr-defined]


def _bridge_status(tap: BusTap, predicate: Callable[[Status], bool]) -> bool:
    return any(predicate(s.msg) for s in tap.of(Status, key_part="/bridge/status"))  # type: ignore[arg-type]


@pytest.mark.slow
def test_killed_coordinator_and_agents_give_streaming_zero_velocity(
    spawn: Callable[..., Child],
) -> None:
    _, endpoint = start_router(spawn)
    fleet = Fleet(spawn, endpoint, SCENARIOS / "paper-e1.toml", ARGS)
    sysids = range(1, fleet.scenario.n + 1)
    with (
        LatencyProbe() as probe,
        MavlinkSink(vehicles=tuple(sysids)) as sink,
        bus_tap(endpoint, fleet.scenario, fleet=fleet.fleet, keys=("bridge/**", "agent/*/cmd")) as (
            tap,
            session,
        ),
    ):
        bridge = spawn(
            shapeform_cmd(
                "bridge",
                str(fleet.path),
                *ARGS,
                "--mavlink",
                sink.bridge_url,
                "--connect",
                endpoint,
                "--status-period",
                "0.2",
            ),
            timeout=90,
        )
        bridge.wait_for_line(r"^bridge ready", timeout=30)
        fleet.start()
        wait_until(
            lambda: all(any(not _zero(h) for h in _setpoints(sink, i)) for i in sysids),
            timeout=40,
            what="non-zero setpoints of every agent",
        )
        started = time.monotonic()
        wait_until(
            lambda: (
                time.monotonic() - started > 1.0
                and all(not _zero(_setpoints(sink, i)[-1]) for i in sysids)
            ),
            timeout=10,
            what="a second of flying",
        )

        os.kill(fleet.children["coordinator"].pid, signal.SIGKILL)
        _streams_zero_after(sink, sysids, time.monotonic(), probe.slack(factor=HOPS))
        assert any(c.msg.hold and "gains" in (c.msg.reason or "") for c in tap.of(Command)), (
            "agents hold"
        )

        _send_bad_commands(session, fleet)
        wait_until(
            lambda: _bridge_status(tap, lambda s: {"forged-sender", "not-json"} <= set(s.rejected)),
            timeout=5,
            what="the bad commands counted in bridge/status",
        )
        for i in sysids:
            os.kill(fleet.children[f"agent-{i}"].pid, signal.SIGKILL)
        killed = time.monotonic()
        _streams_zero_after(sink, sysids, killed, probe.slack(factor=HOPS))
        assert _bridge_status(
            tap,
            lambda s: (
                s.extra.get("event") == "stale-command"
                and "sending zero velocity" in (s.reason or "")
            ),
        )
        # the sink's vehicles say they fly: the stale commands are the hold in the state
        assert _bridge_status(
            tap, lambda s: s.state == "hold" and "stale after" in (s.reason or "")
        )
        stale = [s.msg for s in tap.of(Setpoint) if s.t > killed + 0.7 + probe.slack(factor=HOPS)]
        assert stale and all(s.stale and "stale after 0.5 s" in (s.reason or "") for s in stale)  # type: ignore[attr-defined]
        assert not any(h.msg.vx == 3.0 for h in sink.of("SET_POSITION_TARGET_LOCAL_NED")), (
            "forged command sent"
        )

        assert bridge.terminate(timeout=10) == 0
        assert all(_zero(_setpoints(sink, i)[-1]) for i in sysids)
        wait_until(
            lambda: _bridge_status(tap, lambda s: s.state == "stopping"), timeout=5, what="stopping"
        )
