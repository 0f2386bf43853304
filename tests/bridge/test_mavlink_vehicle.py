"""``[vehicle] model = "mavlink"``: the agent's feedback vehicle, lockstep refusal, and the
bridge's place in ``shapeform up`` and on the command line (no processes started)."""

from __future__ import annotations

import io
import threading
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path

import pytest
from shapeform.agent.errors import AgentConfigError, VehicleError
from shapeform.agent.mavlink_vehicle import LOCKSTEP_REFUSAL, MavlinkVehicle, check_tick_mode
from shapeform.agent.process import AgentConfig
from shapeform.app.plan import bridge_specs
from shapeform.bridge.errors import BridgeConfigError
from shapeform.bridge.process import bridge_config_for
from shapeform.protocols.codec import Stamper
from shapeform.protocols.keys import flight_key
from shapeform.protocols.messages import FlightStatus
from shapeform.runtime.config import BusConfig
from shapeform.runtime.lifecycle import StopFlag
from shapeform.scenario import load_scenario

from shapeform.cli import main as cli_main
from tests.helpers import REPO

E1 = REPO / "scenarios" / "paper-e1.toml"
MAVLINK_TABLE = '\n[vehicle]\nmodel = "mavlink"\n\n[mavlink]\nurl = "udpout:127.0.0.1:14550"\n'


def flight(agent: int, *, why: str | None) -> FlightStatus:
    """The bridge's FlightStatus of a vehicle that flies the setpoints (``why`` None) or not."""
    key = flight_key("f", agent)
    return Stamper("bridge", "ab" * 8).make(
        FlightStatus,
        key=key,
        tick=0,
        agent=agent,
        sysid=agent,
        link_open=True,
        heartbeat="ok",
        accepts_setpoints=why is None,
        reason=why,
    )


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_hold_reasons_follow_the_feedback() -> None:
    clock = Clock()
    v = MavlinkVehicle(3, stale_after=0.5, placeholder=(1.0, 2.0), clock=clock)
    assert v.source == "vehicle" and v.position() == (1.0, 2.0)
    assert v.hold_reason() == "no vehicle feedback on agent/3/vehicle yet"
    v.update(10.0, -5.0, heartbeat_ok=True, sysid=3)
    assert v.hold_reason() == "no flight status on bridge/3/flight yet"
    v.update_flight(flight(3, why="disarmed, in LOITER, not GUIDED"))
    assert v.hold_reason() == (
        "vehicle (sysid 3) does not fly the setpoints: disarmed, in LOITER, not GUIDED"
    )
    v.update_flight(flight(3, why=None))
    assert v.position() == (10.0, -5.0) and v.hold_reason() is None
    clock.t += 0.6
    assert v.hold_reason() == "vehicle feedback is 0.60 s old (stale after 0.5 s)"
    v.update(10.5, -5.0, heartbeat_ok=False, sysid=3)
    assert v.hold_reason() == "autopilot heartbeat lost (sysid 3), says the bridge"
    v.apply(0.25, -0.5, dt=0.02)
    assert v.velocity() == (0.25, -0.5) and v.position() == (10.5, -5.0)  # the autopilot moves it
    with pytest.raises(VehicleError, match="velocity must be finite"):
        v.apply(float("nan"), 0.0, dt=0.02)


def test_first_feedback_is_awaited_with_a_timeout() -> None:
    v = MavlinkVehicle(1, stale_after=0.5, placeholder=(0.0, 0.0))
    assert v.wait_first(timeout=0.05, stop=StopFlag()) is False
    timer = threading.Timer(0.05, lambda: v.update(1.0, 1.0, heartbeat_ok=True, sysid=1))
    timer.start()
    assert v.wait_first(timeout=5.0, stop=StopFlag()) is True
    stop = StopFlag()
    stop.set("SIGTERM")
    assert (
        MavlinkVehicle(1, stale_after=0.5, placeholder=(0.0, 0.0)).wait_first(
            timeout=5.0, stop=stop
        )
        is False
    )


