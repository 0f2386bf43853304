"""The Python API (``shapeform.api``, re-exported by ``shapeform``): scenarios edited in code
give the scenario, hash and ``--json`` object the CLI gives for the same flags."""

from __future__ import annotations

import json
import math
import subprocess
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure
from shapeform.app.analysis import AnalysisError
from shapeform.scenario import ScenarioError, bundled_scenarios, load_scenario

import shapeform as sf
from shapeform import cli
from shapeform.api.scenarios import to_toml
from shapeform.errors import ShapeformError
from tests.analysis.synthetic import euler_reference, write_synthetic
from tests.helpers import PYTHON, REPO

E1 = REPO / "scenarios" / "paper-e1.toml"
#: E1 with the shape given as points, so that similarity_error is computed too.
E1_POINTS = {"shape_points": [[0, 0], [1.5, 0], [1.5, 1.5], [0, 1.5]]}


def _cli_json(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    assert cli.main(list(argv)) == 0
    return capsys.readouterr().out.strip()


def test_import_shapeform_loads_no_api() -> None:
    code = "import sys, shapeform; print('shapeform.api' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([PYTHON, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    assert sf.load is sf.api.load and "simulate" in dir(sf)
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        sf.simulat  # noqa: B018


def test_the_api_package_ships_in_the_wheel() -> None:
    packages = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {p.parent.name for p in (REPO / "shapeform").glob("*/__init__.py")}
    assert {f"shapeform.{f}" for f in folders} <= set(packages["packages"])


def test_load_by_name_path_scenario_and_dict() -> None:
    by_name = sf.load("paper-e1")
    assert by_name == sf.load(E1) == sf.load(load_scenario(E1)) == sf.load(by_name)
    assert by_name.hash == load_scenario(E1).hash and by_name.overrides == {}
    from_dict = sf.load(by_name.document)
    a, b = from_dict.scenario, by_name.scenario
    assert (a.name, a.control, a.bus, a.target) == (b.name, b.control, b.bus, b.target)
    for field in ("shape_sq", "initial"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(a.graph.edges, b.graph.edges)


@pytest.mark.parametrize(
    ("changes", "flags"),
    [
        ({"gain": 0.5}, {"gain": 0.5}),
        ({"gain": 2}, {"gain": 2.0}),  # --gain 2 is a float
        ({"scale": 0.3, "duration": 5}, {"scale": 0.3, "duration": 5.0}),
        ({"scale": "final=0.4"}, {"scale": {"final": 0.4}}),
        ({"scale": {"final": 0.4}, "mode": "realtime"},
         {"scale": {"final": 0.4}, "mode": "realtime"}),
        ({"scale": "optimal-constant", "normalize": "size-free"},
         {"scale": "optimal-constant", "normalize": "size-free"}),
    ],
)  # fmt: skip
def test_override_edits_have_the_hash_of_the_flags(changes: dict, flags: dict) -> None:
    base = sf.load("paper-e1")
    edited = base.replace(**changes)
    assert edited.hash == load_scenario(E1, overrides=flags).hash
    assert edited.text == base.text and base.overrides == {}  # the original is unchanged
    assert edited.replace(**dict.fromkeys(changes)) == base  # None drops an override


def test_document_edits_are_validated_and_rewrite_the_text() -> None:
    base = sf.load("paper-e1")
    initial = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.5]])
    moved = base.replace(initial=initial, name="e1-moved")
    np.testing.assert_array_equal(moved.scenario.initial, initial)
    assert moved.name == "e1-moved" and moved.hash != base.hash
    assert tomllib.loads(moved.text)["formation"]["initial"] == initial.tolist()
    points = base.replace(**E1_POINTS)
    assert "shape_sq" not in points.document["formation"]
    assert points.scenario.shape_points is not None
    aimed = base.replace(target={"position": [2.3, 0.5], "seed": 3})
    assert aimed.scenario.target is not None and aimed.scenario.target.seed == 3
    assert aimed.replace(target=None).scenario.target is None
    assert base.replace(control={"gain": 3}).scenario.control.law.gain == 3.0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"gain": -1}, r"\[control\] gain: must be > 0, found -1"),
        ({"gian": 1}, r"unknown key 'gian' \(did you mean 'gain'\?\); known: name, scale,"),
        ({"initial": [[0, 0], [1, 0]]}, r"\[formation\] initial: expected 4 points"),
        ({"edges": [[1, 9]]}, r"edges\[0\] joins agent 9, but the scenario has 4 agents"),
        ({"scale": "fast"}, r"\[control\] scale: expected \"varying\""),
        ({"scale": "final=big"}, r"\[control\] scale: expected final=LAMBDA"),
        ({"target": [1, 2]}, r"\[target\]: expected a table \(a dict\) or None, found list"),
        ({"target": {"position": [1]}}, r"\[target\] position: expected \[x, y\]"),
        ({"duration": math.inf}, r"\[control\] duration: must be finite"),
        ({"url": object()}, r"\[mavlink\] url: expected a number, string, boolean, list or table"),
    ],
)
def test_a_bad_edit_raises_the_scenario_error_naming_the_key(changes: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        sf.load("paper-e1").replace(**changes)


@pytest.mark.parametrize("name", sorted(bundled_scenarios()))
def test_to_toml_round_trips_every_bundled_scenario(name: str) -> None:
    spec = sf.load(name)
    assert tomllib.loads(to_toml(spec.document)) == spec.document


_toml_values = st.recursive(
    st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False) | st.text(),
    lambda inner: st.lists(inner, max_size=4),
    max_leaves=8,
)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.text(min_size=1), _toml_values, max_size=4))
def test_to_toml_round_trips_values(table: dict) -> None:
    assert tomllib.loads(to_toml({"t": table})) == {"t": table}


