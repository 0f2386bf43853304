"""Exit codes: 2 for bad input, 1 for a run that failed (docs: exit codes).

A router that cannot be reached is not bad input: every process that needs the bus gives up
after its connection retries with one line and exit 1 (it was 2, the code of a bad file or
flag, before). Run as real processes against a loopback port nobody listens on, all at once
(each retries for about 10 s); a bad flag of the same commands is still 2.
"""

from __future__ import annotations

import subprocess

import pytest

from tests.helpers import REPO, free_port, shapeform_cmd

E1 = str(REPO / "scenarios" / "paper-e1.toml")
E4 = str(REPO / "scenarios" / "paper-e4.toml")
COMMANDS = {
    "agent": ["agent", E1, "--id", "1"],
    "coordinator": ["coordinator", E1],
    "localizer": ["localizer", E4],
    "bridge": ["bridge", E1, "--mavlink", "udpout:127.0.0.1:9"],
}


@pytest.mark.slow
def test_a_bus_that_cannot_be_reached_is_exit_1_with_one_line(tmp_path) -> None:
    nobody = f"tcp/127.0.0.1:{free_port()}"
    procs = {
        name: subprocess.Popen(
            shapeform_cmd(*argv, "--connect", nobody),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
        for name, argv in COMMANDS.items()
    }
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.startswith("shapeform: error:")]
        assert proc.returncode == 1, (name, proc.returncode, err[-2000:])
        assert len(lines) == 1 and "cannot open a session" in lines[0], (name, err[-2000:])
        assert "Traceback" not in err, (name, err[-2000:])


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_bad_flag_of_the_same_commands_is_still_exit_2(name: str) -> None:
    done = subprocess.run(
        shapeform_cmd(*COMMANDS[name], "--rate-hz", "-5"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, (name, done.stderr[-1000:])
    assert done.stderr.strip().splitlines()[-1].startswith("shapeform: error:"), done.stderr