def test_waiting_for_the_vehicle_to_fly_says_why_and_gives_up() -> None:
    clock = Clock()
    v = MavlinkVehicle(2, stale_after=1e9, placeholder=(0.0, 0.0), clock=clock)
    v.update(1.0, 1.0, heartbeat_ok=True, sysid=2)
    v.update_flight(flight(2, why="on the ground"))
    assert v.wait_flying(timeout=0.0, stop=StopFlag()) == (
        "vehicle (sysid 2) does not fly the setpoints: on the ground"
    )
    timer = threading.Timer(0.05, lambda: v.update_flight(flight(2, why=None)))
    timer.start()
    assert v.wait_flying(timeout=1e9, stop=StopFlag()) is None  # the clock never moves on


def _mavlink_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "e1-mavlink.toml"
    path.write_text(E1.read_text() + MAVLINK_TABLE)
    return path


def test_lockstep_with_mavlink_vehicles_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(AgentConfigError, match="needs --mode realtime"):
        check_tick_mode("mavlink", "lockstep")
    check_tick_mode("mavlink", "realtime")
    check_tick_mode("kinematic", "lockstep")
    scenario = load_scenario(_mavlink_scenario(tmp_path))
    with pytest.raises(AgentConfigError, match="cannot be stepped"):
        AgentConfig(scenario=scenario, agent=1, bus=BusConfig(), fleet="f", mode="lockstep")
    code = cli_main(
        [
            "up",
            str(tmp_path / "e1-mavlink.toml"),
            "--mode",
            "lockstep",
            "--run-dir",
            str(tmp_path / "run"),
        ]
    )
    assert code == 2 and LOCKSTEP_REFUSAL in capsys.readouterr().err


def test_bridge_child_of_up(tmp_path: Path) -> None:
    kinematic = load_scenario(E1)
    assert bridge_specs(kinematic, (str(E1),), url=None, bus_args=(), env={}, tlog=None) == []
    [spec] = bridge_specs(
        kinematic,
        (str(E1),),
        url="udpout:127.0.0.1:9",
        bus_args=("--connect", "tcp/127.0.0.1:1"),
        env={},
        tlog=tmp_path / "b.tlog",
    )
    assert spec.args == (
        "bridge",
        str(E1),
        "--connect",
        "tcp/127.0.0.1:1",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--tlog",
        str(tmp_path / "b.tlog"),
    )
    assert spec.ready == "^bridge ready" and spec.user == "bridge" and not spec.finishes
    mavlink = load_scenario(_mavlink_scenario(tmp_path), overrides={"mode": "realtime"})
    [spec] = bridge_specs(mavlink, ("x.toml",), url=None, bus_args=(), env={}, tlog=None)
    assert "--mavlink" not in spec.args  # the scenario's url
    no_url = replace(mavlink, mavlink=replace(mavlink.mavlink, url=None))
    with pytest.raises(BridgeConfigError, match="no MAVLink link"):
        bridge_specs(no_url, ("x",), url=None, bus_args=(), env={}, tlog=None)


def test_scenario_table_and_flag_reach_the_bridge_config(tmp_path: Path) -> None:
    path = tmp_path / "t.toml"
    path.write_text(
        E1.read_text() + '\n[mavlink]\nurl = "udpout:127.0.0.1:5"\nsysids = [11, 12, 13, 14]\n'
        'heartbeat_timeout = 1.5\ntelemetry_hz = 4\narm_timeout = 30\nautopilot = "px4"\n'
    )
    scenario = load_scenario(path)
    cfg = bridge_config_for(scenario)
    assert (
        cfg.sysids,
        cfg.heartbeat_timeout,
        cfg.telemetry_hz,
        cfg.arm_timeout,
        cfg.autopilot,
    ) == ((11, 12, 13, 14), 1.5, 4.0, 30.0, "px4")
    assert cfg.max_speed == scenario.control.law.max_speed
    assert bridge_config_for(scenario, url="tcp:127.0.0.1:5760").unique_endpoints == (
        "tcp:127.0.0.1:5760",
    )


def test_bridge_check_prints_ok_without_connecting(capsys: pytest.CaptureFixture[str]) -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        code = cli_main(
            [
                "bridge",
                str(E1),
                "--mode",
                "realtime",
                "--mavlink",
                "udpout:192.0.2.1:14550",
                "--connect",
                "tcp/192.0.2.1:7447",
                "--check",
            ]
        )
    assert code == 0 and out.getvalue().startswith("ok: bridge paper-e1 ")
    assert cli_main(["bridge", str(E1), "--check"]) == 2
    assert "no MAVLink link: give --mavlink URL" in capsys.readouterr().err
