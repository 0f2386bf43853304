"""`shapeform up --record`: the recorder runs as a child of `up`; `analyze --json` of the
recording agrees with `up --json` (same samples, same formation functions)."""

from __future__ import annotations

import json

from shapeform.recording import read_run

from shapeform import cli
from tests.helpers import REPO, shapeform_cmd

SCENARIO = REPO / "scenarios" / "paper-e1.toml"
#: Keys of `up --json` that describe the launcher's run, not the formation.
LAUNCHER_KEYS = {
    "integrator",
    "observed",
    "mode",
    "run_dir",
    "children",
    "child_restarts",
    "recording",
}


def test_analyze_of_up_record_agrees_with_up(spawn, tmp_path, capsys):
    out = tmp_path / "run.mcap"
    child = spawn(shapeform_cmd("up", str(SCENARIO), "--duration", "3", "--json", "--run-dir",
                                str(tmp_path / "run"), "--record", str(out)),
                  timeout=120)  # fmt: skip
    assert child.proc.wait(timeout=110) == 0, child.stderr_lines[-30:]
    child.close()
    up = json.loads(child.stdout_lines[-1])
    assert up["recording"] == str(out) and up["children"]["recorder"] == 0
    run = read_run(out)
    assert (
        not run.truncated and run.scenario is not None and run.scenario.hash == up["scenario_hash"]
    )

    assert cli.main(["analyze", str(out), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    for key, value in up.items():
        if key not in LAUNCHER_KEYS:
            assert got[key] == value, key
    assert got["integrator"] == "recorded" and up["integrator"] == "distributed-lockstep"
    assert got["missing_states"] == 0 and got["recorded_ticks"] == up["ticks"] + 1
    # no sequence gaps on any key: snapshot answers do not take numbers from coordinator/status
    assert run.gaps is not None
    gaps = {(s.key, s.missing) for s in run.gaps.streams if s.missing}
    assert not gaps, gaps
    assert (
        got["messages"]["State"] >= 4 * (up["ticks"] + 1)
        and got["messages"]["Gains"] >= up["ticks"]
    )
