"""Consensus mode recorded (issue 17): `up --coordination consensus --record` then
`analyze`: each agent's recorded estimate of s* against s* of the recorded positions is
the consensus error simulate_consensus reports (to 1e-12), in the JSON, the CSV and a
figure panel."""

from __future__ import annotations

import csv
import json

import numpy as np
from shapeform.app.analysis import analyze_run, load_recording
from shapeform.app.analysis.plots import figure_of
from shapeform.app.reference import consensus_run
from shapeform.scenario import load_scenario

from shapeform import cli
from tests.app.test_consensus_up import STRIP
from tests.helpers import shapeform_cmd


def test_analyze_shows_the_consensus_error(spawn, tmp_path, capsys):
    path = tmp_path / "strip-8.toml"
    path.write_text(STRIP)
    out = tmp_path / "run.mcap"
    child = spawn(shapeform_cmd("up", str(path), "--mode", "lockstep", "--json", "--run-dir",
                                str(tmp_path / "run"), "--record", str(out)),
                  timeout=150)  # fmt: skip
    assert child.proc.wait(timeout=140) == 0, child.stderr_lines[-30:]
    child.close()
    assert cli.main(["analyze", str(out), "--json", "--csv", str(tmp_path / "csv")]) == 0
    got = json.loads(capsys.readouterr().out)
    sc = load_scenario(path, overrides={"mode": "lockstep"})
    ref = consensus_run(sc)
    assert got["coordination"] == "consensus" and got["consensus_rounds"] == 1
    assert got["consensus_estimates"] == sc.ticks * sc.n
    an = analyze_run(load_recording(out))
    err = an.consensus_error()
    np.testing.assert_allclose(err[:-1], ref.scale_error, rtol=0, atol=1e-12)
    assert np.isnan(err[-1]).all()  # no estimate of the final tick (no rounds after it)
    assert got["consensus_error_max"] == float(np.abs(ref.scale_error).max())
    assert got["consensus_error_max"] > 1e-3  # one round on the strip: a real consensus
    with (tmp_path / "csv" / "consensus.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == sc.ticks * sc.n
    assert float(rows[0]["s_star_error"]) == err[0, 0]
    fig = figure_of(an)
    assert "consensus error in s*" in [ax.get_title() for ax in fig.axes]
