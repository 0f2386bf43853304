"""The launcher: child specs, identical scenario arguments, start/ready/stop by PID."""

from __future__ import annotations

import argparse
import re
import signal as sig
import stat
from collections.abc import Callable
from pathlib import Path

import psutil
import pytest
from shapeform.app.launcher import PHASE_FLEET, PHASE_ROUTER, ChildSpec, Launcher, LaunchError
from shapeform.app.plan import fleet_specs, override_argv
from shapeform.app.secure import LAUNCHER_USER, prepare_secure, runtime_acl
from shapeform.scenario import load_scenario

from shapeform.commands.scenario_args import overrides_from_args
from shapeform.commands.up import options_from_args, register
from tests.app.fleet import SCENARIOS, overrides_of
from tests.helpers import Child, free_port, shapeform_cmd, wait_until

E1 = SCENARIOS / "paper-e1.toml"


def up_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["up", str(E1), *argv])


def test_children_get_the_same_scenario_hash_as_the_launcher() -> None:
    args = up_args("--duration", "4", "--scale", "final=0.3", "--mode", "realtime", "--gain", "0.5")
    mine = load_scenario(E1, overrides=overrides_from_args(args))
    options = options_from_args(args)
    passed = (str(options.scenario), *override_argv(options.overrides))
    theirs = load_scenario(passed[0], overrides=overrides_of(passed[1:]))
    assert theirs.hash == mine.hash


def test_fleet_specs_one_per_process_and_no_password_on_argv(tmp_path: Path) -> None:
    sc = load_scenario(E1)
    sec = prepare_secure(tmp_path, fleet="f", n_agents=sc.n)
    specs = fleet_specs(sc, (str(E1),), endpoint="tcp/127.0.0.1:7447", fleet="f", secure=sec)
    assert [s.name for s in specs] == [
        "router",
        "coordinator",
        "agent-1",
        "agent-2",
        "agent-3",
        "agent-4",
    ]
    assert specs[0].phase == PHASE_ROUTER and all(
        s.phase == PHASE_FLEET and s.finishes for s in specs[1:]
    )
    passwords = (tmp_path / "credentials").read_text()
    for spec in specs:
        assert not any(
            line.split(":", 1)[1] in " ".join(spec.args) for line in passwords.splitlines()
        )
    assert specs[2].env == {
        "SHAPEFORM_ZENOH_USER": "agent-1",
        "SHAPEFORM_ZENOH_PASSWORD_FILE": str(tmp_path / "secrets" / "agent-1"),
    }
    assert stat.S_IMODE((tmp_path / "secrets" / "agent-1").stat().st_mode) == 0o600
    users = {u for s in runtime_acl("f", 4)["subjects"] for u in s["usernames"]}
    assert LAUNCHER_USER in users and "agent-4" in users


