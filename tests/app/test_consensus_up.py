"""``coordination = "consensus"`` on a real bus (issue 17): `up` starts no coordinator; in
lockstep the agents' run equals formation.consensus.simulate_consensus bit for bit (the same
code on the same floats; JSON carries each float exactly), also on a strip whose G_tri has
diameter 3 (the rounds do not average exactly); restarts keep it bit for bit; an agent lost
holds the team, which resumes when it is back; realtime runs converge."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.app.reference import consensus_run
from shapeform.formation.metrics import shape_error
from shapeform.scenario import load_scenario

from tests.app.fleet import SCENARIOS, Fleet, probe
from tests.app.test_faults import _holding, _running_after, _wait_tick
from tests.app.test_up_lockstep import run_up
from tests.helpers import Child, wait_until

#: The largest position difference allowed against simulate_consensus, m: none.
TOLERANCE = 0.0
STRIP = """name = "strip-8"
# A triangle strip: its G_tri (1- and 2-hop neighbours) has diameter 2 < n - 1, so one
# averaging round per tick does not give every agent the mean.
[formation]
agents = 8
edges = [[1, 2], [1, 3], [2, 4], [3, 5], [4, 6], [5, 7], [6, 8], [2, 3], [3, 4], [4, 5],
         [5, 6], [6, 7], [7, 8]]
shape_points = [[0.0, 0.0], [1.0, 1.5], [2.0, 0.0], [3.0, 1.5], [4.0, 0.0], [5.0, 1.5],
                [6.0, 0.0], [7.0, 1.5]]
initial = [[0.612, -0.767], [1.425, 1.78], [2.464, -0.065], [3.294, 1.88], [4.94, 0.997],
           [6.568, 1.844], [7.716, -0.2], [8.783, 1.833]]
[control]
normalize = "size-free"
gain = 2.0
max_speed = 5.0
duration = 2
coordination = "consensus"
consensus_rounds = 1
consensus_warmup_rounds = 0
"""


def _reference(path: Path, overrides: dict) -> np.ndarray:
    sc = load_scenario(path, overrides=overrides)
    return consensus_run(sc).z


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-e1", "hexagon-6", "strip-8"])
def test_lockstep_consensus_equals_simulate_consensus(
    spawn: Callable[..., Child], tmp_path: Path, name: str
) -> None:
    if name == "strip-8":
        path = tmp_path / "strip-8.toml"
        path.write_text(STRIP)
        args = ["--mode", "lockstep"]
        overrides: dict = {"mode": "lockstep"}
    else:
        path = SCENARIOS / f"{name}.toml"
        args = ["--duration", "2", "--mode", "lockstep", "--coordination", "consensus"]
        overrides = {"duration": 2.0, "mode": "lockstep", "coordination": "consensus"}
    run_dir = tmp_path / "run"
    metrics = run_up(spawn, run_dir, str(path), *args)
    reference = _reference(path, overrides)
    z = np.array(json.loads((run_dir / "trajectory.json").read_text())["z"])
    assert z.shape == reference.shape
    diff = float(np.max(np.abs(z - reference)))
    assert diff <= TOLERANCE, f"max |z_up - z_consensus| = {diff:.3e}"
    assert metrics["observed"]["carried_forward"] == 0
    assert metrics["observed"]["holds"] == 0
    sc = load_scenario(path, overrides=overrides)
    assert set(metrics["children"]) == {"router", *(f"agent-{i}" for i in range(1, sc.n + 1))}
    if name == "strip-8":  # the rounds did not make every estimate exact: a real consensus
        run = consensus_run(sc)
        assert np.abs(run.scale_error[0]).max() > 1e-3


def _consensus_fleet(spawn: Callable[..., Child], endpoint: str, *args: str) -> Fleet:
    fleet = Fleet(
        spawn, endpoint, SCENARIOS / "hexagon-6.toml", ["--coordination", "consensus", *args]
    )
    return fleet


def _start_agents(fleet: Fleet) -> None:
    for i in range(1, fleet.scenario.n + 1):
        fleet.start_agent(i)


@pytest.mark.slow
def test_lockstep_agent_lost_holds_the_team_and_a_restart_keeps_bit_for_bit(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    """hexagon-6, lockstep: agent 4 is SIGKILLed at tick >= 40; every other agent HOLDs
    within [bus] stale_s naming what it waits for (its neighbours: agent-4's state or
    consensus round), nobody gets past the tick; restarted, agent 4 resumes from its
    neighbours' snapshots and the run is simulate_consensus bit for bit."""
    fleet = _consensus_fleet(spawn, zenoh_router[1], "--mode", "lockstep", "--duration", "4")
    victim = 4
    others = [f"agent-{i}" for i in range(1, fleet.scenario.n + 1) if i != victim]
    with probe(fleet) as obs:
        _start_agents(fleet)
        _wait_tick(obs, 40)
        fleet.children[f"agent-{victim}"].kill()
        for name in others:
            wait_until(lambda n=name: _holding(obs, n, "agent-"), timeout=30, what=f"{name} HOLD")
        held_at = (obs.newest_state(victim) or obs.newest_state(1)).tick  # type: ignore[union-attr]
        stuck = max(st.tick for st in (obs.newest_state(i) for i in range(1, 7)) if st is not None)
        assert stuck <= held_at + 1  # lockstep: nobody ran past the lost agent
        fleet.start_agent(victim)
        for name in others:
            wait_until(
                lambda n=name: _running_after(obs, n, held_at - 1),
                timeout=60,
                what=f"{name} resumes",
            )
        codes = fleet.wait_done(timeout=120)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    sc = fleet.scenario
    _, z, filled = obs.samples()
    assert filled == 0
    assert float(np.max(np.abs(z - consensus_run(sc).z))) == 0.0


@pytest.mark.slow
def test_realtime_consensus_converges_and_survives_a_lost_agent(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    """paper-e1 (every agent hears every other: the lost one's neighbours are the team),
    realtime: the agents agree on an epoch without a coordinator; agent 2 SIGKILLed: the
    others HOLD ("stale state from agent-2"); restarted, it adopts their epoch and its
    last estimate, they resume, and the run ends in the shape."""
    fleet = Fleet(
        spawn,
        zenoh_router[1],
        SCENARIOS / "paper-e1.toml",
        ["--coordination", "consensus", "--mode", "realtime", "--duration", "10"],
    )
    victim = 2
    others = [f"agent-{i}" for i in range(1, 5) if i != victim]
    with probe(fleet) as obs:
        _start_agents(fleet)
        _wait_tick(obs, 25)
        fleet.children[f"agent-{victim}"].kill()
        for name in others:
            wait_until(
                lambda n=name: _holding(obs, n, f"stale state from agent-{victim}"),
                timeout=15,
                what=f"{name} HOLD",
            )
        last = obs.newest_state(victim)
        assert last is not None
        fleet.start_agent(victim)
        for name in others:
            wait_until(
                lambda n=name: _running_after(obs, n, last.tick), timeout=30, what=f"{name} resumes"
            )
        codes = fleet.wait_done(timeout=90)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    _, z, _ = obs.samples()
    assert shape_error(z[-1], fleet.scenario.graph.edges, fleet.scenario.shape_sq)[0] < 1e-3