@pytest.mark.parametrize("integrator", ["ode", "euler"])
def test_simulate_gives_the_json_of_the_cli(capsys, tmp_path, integrator: str) -> None:
    run = sf.simulate("paper-e1", integrator=integrator, gain=0.5, duration=4)
    flags = ["--integrator", integrator, "--gain", "0.5", "--duration", "4", "--json"]
    assert run.to_json() == _cli_json(capsys, "simulate", "paper-e1", *flags)
    assert run.z.shape == (201, 4, 2) and run.t.shape == run.scale.shape == run.loss.shape == (201,)
    np.testing.assert_array_equal(run.z[-1], run.metrics["final_positions"])
    assert run.warning is None
    figure = run.plot(tmp_path / "e1.png")
    assert isinstance(figure, Figure) and (tmp_path / "e1.png").stat().st_size > 10_000


def test_simulate_warns_as_the_cli_does(capsys) -> None:
    with pytest.warns(UserWarning, match="saturates max_speed") as caught:
        run = sf.simulate("paper-e1", gain=1000, duration=1, integrator="euler")
    assert cli.main(["simulate", "paper-e1", "--gain", "1000", "--duration", "1",
                     "--integrator", "euler", "--json"]) == 0  # fmt: skip
    out, err = capsys.readouterr()
    assert run.to_json() == out.strip()
    assert (
        err.strip()
        == f"shapeform: warning: {caught[0].message}"
        == f"shapeform: warning: {run.warning}"
    )


def test_simulate_reports_similarity_for_shape_points() -> None:
    run = sf.simulate(sf.load("paper-e1", **E1_POINTS), duration=10)
    assert run.metrics["similarity_error"] is not None


def test_scan_gives_the_json_of_the_cli(capsys, tmp_path) -> None:
    result = sf.scan("paper-e1", "0.2:0.6:0.2", duration=5)
    flags = ["--scales", "0.2:0.6:0.2", "--duration", "5", "--json"]
    assert result.to_json() == _cli_json(capsys, "scan", "paper-e1", *flags)
    assert sf.scan("paper-e1", [0.2, 0.4, 0.6], duration=5).metrics == result.metrics
    np.testing.assert_array_equal(result.scales, [0.2, 0.4, 0.6])
    assert result.cost_J.argmin() == 1 and result.total_route.shape == (3,)
    assert isinstance(result.plot(tmp_path / "scan.png"), Figure)


@pytest.mark.parametrize(
    ("scales", "match"),
    [
        ("1:0:1", r"--scales: need 0 < START <= STOP"),
        ([], "scales: expected at least one scale, found none"),
        ([0.5, -1], r"\[control\] scale: a fixed scale must be positive and finite, found -1"),
    ],
)
def test_scan_refuses_bad_scales(scales: object, match: str) -> None:
    with pytest.raises(ShapeformError, match=match):
        sf.scan("paper-e1", scales, duration=1)  # type: ignore[arg-type]


def test_recording_gives_the_json_and_arrays_of_analyze(capsys, tmp_path) -> None:
    scenario, traj = euler_reference(E1, {"duration": 2.0})
    path = write_synthetic(tmp_path / "e1.mcap", scenario, traj).path
    recording = sf.Recording(path)
    assert recording.to_json() == _cli_json(capsys, "analyze", str(path), "--json")
    np.testing.assert_array_equal(recording.z, traj.z)
    assert recording.t.shape == (101,) and not recording.filled.any() and recording.notice is None
    assert recording.spec == sf.load("paper-e1", duration=2.0)
    again = sf.simulate(recording.spec, integrator="euler")
    np.testing.assert_array_equal(again.z, recording.z)
    assert isinstance(recording.plot(tmp_path / "e1.png"), Figure)


def test_a_missing_or_foreign_recording_raises_the_analysis_error(tmp_path) -> None:
    with pytest.raises(AnalysisError, match="no such recording"):
        sf.Recording(tmp_path / "none.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(AnalysisError, match="junk.mcap"):
        sf.Recording(tmp_path / "junk.mcap")


def test_results_print_as_one_json_line() -> None:
    run = sf.simulate("paper-e1", duration=1)
    assert json.loads(run.to_json()) == run.metrics and "\n" not in run.to_json()
    assert "paper-e1" in repr(run.spec) and len(repr(run)) < 300


def test_a_fleet_starts_nothing_before_its_with_block(tmp_path) -> None:
    fleet = sf.up("paper-e1", run_dir=tmp_path, gain=0.5)
    assert fleet.pids == {} and fleet.metrics is None
    with pytest.raises(sf.FleetError, match="not running: use it in a with block"):
        fleet.progress()
    assert (tmp_path / "paper-e1.toml").read_text() == sf.load("paper-e1").text
    assert fleet.plan.scenario.hash == sf.load("paper-e1", gain=0.5).hash
    agent = next(s for s in fleet.plan.specs if s.name == "agent-1")
    assert agent.args[:4] == ("agent", str(tmp_path / "paper-e1.toml"), "--gain", "0.5")


def test_a_fleet_can_group_its_agents(tmp_path) -> None:
    fleet = sf.up("paper-e1", run_dir=tmp_path, agents_per_process=3)
    agents = [s for s in fleet.plan.specs if s.name.startswith("agent")]
    assert [(s.name, s.args[s.args.index("--id") + 1]) for s in agents] == [
        ("agents-1-3", "1-3"),
        ("agent-4", "4"),
    ]


def test_up_refuses_what_shapeform_up_refuses(tmp_path) -> None:
    with pytest.raises(ShapeformError, match="--arm-and-fly needs the bridge"):
        sf.up("paper-e1", run_dir=tmp_path, arm_and_fly=True)
