"""An agent whose autopilot goes quiet HOLDs, says why, and resumes when it is back.

The FAKE autopilot (``shapeform.testing.fake_autopilot``, in a thread of the test so that it can be
told to go silent) flies four vehicles; router, ``shapeform bridge``, coordinator and
agents run as processes on a ``[vehicle] model = "mavlink"`` copy of paper-e1 (realtime).
Vehicle 2 goes silent: its feedback goes stale (HOLD after ``stale_after``), the bridge
declares its heartbeat lost (``agent/2/vehicle`` with ``heartbeat_ok = false``), and agent
2 says so; when it talks again, agent 2 flies on. The time bounds are nominal figures
plus what a ``LatencyProbe`` saw this process delayed meanwhile, times the hops of the
chain (tests/latency.py), so a loaded machine widens them and a stalled bridge still fails.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest
from bus_tap import BusTap, bus_tap
from shapeform.bridge.geodetic import GeoPoint, ned_to_geodetic
from shapeform.protocols.messages import Command, Vehicle
from shapeform.scenario import load_scenario

from shapeform.testing.fake_autopilot import FakeAutopilot
from tests.app.fleet import Fleet
from tests.helpers import REPO, Child, shapeform_cmd, start_router, wait_until
from tests.latency import LatencyProbe

E1 = REPO / "scenarios" / "paper-e1.toml"
ARGS = ("--mode", "realtime", "--duration", "30")
HEARTBEAT_TIMEOUT = 1.5  # s, [mavlink] heartbeat_timeout of the copy
STALE_AFTER = 0.5  # s, [mavlink] stale_after (default)
HOPS = 3  # fake autopilot -> bridge -> agent -> tap


def _commands(tap: BusTap, agent: int, since: float) -> list[Command]:
    return [
        t.msg
        for t in tap.of(Command, key_part=f"/agent/{agent}/cmd")  # type: ignore[misc]
        if t.t >= since
    ]


def _first(tap: BusTap, agent: int, since: float, words: str) -> float | None:
    for t in tap.of(Command, key_part=f"/agent/{agent}/cmd"):
        if t.t >= since and t.msg.hold and words in (t.msg.reason or ""):  # type: ignore[attr-defined]
            return t.t
    return None


@pytest.mark.slow
def test_agent_holds_while_its_autopilot_is_silent(
    spawn: Callable[..., Child], tmp_path: Path, fake_autopilot: Callable[..., FakeAutopilot]
) -> None:
    base = load_scenario(E1)
    origin = GeoPoint(*base.mavlink.origin)
    homes = {
        i: ned_to_geodetic(float(x), float(y), 0.0, origin=origin)
        for i, (x, y) in enumerate(base.initial, start=1)
    }
    fake = fake_autopilot([1, 2, 3, 4], homes=homes, lifetime=90.0)
    path = tmp_path / "e1-mavlink.toml"
    path.write_text(
        E1.read_text() + f'\n[vehicle]\nmodel = "mavlink"\n\n[mavlink]\nurl = "{fake.bridge_url}"\n'
        f"heartbeat_timeout = {HEARTBEAT_TIMEOUT}\n"
    )
    _, endpoint = start_router(spawn)
    fleet = Fleet(spawn, endpoint, path, ARGS)
    with (
        LatencyProbe() as probe,
        bus_tap(
            endpoint, fleet.scenario, fleet=fleet.fleet, keys=("agent/*/cmd", "agent/*/vehicle")
        ) as (tap, _),
    ):
        bridge = spawn(shapeform_cmd("bridge", str(path), *ARGS, "--connect", endpoint), timeout=90)
        bridge.wait_for_line(r"^bridge ready", timeout=30)
        fleet.start()
        wait_until(
            lambda: sum(not c.hold for c in _commands(tap, 2, 0.0)) >= 50,
            timeout=40,
            what="agent 2 flying",
        )
        silent = time.monotonic()
        fake.go_silent(2)
        stale_at = wait_until(
            lambda: _first(tap, 2, silent, "vehicle feedback is"),
            timeout=5,
            what="agent 2 holding on stale feedback",
        )
        slack = probe.slack(factor=HOPS)
        assert stale_at - silent <= STALE_AFTER + 0.3 + slack  # feedback period + ticks
        lost_at = wait_until(
            lambda: _first(tap, 2, silent, "autopilot heartbeat lost (sysid 2)"),
            timeout=HEARTBEAT_TIMEOUT + 3,
            what="agent 2 told of the lost heartbeat",
        )
        slack = probe.slack(factor=HOPS)
        assert lost_at - silent <= HEARTBEAT_TIMEOUT + 1.0 + 0.5 + slack  # + a heartbeat period
        assert any(
            not t.msg.heartbeat_ok
            for t in tap.of(Vehicle, key_part="/agent/2/")  # type: ignore[attr-defined]
            if t.t >= silent
        )
        others = _commands(tap, 1, silent)  # the others fly on: never held for a vehicle
        assert sum(not c.hold for c in others) >= 10
        assert not [c.reason for c in others if c.hold and "vehicle" in (c.reason or "")]
        fake.go_silent(2, silent=False)
        back = time.monotonic()
        wait_until(
            lambda: sum(not c.hold for c in _commands(tap, 2, back)) >= 10,
            timeout=5,
            what="agent 2 flying again",
        )
    assert all(c.vx == c.vy == 0.0 for c in _commands(tap, 2, stale_at) if c.hold)
    assert fake.snapshot(2)["accepted"] > 0 and bridge.terminate(timeout=10) == 0
