"""`shapeform analyze` on synthetic recordings (an in-process Euler run published as real
messages into an MCAP file): the metrics equal the reference's, missing and cut data are
reported, target figures come from the Estimates, bad files are refused by name."""

from __future__ import annotations

import csv
import json
import math

import pytest
from shapeform.app.analysis import AnalysisError, analyze_run, load_recording
from shapeform.formation.metrics import run_metrics
from shapeform.formation.simulate import trajectory_from_samples
from shapeform.recording import RunWriter
from shapeform.scenario.law import law_for

from shapeform import cli
from tests.analysis.synthetic import ESTIMATE_OFFSET, euler_reference, write_synthetic
from tests.helpers import REPO

E1 = REPO / "scenarios" / "paper-e1.toml"
E4 = REPO / "scenarios" / "paper-e4.toml"
#: Keys of the reference metrics that legitimately differ (how the samples were made).
DIFFERENT = {"integrator"}


@pytest.fixture(scope="module")
def e1_run():
    return euler_reference(E1, {"duration": 2.0})


def _analyze_json(path, capsys) -> dict:
    assert cli.main(["analyze", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_analyze_equals_the_euler_reference(tmp_path, capsys, e1_run):
    scenario, traj = e1_run
    syn = write_synthetic(tmp_path / "e1.mcap", scenario, traj)
    got = _analyze_json(syn.path, capsys)
    reference = run_metrics(traj, law_for(scenario), shape_points=scenario.shape_points)
    for key, value in reference.items():
        if key not in DIFFERENT:
            assert got[key] == value, key
    assert got["integrator"] == "recorded"
    assert (got["recorded_ticks"], got["missing_states"], got["truncated"]) == (101, 0, False)
    assert got["gaps"] == {"missing": 0, "gap_events": 0, "restarts": 0, "missing_at_close": None}
    assert got["messages"] == {"Gains": 101, "State": 404}
    assert got["scenario_hash"] == scenario.hash and got["fleet"] == "paper-e1"
    assert "target_estimate" not in got


def test_missing_malformed_and_foreign_states_are_counted(tmp_path, e1_run):
    scenario, traj = e1_run
    syn = write_synthetic(
        tmp_path / "holes.mcap", scenario, traj, drop={(10, 2), (11, 2), (40, 4)}, extras=True
    )
    analysis = analyze_run(load_recording(syn.path))
    m = analysis.metrics
    assert (m["missing_states"], m["recorded_ticks"], m["ticks"]) == (3, 98, 100)
    assert m["dropped"] == {"foreign_scenario": 1, "malformed": 1}
    assert analysis.filled[10, 1] and analysis.filled[11, 1] and not analysis.filled[12, 1]
    assert (analysis.z[11, 1] == traj.z[9, 1]).all()  # carried forward from tick 9
    assert m["gaps"]["missing"] == 3  # the lost States left holes in their senders' sequences
    assert m["shape_error"] == pytest.approx(run_metrics(traj, analysis.law)["shape_error"])


def test_a_cut_file_is_analysed_up_to_the_cut(tmp_path, capsys, e1_run):
    scenario, traj = e1_run
    syn = write_synthetic(tmp_path / "cut.mcap", scenario, traj, cut_after_tick=60)
    got = _analyze_json(syn.path, capsys)
    assert got["truncated"] is True and got["ticks"] == 60
    law = law_for(scenario)
    expected = run_metrics(
        trajectory_from_samples(law, traj.t[:61], traj.z[:61], integrator="recorded"), law
    )
    for key, value in expected.items():
        assert got[key] == value, key


def test_cut_notice_goes_to_stderr(tmp_path, capsys, e1_run):
    scenario, traj = e1_run
    syn = write_synthetic(tmp_path / "cut.mcap", scenario, traj, cut_after_tick=30)
    assert cli.main(["analyze", str(syn.path)]) == 0
    captured = capsys.readouterr()
    assert "was cut" in captured.err and "analysed up to the cut" in captured.err
    assert "truncated                        True" in captured.out


def test_target_figures_from_the_estimates(tmp_path, capsys):
    scenario, traj = euler_reference(E4, {"duration": 1.0})
    syn = write_synthetic(tmp_path / "e4.mcap", scenario, traj)
    got = _analyze_json(syn.path, capsys)
    x, y = scenario.target.position
    assert got["target_estimate"] == pytest.approx([x + ESTIMATE_OFFSET[0], y + ESTIMATE_OFFSET[1]])
    assert got["target_error"] == pytest.approx(math.hypot(*ESTIMATE_OFFSET))
    from shapeform.formation.localization import fisher_determinant

    sigma = math.radians(scenario.target.bearing_noise_deg)
    assert got["fim_det_final"] == pytest.approx(
        fisher_determinant(traj.z[-1], scenario.target.position, sigma)
    )
    assert got["estimates"] == len(traj.t)
    assert got["similarity_error"] is not None  # E4 gives shape points


def test_csv_export(tmp_path, e1_run):
    scenario, traj = e1_run
    syn = write_synthetic(tmp_path / "e1.mcap", scenario, traj, drop={(3, 1)})
    assert cli.main(["analyze", str(syn.path), "--csv", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "states.csv") as f:
        states = list(csv.DictReader(f))
    with open(tmp_path / "csv" / "metrics.csv") as f:
        per_tick = list(csv.DictReader(f))
    with open(tmp_path / "csv" / "gains.csv") as f:
        gains = list(csv.DictReader(f))
    assert len(states) == 101 * 4 and len(per_tick) == 101 and len(gains) == 101
    row = next(r for r in states if r["tick"] == "3" and r["agent"] == "1")
    assert row["carried_forward"] == "True" and float(row["x"]) == traj.z[2, 0, 0]
    analysed = analyze_run(load_recording(syn.path)).metrics
    assert float(per_tick[-1]["cumulative_J"]) == pytest.approx(analysed["cost_J"])
    assert analysed["cost_J"] != pytest.approx(
        run_metrics(traj, law_for(scenario))["cost_J"]
    )  # the hole counts
    assert float(gains[0]["scale"]) == pytest.approx(traj.scale[0])


def test_refuses_files_it_cannot_analyse(tmp_path, capsys):
    text = tmp_path / "not.mcap"
    text.write_text("hello")
    assert cli.main(["analyze", str(text)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert cli.main(["analyze", str(tmp_path / "missing.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
    bare = tmp_path / "bare.mcap"
    with RunWriter(bare, fsync=False):
        pass
    with pytest.raises(AnalysisError, match="no scenario stored"):
        load_recording(bare)


def test_a_hash_the_stored_scenario_does_not_reproduce_is_refused(tmp_path, e1_run):
    scenario, _ = e1_run
    path = tmp_path / "old.mcap"
    with RunWriter(path, fsync=False) as w:  # as files written before overrides were stored
        w.add_scenario(scenario.text, scenario.hash)
    with pytest.raises(AnalysisError, match="the file stores no overrides"):
        load_recording(path)


def test_no_complete_tick_is_refused(tmp_path, e1_run):
    scenario, traj = e1_run
    drop = {(k, 1) for k in range(len(traj.t))}
    syn = write_synthetic(tmp_path / "no-agent-1.mcap", scenario, traj, drop=drop)
    with pytest.raises(AnalysisError, match="no tick has the State of all 4 agents"):
        analyze_run(load_recording(syn.path))
