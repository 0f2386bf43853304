"""AgentCore and the kinematic vehicle, without a bus: tables, staleness, the law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapeform.agent.core import AgentCore, gains_problem
from shapeform.agent.errors import AgentConfigError, VehicleError
from shapeform.agent.run import lockstep_reason
from shapeform.agent.vehicle import KinematicVehicle, make_vehicle
from shapeform.protocols.codec import Stamper
from shapeform.protocols.messages import Gains, State, Status
from shapeform.runtime.snapshot import Snapshot
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from tests.app.fleet import SCENARIOS

HASH = "00ff"


def state(agent: int, tick: int, x: float, y: float) -> State:
    return Stamper(f"agent-{agent}", HASH).make(
        State, key="k", tick=tick, agent=agent, x=x, y=y, vx=0.0, vy=0.0, hold=False
    )


def gains(tick: int, weights: list[float], axis: list[float], *, hold: bool = False) -> Gains:
    return Stamper("coordinator", HASH).make(
        Gains,
        key="g",
        tick=tick,
        mode="varying",
        scale=1.0,
        weights=weights,
        axis_gains=axis,
        hold=hold,
        missing=[],
        reason="stale state from agent-9" if hold else None,
    )


@pytest.fixture(scope="module")
def hexagon():  # type: ignore[no-untyped-def]
    sc = load_scenario(SCENARIOS / "hexagon-6.toml")
    pi = np.random.default_rng(3).uniform(
        0.5, 2.0, (sc.n, 2)
    )  # per-axis gains as "final" would carry
    return sc, law_for(sc).with_axis_gains(pi)


def test_velocity_is_row_i_of_the_formation_law(hexagon) -> None:  # type: ignore[no-untyped-def]
    sc, law = hexagon
    z = sc.initial
    _, w = law.weights(z)
    u, _ = law.velocity(z, w)
    g = gains(0, [float(x) for x in w], [float(a) for a in law.axis_gains.ravel()])
    for agent in range(1, sc.n + 1):
        core = AgentCore(agent, sc.graph, sc.control.law)
        core.add_gains(g)
        for j in core.neighbours:
            core.add_state(state(j, 0, float(z[j - 1, 0]), float(z[j - 1, 1])))
        inputs = core.lockstep_inputs(0)
        assert inputs is not None
        vx, vy, _, _ = core.velocity((float(z[agent - 1, 0]), float(z[agent - 1, 1])), inputs)
        assert (vx, vy) == (u[agent - 1, 0], u[agent - 1, 1])  # bit-identical


def test_lockstep_waits_for_every_neighbour_and_the_gains(hexagon) -> None:  # type: ignore[no-untyped-def]
    sc, _ = hexagon
    core = AgentCore(2, sc.graph, sc.control.law)
    n_tri, axis = sc.graph.n_tri, [1.0] * (2 * sc.n)
    assert core.missing(5) == (core.neighbours, "no gains")
    core.add_gains(gains(5, [0.0] * n_tri, axis))
    for j in core.neighbours[:-1]:
        core.add_state(state(j, 5, 0.0, 0.0))
    assert core.lockstep_inputs(5) is None
    assert core.missing(5) == ([core.neighbours[-1]], None)
    core.add_state(state(core.neighbours[-1], 4, 0.0, 0.0))  # an old tick does not count
    assert core.lockstep_inputs(5) is None
    core.add_state(state(core.neighbours[-1], 5, 0.0, 0.0))
    assert core.lockstep_inputs(5) is not None
    assert core.add_state(state(2, 5, 0.0, 0.0)) is False  # itself is no neighbour


def test_realtime_staleness_names_the_agent_then_the_gains(hexagon) -> None:  # type: ignore[no-untyped-def]
    sc, _ = hexagon
    core = AgentCore(1, sc.graph, sc.control.law)
    axis = [1.0] * (2 * sc.n)
    assert (
        core.newest_inputs(0, stale_ticks=3).hold_reason
        == f"no state from agent-{core.neighbours[0]} yet"
    )
    for j in core.neighbours:
        core.add_state(state(j, 10, 0.0, 0.0))
    assert core.newest_inputs(10, stale_ticks=3).hold_reason == "no gains yet"
    core.add_gains(gains(10, [0.0] * sc.graph.n_tri, axis))
    assert core.newest_inputs(12, stale_ticks=3).hold_reason is None
    late = core.neighbours[1]
    for j in core.neighbours:
        if j != late:
            core.add_state(state(j, 13, 0.0, 0.0))
    assert (
        core.newest_inputs(13, stale_ticks=3).hold_reason
        == f"stale state from agent-{late} (3 ticks old)"
    )
    core.add_state(state(late, 13, 0.0, 0.0))
    assert core.newest_inputs(13, stale_ticks=3).hold_reason == "no gains for 3 ticks"
    core.add_gains(gains(13, [0.0] * sc.graph.n_tri, axis, hold=True))
    held = core.newest_inputs(13, stale_ticks=3)
    assert held.hold_reason == "coordinator holds: stale state from agent-9"
    assert core.velocity((0.0, 0.0), held) == (0.0, 0.0, False, False)


def test_prune_keeps_recent_ticks(hexagon) -> None:  # type: ignore[no-untyped-def]
    sc, _ = hexagon
    core = AgentCore(1, sc.graph, sc.control.law, keep_ticks=2)
    j = core.neighbours[0]
    for k in range(10):
        core.add_state(state(j, k, 0.0, 0.0))
    core.prune(9)
    assert core.missing(6)[0] == core.neighbours and j not in core.missing(7)[0]


def test_gains_of_the_wrong_size_are_named(hexagon) -> None:  # type: ignore[no-untyped-def]
    sc, _ = hexagon
    bad = gains(3, [0.0] * (sc.graph.n_tri - 1), [1.0] * (2 * sc.n))
    assert (
        gains_problem(bad, sc.graph)
        == f"gains tick 3: expected {sc.graph.n_tri} weights (G_tri edges), "
        f"found {sc.graph.n_tri - 1}"
    )
    bad = gains(3, [0.0] * sc.graph.n_tri, [1.0] * 3)
    assert "expected 12 axis gains, found 3" in (gains_problem(bad, sc.graph) or "")


def test_kinematic_vehicle_is_the_euler_step() -> None:
    v = KinematicVehicle(1.0, 2.0, max_speed=5.0)
    v.apply(0.3, -0.7, dt=0.02)
    assert v.position() == (1.0 + 0.02 * 0.3, 2.0 + 0.02 * -0.7)
    assert v.velocity() == (0.3, -0.7)
    v.apply(30.0, 40.0, dt=1.0)  # 50 m/s is clamped to 5 m/s
    assert math.isclose(math.hypot(*v.velocity()), 5.0)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: KinematicVehicle(math.nan, 0.0, max_speed=1.0), "initial position must be finite"),
        (lambda: KinematicVehicle(0.0, 0.0, max_speed=0.0), "max_speed must be a positive"),
        (
            lambda: KinematicVehicle(0.0, 0.0, max_speed=1.0).apply(math.inf, 0.0, dt=0.1),
            "velocity must be finite",
        ),
        (lambda: KinematicVehicle(0.0, 0.0, max_speed=1.0).apply(0.0, 0.0, dt=-1.0), "dt must be"),
    ],
)
def test_vehicle_refuses_nonsense(call, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(VehicleError, match=match):
        call()


def test_unknown_vehicle_models_are_named() -> None:
    with pytest.raises(
        AgentConfigError, match='model "mavlink" takes its positions from agent/<i>/vehicle'
    ):
        make_vehicle("mavlink", 0.0, 0.0, max_speed=1.0)
    with pytest.raises(AgentConfigError, match="model 'boat' unknown; available: kinematic"):
        make_vehicle("boat", 0.0, 0.0, max_speed=1.0)


def test_snapshot_picks_the_latest_own_state_and_reads_tick_and_epoch() -> None:
    status = Stamper("coordinator", HASH).make(
        Status, key="s", tick=7, state="running", extra={"tick": 7, "epoch_ns": 123}
    )
    snap = Snapshot(
        states=[state(1, 5, 0.0, 0.0), state(1, 7, 1.0, 1.0), state(2, 9, 2.0, 2.0)], status=status
    )
    latest = snap.latest_state(1)
    assert latest is not None and latest.tick == 7 and latest.x == 1.0
    assert snap.latest_state(3) is None
    assert (snap.tick, snap.epoch_ns) == (7, 123)
    assert (Snapshot().tick, Snapshot().epoch_ns) == (None, None)


def test_lockstep_reasons_name_what_is_missing() -> None:
    assert (
        lockstep_reason(57, [2, 4], None, 2.0)
        == "stale state from agent-2, agent-4 (none for tick 57 after 2.0 s)"
    )
    assert lockstep_reason(57, [], "no gains", 2.0) == "no gains for tick 57 after 2.0 s"
