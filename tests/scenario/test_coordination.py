"""``[control] coordination`` and ``consensus_rounds`` (issue 17): the default, the
refusals naming the key, the scale modes consensus runs, the CLI override, and `simulate`
running formation.consensus in that mode."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shapeform.formation.consensus import simulate_law
from shapeform.scenario import ScenarioError, load_scenario, parse_scenario
from shapeform.scenario.law import consensus_law, law_for

ROOT = Path(__file__).resolve().parents[2]
E1 = ROOT / "scenarios" / "paper-e1.toml"
BASE = """name = "tri"
[formation]
agents = 4
edges = [[1,2],[2,3],[3,4],[1,3],[4,1]]
shape_sq = [3,3,3,2,3]
initial = [[0,0],[1,0],[1,2],[0,2]]
[control]
duration = 2
"""


def _parse(extra: str, *, overrides: dict | None = None):  # type: ignore[no-untyped-def]
    return parse_scenario(BASE + extra, overrides=overrides)


def test_default_is_the_coordinator() -> None:
    sc = _parse("")
    assert sc.control.coordination == "coordinator"
    assert sc.control.consensus_rounds == 3
    assert sc.control.consensus_warmup_rounds == 10


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (
            'coordination = "gossip"',
            '[control] coordination: expected "coordinator" or "consensus"',
        ),
        ("coordination = 1", "[control] coordination: expected"),
        ("consensus_rounds = 0", "[control] consensus_rounds: expected an integer >= 1, found 0"),
        ("consensus_rounds = 2.5", "[control] consensus_rounds: expected an integer >= 1"),
        ("consensus_rounds = true", "[control] consensus_rounds: expected an integer >= 1"),
        ("consensus_rounds = 1000", "[control] consensus_rounds: must be at most 100"),
        (
            "consensus_warmup_rounds = -1",
            "[control] consensus_warmup_rounds: expected an integer >= 0",
        ),
        ("consensus_warmup_rounds = 1.5", "[control] consensus_warmup_rounds: expected an integer"),
    ],
)
def test_bad_values_name_the_key(extra: str, needle: str) -> None:
    with pytest.raises(ScenarioError, match=None) as info:
        _parse(extra)
    assert needle in str(info.value)


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ("[mission]\nwaypoints = [[5.0, 0.0]]\ncruise = 0.5\n", "[mission]"),
        ("[safety]\nmin_separation = 0.1\n", "[safety]"),
    ],
)
def test_consensus_refuses_what_needs_every_agent(table: str, needle: str) -> None:
    _parse(table)  # the coordinator runs it
    with pytest.raises(ScenarioError) as info:
        _parse('coordination = "consensus"\n' + table)
    text = str(info.value)
    assert text.startswith('[control] coordination: "consensus" cannot run a scenario with ')
    assert needle in text and 'use coordination = "coordinator"' in text


@pytest.mark.parametrize("scale", ['"varying"', '"optimal-constant"', "0.4", "{ final = 0.4 }"])
def test_every_scale_mode_runs_in_consensus(scale: str) -> None:
    """Each mode: the consensus run ends within 1% of the coordinator's Euler run (final
    scale), J within 5%; consensus_law takes the coordinator's s_c* and Pi."""
    from shapeform.app.reference import reference_run

    body = f"scale = {scale}\n" + ("duration = 20\n" if "final" in scale else "duration = 2\n")
    base = BASE.replace("duration = 2\n", "")
    sc = parse_scenario(base + 'coordination = "consensus"\n' + body)
    ref = parse_scenario(base + body)
    _, _, mine = reference_run(sc, integrator="euler")
    _, _, theirs = reference_run(ref, integrator="euler")
    assert mine["coordination"] == "consensus"
    assert mine["final_scale"] == pytest.approx(theirs["final_scale"], rel=0.01)
    assert mine["cost_J"] == pytest.approx(theirs["cost_J"], rel=0.05)
    law = law_for(sc)
    cl = consensus_law(sc, law)
    assert cl.constant_scale == law.constant_scale
    np.testing.assert_array_equal(cl.axis_gains, law.axis_gains)


def test_the_override_beats_the_file_and_enters_the_hash() -> None:
    plain = load_scenario(E1)
    sc = load_scenario(E1, overrides={"coordination": "consensus"})
    assert sc.control.coordination == "consensus"
    assert sc.hash != plain.hash
    with pytest.raises(ScenarioError, match=r"\[control\] coordination: expected"):
        load_scenario(E1, overrides={"coordination": "nobody"})


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shapeform", *args], capture_output=True, text=True, timeout=120
    )


def test_simulate_runs_simulate_consensus() -> None:
    proc = _cli("simulate", str(E1), "--coordination", "consensus", "--duration", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    sc = load_scenario(E1, overrides={"coordination": "consensus", "duration": 2.0})
    run = simulate_law(sc.graph, consensus_law(sc), sc.initial, dt=sc.control.dt, ticks=sc.ticks)
    np.testing.assert_array_equal(np.array(out["final_positions"]), run.z[-1])
    assert out["coordination"] == "consensus"
    assert out["consensus_rounds"] == 3
    assert run.estimates.shape == (sc.ticks, sc.n, 4)
    assert out["consensus_error_final"] < 1e-9


def test_bad_flag_is_one_line_exit_2() -> None:
    proc = _cli("simulate", str(E1), "--coordination", "nobody")
    assert proc.returncode == 2
    assert "--coordination" in proc.stderr and "Traceback" not in proc.stderr


def test_no_coordinator_runs_in_consensus_mode() -> None:
    proc = _cli("coordinator", str(E1), "--coordination", "consensus", "--check")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and '[control] coordination is "consensus"' in lines[0], proc.stderr