def test_launcher_starts_waits_merges_logs_and_stops(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "merged.txt"
    with out.open("w") as stream, Launcher(tmp_path, out=stream, grace_s=5.0) as launcher:
        launcher.start_all(
            [
                ChildSpec(
                    "router",
                    ("router", "--listen", endpoint),
                    phase=PHASE_ROUTER,
                    ready=r"^router listening on ",
                )
            ]
        )
        bad = launcher.start(
            ChildSpec(
                "agent-1", ("agent", str(tmp_path / "missing.toml"), "--id", "1"), finishes=True
            )
        )
        bad.proc.wait(timeout=60)
        assert launcher.failed() == [("agent-1", 2)]
        assert launcher.finishers_done()
        launcher.stop_all()
        assert launcher.exit_codes()["router"] == 0  # stopped by SIGTERM, cleanly
        assert launcher.failed() == [("agent-1", 2)]
    merged = out.read_text()
    assert f"[router] router listening on {endpoint}" in merged
    assert "[agent-1] shapeform: error:" in merged
    assert "router listening on" in (tmp_path / "logs" / "router.log").read_text()


def test_launcher_reports_a_child_that_dies_before_ready(tmp_path: Path) -> None:
    with (
        Launcher(tmp_path, out=(tmp_path / "o.txt").open("w")) as launcher,
        pytest.raises(LaunchError, match=r"router exited with code \d+ before it was ready"),
    ):
        launcher.start_all(
            [
                ChildSpec(
                    "router",
                    ("router", "--listen", "nonsense"),
                    phase=PHASE_ROUTER,
                    ready=r"^router listening on ",
                )
            ]
        )


def test_up_stops_every_child_by_pid_on_sigterm(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    up = spawn(
        shapeform_cmd(
            "up",
            str(E1),
            "--mode",
            "realtime",
            "--duration",
            "60",
            "--run-dir",
            str(tmp_path),
            "--grace",
            "5",
        ),
        timeout=90,
    )
    wait_until(
        lambda: any("agent-4: starting at tick" in line for line in up.stderr_lines),
        timeout=60,
        what="agent-4 to start",
    )
    pids = [
        int(m.group(1))
        for line in up.stderr_lines
        if (m := re.search(r"started \S+ \(pid (\d+)\)", line))
    ]
    assert len(pids) == 6  # router, coordinator, 4 agents
    up.proc.send_signal(sig.SIGTERM)
    assert up.proc.wait(timeout=30) == 128 + sig.SIGTERM
    for pid in pids:
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    merged = (tmp_path / "up.log").read_text()
    assert "agent-2: stopping at tick" in merged and "coordinator: stopping at tick" in merged


def test_every_process_dumps_its_stacks_on_sigusr1_and_goes_on(spawn: Callable[..., Child]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn(shapeform_cmd("router", "--listen", endpoint), timeout=60)
    router.wait_for_line(r"^router listening on ", timeout=30)
    router.proc.send_signal(sig.SIGUSR1)
    wait_until(
        lambda: any("most recent call first" in line for line in router.stderr_lines),
        timeout=10,
        what="the stack dump on stderr",
    )
    assert any('File "' in line and "router.py" in line for line in router.stderr_lines)
    assert router.proc.poll() is None  # a dump, not an exit
    router.proc.send_signal(sig.SIGTERM)
    assert router.proc.wait(timeout=30) == 0


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace_period(tmp_path: Path) -> None:
    """SIGSTOP keeps the router from handling SIGTERM: the launcher notes it, asks for the
    stacks (SIGUSR1, pending in a stopped process) and SIGKILLs it after ``grace_s``."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Launcher(tmp_path, out=(tmp_path / "o.txt").open("w"), grace_s=1.0) as launcher:
        launcher.start_all(
            [
                ChildSpec(
                    "router",
                    ("router", "--listen", endpoint),
                    phase=PHASE_ROUTER,
                    ready=r"^router listening on ",
                )
            ]
        )
        (router,) = launcher.children
        router.signal(sig.SIGSTOP)
        launcher.stop_all()
        assert router.poll() == -sig.SIGKILL
    log = (tmp_path / "up.log").read_text()
    assert (
        f"router (pid {router.pid}) ignored SIGTERM for 1 s; its threads' stacks follow in its "
        "log; killing it" in log
    )


def test_a_child_dead_but_not_yet_restarted_is_not_a_failure_under_restart(tmp_path: Path) -> None:
    """The race CI met: the localizer died while restart_failed was restarting agent-2, and
    the failed() right after ended the run. With a restart limit, failed() reports only
    children whose restarts are used up."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spec = ChildSpec(
        "router",
        ("router", "--listen", endpoint),
        phase=PHASE_ROUTER,
        ready=r"^router listening on ",
    )
    with Launcher(tmp_path, out=(tmp_path / "o.txt").open("w"), grace_s=2.0) as launcher:
        launcher.start_all([spec])
        first = launcher.children[0]
        first.signal(sig.SIGKILL)
        first.proc.wait(timeout=10)
        assert launcher.failed() == [("router", -sig.SIGKILL)]
        assert launcher.failed(restart_limit=1) == []  # restart_failed will start it again
        assert launcher.restart_failed(limit=1) == ["router"]
        second = launcher.children[-1]
        second.ready.wait(30)
        second.signal(sig.SIGKILL)
        second.proc.wait(timeout=10)
        assert launcher.restart_failed(limit=1) == []  # its one restart is used up
        assert launcher.failed(restart_limit=1) == [("router", -sig.SIGKILL)]
