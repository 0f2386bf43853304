"""Several agents in one process (issue 20): ``shapeform agent --id 1-3`` runs them on one
Zenoh session, each its own run and thread; ``up --agents-per-process K`` groups the fleet.
Lockstep in the grouped layout still equals the in-process run bit for bit (coordinator
and consensus), realtime converges, a signal stops every hosted agent, bad lists are
refused with one line."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from shapeform.app.plan import agent_groups, fleet_specs, plan_up
from shapeform.app.reference import consensus_run, reference_run
from shapeform.formation.simulate import simulate_euler
from shapeform.runtime.bus import alive_senders, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from shapeform.commands.agent import group_name, parse_agent_ids
from shapeform.commands.up import options_from_args
from shapeform.errors import UsageError
from tests.app.fleet import SCENARIOS, Fleet, probe
from tests.app.test_faults import _holding, _wait_tick
from tests.app.test_launcher import up_args
from tests.app.test_up_lockstep import run_up
from tests.helpers import Child, shapeform_cmd, wait_until

E1 = SCENARIOS / "paper-e1.toml"


# -- the id lists and the groups (no processes) ------------------------------------------
@pytest.mark.parametrize(
    ("text", "ids"),
    [("3", (3,)), ("1,2,3", (1, 2, 3)), ("1-4", (1, 2, 3, 4)), ("4, 1-2", (4, 1, 2))],
)
def test_id_lists(text: str, ids: tuple[int, ...]) -> None:
    assert parse_agent_ids(text, n=4, scenario="e1") == ids


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("x", "found 'x'"),
        ("1,,2", "found ''"),
        ("1-", "found '1-'"),
        ("-1", "found '-1'"),
        ("0-2", "has agents 1..4"),
        ("2-9", "has agents 1..4"),
        ("3-1", "the range 3-1 is empty"),
        ("1,2-3,2", "agent 2 is listed twice"),
    ],
)
def test_bad_id_lists_name_the_flag(text: str, why: str) -> None:
    with pytest.raises(UsageError, match="^--id ") as err:
        parse_agent_ids(text, n=4, scenario="e1")
    assert why in str(err.value)


def test_groups_and_their_names() -> None:
    assert agent_groups(4, 1) == [(1,), (2,), (3,), (4,)]
    assert agent_groups(7, 3) == [(1, 2, 3), (4, 5, 6), (7,)]
    assert agent_groups(4, 10) == [(1, 2, 3, 4)]
    with pytest.raises(UsageError, match="--agents-per-process"):
        agent_groups(4, 0)
    assert [group_name(g) for g in agent_groups(7, 3)] == ["agents-1-3", "agents-4-6", "agent-7"]
    assert group_name((1, 4)) == "agents-1,4"


def test_fleet_specs_grouped() -> None:
    sc = load_scenario(E1)
    specs = fleet_specs(
        sc, (str(E1),), endpoint="tcp/127.0.0.1:7447", fleet="f", secure=None, agents_per_process=3
    )
    assert [s.name for s in specs] == ["router", "coordinator", "agents-1-3", "agent-4"]
    assert specs[2].args[specs[2].args.index("--id") + 1] == "1-3"
    assert specs[3].args[specs[3].args.index("--id") + 1] == "4"
    assert all(s.finishes for s in specs[1:])


def test_up_refuses_secure_with_grouped_agents_and_a_bad_k(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--agents-per-process > 1 cannot be combined"):
        plan_up(
            options_from_args(
                up_args("--secure", "--agents-per-process", "2", "--run-dir", str(tmp_path))
            )
        )
    with pytest.raises(UsageError, match="--agents-per-process must be an integer >= 1"):
        plan_up(
            options_from_args(
                up_args("--agents-per-process", "0", "--run-dir", str(tmp_path / "x"))
            )
        )
    assert not (tmp_path / "x").exists()  # refused before the run directory was made


# -- the command line ----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("ids", ["1,x", "0-2", "1,1"])
def test_agent_refuses_a_bad_id_list_in_one_line(spawn: Callable[..., Child], ids: str) -> None:
    child = spawn(shapeform_cmd("agent", str(E1), "--id", ids), timeout=60.0)
    code = child.proc.wait(timeout=60.0)
    child.close()
    assert code == 2
    assert len(child.stderr_lines) == 1, child.stderr_lines
    assert child.stderr_lines[0].startswith(f"shapeform: error: --id {ids}: ")
    assert not child.stdout_lines


@pytest.mark.slow
def test_agent_refuses_several_ids_with_a_bus_user(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    secret = tmp_path / "pw"
    secret.write_text("pw\n")
    cmd = shapeform_cmd(
        "agent", str(E1), "--id", "1-2", "--user", "agent-1", "--password-file", str(secret)
    )
    child = spawn(cmd, timeout=60.0)
    code = child.proc.wait(timeout=60.0)
    child.close()
    assert code == 2
    assert len(child.stderr_lines) == 1, child.stderr_lines
    assert "--id 1-2: agents in one process share one session" in child.stderr_lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_signal_stops_every_hosted_agent(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str], mode: str
) -> None:
    """Four agents in one process wait for a coordinator that never comes; each has its own
    liveliness token; SIGTERM ends all four (exit 0) and takes every token away. Realtime:
    the four run on one thread (runtime.ticking.realtime_together), lockstep one each."""
    _, endpoint = zenoh_router
    fleet = f"hosted-{mode}"
    cmd = ("agent", str(E1), "--id", "1-4", "--connect", endpoint, "--fleet", fleet)
    cmd += ("--mode", mode)
    child = spawn(shapeform_cmd(*cmd), timeout=90.0)
    agents = {f"agent-{i}" for i in range(1, 5)}
    with open_session(BusConfig(mode="client", connect=(endpoint,)), retry_s=10.0) as session:
        wait_until(
            lambda: alive_senders(session, fleet, timeout=1.0) == agents,
            timeout=30.0,
            interval=0.2,
            what="the four hosted agents' liveliness tokens",
        )
        child.proc.send_signal(signal.SIGTERM)
        code = child.proc.wait(timeout=20.0)
        assert code == 0, "\n".join(child.stderr_lines[-20:])
        wait_until(
            lambda: not alive_senders(session, fleet, timeout=1.0),
            timeout=10.0,
            interval=0.2,
            what="the tokens to vanish",
        )
    child.close()
    stopped = [line for line in child.stderr_lines if "stopping at tick 0 (SIGTERM)" in line]
    assert sorted(line.split(": ")[0].split()[-1] for line in stopped) == sorted(agents)


# -- whole runs ----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-e1", "hexagon-6"])
def test_grouped_lockstep_equals_euler(
    spawn: Callable[..., Child], tmp_path: Path, name: str
) -> None:
    path = SCENARIOS / f"{name}.toml"
    args = ("--duration", "4", "--mode", "lockstep", "--agents-per-process", "3")
    metrics = run_up(spawn, tmp_path, str(path), *args)
    scenario = load_scenario(path, overrides={"duration": 4.0, "mode": "lockstep"})
    reference = simulate_euler(
        law_for(scenario), scenario.initial, duration=4.0, dt=scenario.control.dt
    )
    z = np.array(json.loads((tmp_path / "trajectory.json").read_text())["z"])
    assert z.shape == reference.z.shape
    diff = float(np.max(np.abs(z - reference.z)))
    assert diff == 0.0, f"max |z_up - z_euler| = {diff:.3e}"
    assert metrics["observed"]["carried_forward"] == 0
    assert metrics["observed"]["holds"] == 0
    groups = [group_name(g) for g in agent_groups(scenario.n, 3)]
    assert set(metrics["children"]) == {"router", "coordinator", *groups}
    assert all(code == 0 for name, code in metrics["children"].items() if name != "router")
    # one log per process, and each hosted agent names itself in it
    log = (tmp_path / "logs" / "agents-1-3.log").read_text()
    for i in (1, 2, 3):
        assert f"agent-{i}: done at tick 200" in log, log[-2000:]


@pytest.mark.slow
def test_grouped_lockstep_consensus_equals_simulate_consensus(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    """hexagon-6 without a coordinator, three agents per process: each agent's queryable,
    rounds and liveliness on the shared session; bit for bit simulate_consensus."""
    path = SCENARIOS / "hexagon-6.toml"
    args = ("--duration", "2", "--mode", "lockstep", "--coordination", "consensus")
    metrics = run_up(spawn, tmp_path, str(path), *args, "--agents-per-process", "3")
    sc = load_scenario(
        path, overrides={"duration": 2.0, "mode": "lockstep", "coordination": "consensus"}
    )
    reference = consensus_run(sc).z
    z = np.array(json.loads((tmp_path / "trajectory.json").read_text())["z"])
    assert z.shape == reference.shape
    assert float(np.max(np.abs(z - reference))) == 0.0
    assert metrics["observed"]["holds"] == 0
    assert set(metrics["children"]) == {"router", "agents-1-3", "agents-4-6"}


@pytest.mark.slow
def test_grouped_realtime_converges(spawn: Callable[..., Child], tmp_path: Path) -> None:
    args = ("--mode", "realtime", "--duration", "6", "--agents-per-process", "2")
    metrics = run_up(spawn, tmp_path, str(E1), *args)
    scenario = load_scenario(E1, overrides={"mode": "realtime", "duration": 6.0})
    _, _, reference = reference_run(scenario, integrator="ode")
    assert metrics["ticks"] == 300
    assert metrics["shape_error"] < 1e-3
    assert metrics["converged"] is True
    # realtime's path, hence its final scale, moves with late ticks under load (2.3% off in a
    # fresh-clone CI run of 5c3d644); 5% still tells the varying scale (0.287) from s_c* (0.5)
    assert abs(metrics["final_scale"] - reference["final_scale"]) <= 0.05 * reference["final_scale"]
    assert set(metrics["children"]) == {"router", "coordinator", "agents-1-2", "agents-3-4"}
    assert all(code == 0 for name, code in metrics["children"].items() if name != "router")
    # the two hosted agents ticked on one thread, and each still finished as itself
    log = (tmp_path / "logs" / "agents-3-4.log").read_text()
    for i in (3, 4):
        assert f"agent-{i}: done at tick 300" in log, log[-2000:]


@pytest.mark.slow
def test_a_killed_group_restarts_and_lockstep_still_equals_euler(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    """paper-e1 as two processes of two agents: SIGKILL of agents 1-2 at tick >= 50 holds
    agents 3 and 4 (naming a lost neighbour); started again, both hosted agents resume from
    the coordinator's snapshot and the run is still the Euler run bit for bit."""
    fleet = Fleet(spawn, zenoh_router[1], E1, ["--mode", "lockstep", "--duration", "20"])
    with probe(fleet) as obs:
        fleet.start_coordinator()
        fleet.start_agents("1-2")
        fleet.start_agents("3-4")
        _wait_tick(obs, 50)
        fleet.children["agents-1-2"].kill()
        for name in ("agent-3", "agent-4"):
            wait_until(
                lambda n=name: _holding(obs, n, "stale state from agent-"),
                timeout=15,
                what=f"{name} HOLD",
            )
        fleet.start_agents("1-2")
        codes = fleet.wait_done(timeout=120)
    assert all(code == 0 for code in codes.values()), (codes, fleet.logs())
    sc = fleet.scenario
    reference = simulate_euler(
        law_for(sc), sc.initial, duration=sc.control.duration, dt=sc.control.dt
    )
    _, z, filled = obs.samples()
    assert filled == 0
    assert float(np.max(np.abs(z - reference.z))) == 0.0
