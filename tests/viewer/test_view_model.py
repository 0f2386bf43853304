"""The view's core (no I/O): the desired shape overlay, what a frame holds, the JSON rows,
and the --foxglove endpoint."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from shapeform.protocols.codec import Stamper
from shapeform.protocols.messages import Command, Estimate, FlightStatus, Gains, State
from shapeform.recording import foxglove
from shapeform.scenario import load_scenario
from shapeform.viewer import outputs
from shapeform.viewer.endpoint import Endpoint, parse_endpoint
from shapeform.viewer.errors import ViewConfigError
from shapeform.viewer.model import FleetView, desired_overlay, scenario_view

from tests.app.fleet import SCENARIOS
from tests.recording.foxglove_decode import proto_decoder

SC = load_scenario(SCENARIOS / "paper-e1.toml")
HASH = SC.hash


def _rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


@pytest.mark.parametrize("mirror", [False, True])
def test_overlay_lands_on_a_team_that_has_the_shape_at_that_scale(mirror):
    p = np.array([[0.0, 0.0], [1.5, 0.2], [1.1, 2.0], [-0.3, 1.4]])
    scale = 0.37
    team = (p * math.sqrt(2 * scale)) @ _rot(0.8) + np.array([5.0, -2.0])
    if mirror:
        team = team * np.array([1.0, -1.0])
    np.testing.assert_allclose(desired_overlay(team, p, scale), team, atol=1e-12)
    bigger = desired_overlay(team, p, 4 * scale)  # the scale is not fitted: the size shows
    spread = np.linalg.norm(bigger - bigger.mean(axis=0), axis=1)
    np.testing.assert_allclose(spread, 2 * np.linalg.norm(team - team.mean(axis=0), axis=1))


def _states(view: FleetView, tick: int, *, hold: int | None = None) -> None:
    for i, (x, y) in enumerate(SC.initial, start=1):
        stamper = Stamper(f"agent-{i}", HASH)
        view.update(
            stamper.make(
                State, key="k", tick=tick, agent=i, x=float(x), y=float(y), vx=0.0, vy=0.0,
                hold=hold == i, hold_reason="stale gains" if hold == i else None,
            )
        )  # fmt: skip


def test_a_frame_holds_the_changed_channels_only():
    view = FleetView(scenario_view(SC))
    _states(view, 0, hold=2)
    first = dict(view.frame(1_000_000_000).messages)
    assert set(first) == {
        outputs.POSES_TOPIC, outputs.GRAPH_TOPIC, outputs.COMPLEMENT_TOPIC, outputs.DESIRED_TOPIC,
        outputs.VELOCITY_TOPIC, outputs.METRICS_TOPIC, outputs.AGENTS_TOPIC,
    }  # fmt: skip
    assert view.frame(2_000_000_000).messages == []  # nothing changed
    poses = proto_decoder(foxglove.POSES_IN_FRAME.name, foxglove.POSES_IN_FRAME.data)(
        first[outputs.POSES_TOPIC]
    )
    assert [(p.position.y, p.position.x) for p in poses.poses] == [tuple(z) for z in SC.initial]
    scene = proto_decoder(foxglove.SCENE_UPDATE.name, foxglove.SCENE_UPDATE.data)
    agents = scene(first[outputs.GRAPH_TOPIC]).entities[1]
    assert agents.spheres[1].color.r == pytest.approx(1.0) and agents.spheres[1].color.g < 0.2
    complement = scene(first[outputs.COMPLEMENT_TOPIC]).entities[0]
    assert len(complement.lines[0].points) == 2 * len(SC.graph.complement)
    rows = msgspec.json.decode(first[outputs.AGENTS_TOPIC])
    assert rows["holding"] == [2] and rows["agents"][1]["reason"] == "stale gains"
    assert rows["coordinator"]["state"] == "unknown"


def test_metrics_gains_estimate_and_vehicles():
    view = FleetView(scenario_view(SC))
    _states(view, 3)
    coord = Stamper("coordinator", HASH)
    n_tri = SC.graph.n_tri
    view.update(
        coord.make(
            Gains, key="g", tick=3, mode="varying", scale=0.5, weights=[0.0] * n_tri,
            axis_gains=[1.0] * 8, hold=False, missing=[], mismatch=0.25,
        )
    )  # fmt: skip
    view.update(Stamper("agent-1", HASH).make(
        Command, key="c", tick=3, agent=1, vx=0.0, vy=1.0, saturated=True, hold=False
    ))  # fmt: skip
    view.update(Stamper("localizer", HASH).make(
        Estimate, key="e", tick=3, observable=True, x=2.0, y=0.5, cov=[0.04, 0.0, 0.0, 0.01],
        det_fim=2500.0, sensors=4,
    ))  # fmt: skip
    view.update(Stamper("bridge", HASH).make(
        FlightStatus, key="f", tick=3, agent=2, sysid=2, link_open=True, heartbeat="lost",
        armed=True, mode="GUIDED", lost=True, reason="heartbeat lost",
    ))  # fmt: skip
    messages = dict(view.frame(5).messages)
    m = msgspec.json.decode(messages[outputs.METRICS_TOPIC])
    assert (m["tick"], m["scale"], m["inv_dos"], m["det_fim"]) == (3, 0.5, 0.25, 2500.0)
    assert m["t_s"] == pytest.approx(3 * SC.control.dt)
    assert m["shape_error"] == pytest.approx(0.5, abs=0.5) and m["fit_scale"] == pytest.approx(0.5)
    veh = msgspec.json.decode(messages[outputs.VEHICLES_TOPIC])
    assert veh["lost"] == [2] and veh["vehicles"][0]["mode"] == "GUIDED"
    target = proto_decoder(foxglove.SCENE_UPDATE.name, foxglove.SCENE_UPDATE.data)(
        messages[outputs.TARGET_TOPIC]
    )
    assert [e.id for e in target.entities] == ["target-ellipse", "target-estimate"]
    ring = target.entities[0].lines[1].points  # the loop; the list part is empty
    assert max(p.y for p in ring) == pytest.approx(2.0 + 2 * 0.2)  # 2 sigma north
    velocity = proto_decoder(foxglove.SCENE_UPDATE.name, foxglove.SCENE_UPDATE.data)(
        messages[outputs.VELOCITY_TOPIC]
    )
    assert len(velocity.entities[0].arrows) == 1


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("8765", Endpoint("127.0.0.1", 8765)),
        ("0.0.0.0:9000", Endpoint("0.0.0.0", 9000)),
        ("[::1]:0", Endpoint("::1", 0)),
        (":8765", Endpoint("127.0.0.1", 8765)),
    ],
)
def test_endpoints(text, expected):
    assert parse_endpoint(text) == expected


@pytest.mark.parametrize("text", ["", "x", "70000", "host:-1", "a b:80", "h/x:80"])
def test_bad_endpoints_name_the_flag(text):
    with pytest.raises(ViewConfigError, match="--foxglove"):
        parse_endpoint(text)
