"""Faults of the service processes (issue "Fault injection", lower rows): the localizer
SIGKILLed and restarted, the recorder SIGKILLed (what the file still holds), and SIGTERM
to ``shapeform up`` (every child exits, the MCAP is complete). Used by
``benchmarks/reliability.py``; each function measures one trial.
"""

from __future__ import annotations

import random
import re
import signal
import time
from pathlib import Path
from typing import Any

import psutil
from shapeform.recording import read_run

from tests.helpers import shapeform_cmd, spawn, wait_until
from tests.reliability.campaign import CHILD_TIMEOUT, Run

__all__ = ["localizer_trial", "recorder_trial", "up_sigterm_trial"]


def _bus(run: Run) -> tuple[str, ...]:
    return ("--connect", run.endpoint, "--fleet", run.fleet)


def start_localizer(run: Run, env: dict[str, str] | None = None) -> None:
    child = spawn(
        shapeform_cmd("localizer", str(run.path), *run.args, *_bus(run)),
        timeout=CHILD_TIMEOUT,
        env=env,
    )
    old = run.children.get("localizer")
    if old is not None:
        run.retired.append(old)
    run.children["localizer"] = child
    child.wait_for_line(r"^localizer ready", timeout=30)


def localizer_trial(
    run: Run,
    rng: random.Random,
    *,
    outage_s: tuple[float, float] = (0.5, 1.5),
    env: dict[str, str] | None = None,
) -> dict[str, Any]:
    """SIGKILL the localizer; count agents' HOLD Commands meanwhile (expected 0); restart it
    (with ``env``, e.g. ``SHAPEFORM_SERVICE_NICE``); time until its next Estimate."""
    t_kill = time.monotonic()
    run.signal("localizer", signal.SIGKILL)
    run.children["localizer"].proc.wait(timeout=10)
    time.sleep(rng.uniform(*outage_s))  # the outage itself
    t_back = time.monotonic()
    before = run.obs.estimate_tick() or -1
    start_localizer(run, env)
    nice = psutil.Process(run.children["localizer"].pid).nice()
    wait_until(
        lambda: (run.obs.estimate_tick() or -1) > before,
        timeout=30,
        interval=0.005,
        what="an Estimate from the restarted localizer",
    )
    resume = time.monotonic() - t_back
    holds = [
        (c.agent, c.tick, c.reason)
        for a in range(1, run.sc.n + 1)
        for _, c in run.tap.after(t_kill, a)
        if c.hold
    ]
    return {
        "resume_s": resume,
        "agent_holds": len(holds),
        "hold_reasons": sorted({r or "" for _, _, r in holds}),
        "nice": nice,
    }


def recorder_trial(
    run: Run, out: Path, rng: random.Random, *, record_s: tuple[float, float] = (1.0, 4.0)
) -> dict[str, Any]:
    """Record for a random time, SIGKILL the recorder, read the file back (salvage)."""
    child = spawn(
        shapeform_cmd("record", str(run.path), *run.args, "--out", str(out), *_bus(run)),
        timeout=CHILD_TIMEOUT,
    )
    try:
        child.wait_for_line(r"^recording ", timeout=30)
        time.sleep(rng.uniform(*record_s))  # random timing of the kill
        kill_ns = time.time_ns()
        child.proc.send_signal(signal.SIGKILL)
        child.proc.wait(timeout=10)
    finally:
        child.close()
    try:
        rf = read_run(out)
        msgs = list(rf.iter_messages(topics=[c.topic for c in rf.channels if not c.derived]))
    except Exception as exc:  # counted as unreadable in the table
        return {"readable": False, "error": repr(exc)}
    last = max((m.log_time_ns for m in msgs), default=None)
    return {
        "readable": True,
        "messages": len(msgs),
        "truncated": rf.truncated,
        "lost_s": None if last is None else (kill_ns - last) / 1e9,
        "unreadable_bytes": rf.unreadable_bytes,
    }


def up_sigterm_trial(
    scenario: Path, run_dir: Path, rng: random.Random, *, after_s: tuple[float, float] = (2.0, 6.0)
) -> dict[str, Any]:
    """``up --record`` (realtime E1), SIGTERM to up at a random time; every child gone, MCAP
    complete."""
    mcap = run_dir / "run.mcap"
    child = spawn(
        shapeform_cmd(
            "up",
            str(scenario),
            "--mode",
            "realtime",
            "--duration",
            "30",
            "--record",
            str(mcap),
            "--run-dir",
            str(run_dir),
        ),
        timeout=CHILD_TIMEOUT,
    )
    try:
        wait_until(
            lambda: (
                (run_dir / "up.log").exists()
                and (run_dir / "up.log").read_text().count("starting at tick") >= 4
            ),
            timeout=60,
            interval=0.05,
            what="up's agents to start ticking",
        )
        time.sleep(rng.uniform(*after_s))  # random timing of the SIGTERM
        t_sig = time.monotonic()
        child.proc.send_signal(signal.SIGTERM)
        code = child.proc.wait(timeout=60)
        exit_s = time.monotonic() - t_sig
    finally:
        child.close()
    log = (run_dir / "up.log").read_text(encoding="utf-8")
    pids = [int(p) for p in re.findall(r"started \S+ \(pid (\d+)\)", log)]
    alive = [
        p
        for p in pids
        if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
    ]
    hung = re.findall(r"\] (\S+) \(pid \d+\) ignored SIGTERM", log)
    rf = read_run(mcap)
    return {
        "code": code,
        "exit_s": exit_s,
        "children": len(pids),
        "alive_after": len(alive),
        "killed_after_grace": len(hung),
        "mcap_complete": not rf.truncated,
        "messages": rf.message_count,
        # the stacks a hung child dumped before its SIGKILL (runtime.lifecycle.DUMP_SIGNAL)
        "hung": {name: _tail(run_dir / "logs" / f"{name}.log", 60) for name in hung},
    }


def _tail(path: Path, lines: int) -> list[str]:
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:]
    except OSError as exc:
        return [f"({exc})"]


def bridge_trials(
    scenario: Path, run_dir: Path, rng: random.Random, *, trials: int
) -> list[dict[str, Any]]:
    """``trials`` bridge kills over as many ``up`` runs as the launcher's restart limit (5 per
    child) needs; see :func:`bridge_run`."""
    out: list[dict[str, Any]] = []
    k = 0
    while len(out) < trials:
        out += bridge_run(
            scenario, run_dir / f"up-{k}", rng, trials=min(RESTART_LIMIT, trials - len(out))
        )
        k += 1
    return out


RESTART_LIMIT = 5  # shapeform.app.launcher.Launcher.restart_failed's default


def bridge_run(
    scenario: Path, run_dir: Path, rng: random.Random, *, trials: int
) -> list[dict[str, Any]]:
    """``up --mavlink URL --restart on-failure`` (realtime, kinematic agents) streaming to a
    pymavlink endpoint; the bridge is SIGKILLed ``trials`` times at random moments. Per trial:
    the gap in SET_POSITION_TARGET_LOCAL_NED at the endpoint (kill to the restarted bridge's
    first setpoint) and the agents' HOLD Commands meanwhile (expected 0)."""
    from shapeform.runtime.bus import open_session
    from shapeform.runtime.config import BusConfig
    from shapeform.scenario import load_scenario

    from tests.bridge.mavlink_sink import MavlinkSink
    from tests.helpers import free_port
    from tests.reliability.campaign import CommandTap

    duration = 6 * trials + 10
    sc = load_scenario(scenario, overrides={"mode": "realtime", "duration": float(duration)})
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out: list[dict[str, Any]] = []
    with MavlinkSink(lifetime=duration + 120, vehicles=tuple(range(1, sc.n + 1))) as sink:
        child = spawn(
            shapeform_cmd(
                "up",
                str(scenario),
                "--mode",
                "realtime",
                "--duration",
                str(duration),
                "--mavlink",
                sink.bridge_url,
                "--router",
                endpoint,
                "--restart",
                "on-failure",
                "--run-dir",
                str(run_dir),
            ),
            timeout=CHILD_TIMEOUT,
        )
        log = run_dir / "up.log"
        try:
            with open_session(
                BusConfig(mode="client", connect=(endpoint,)), retry_s=30.0
            ) as session:
                tap = CommandTap(session, sc, sc.name)
                wait_until(
                    lambda: log.exists() and log.read_text().count("starting at tick") >= sc.n,
                    timeout=60,
                    interval=0.05,
                    what="the agents to start ticking",
                )
                for _ in range(trials):
                    time.sleep(rng.uniform(1.0, 3.0))  # random timing of the kill
                    pid = int(re.findall(r"started bridge \(pid (\d+)\)", log.read_text())[-1])
                    t_kill = time.monotonic()
                    psutil.Process(pid).kill()
                    hit = wait_until(
                        lambda t=t_kill: sink.of("SET_POSITION_TARGET_LOCAL_NED", since=t + 0.05),
                        timeout=30,
                        interval=0.005,
                        what="setpoints from the restarted bridge",
                    )
                    gap = hit[0].t - t_kill  # type: ignore[index]
                    holds = sum(
                        1 for a in range(1, sc.n + 1) for _, c in tap.after(t_kill, a) if c.hold
                    )
                    out.append({"gap_s": gap, "agent_holds": holds})
                tap.sub.undeclare()
            code = child.proc.wait(timeout=duration + 60)
        finally:
            child.close()
    for t in out:
        t["up_code"] = code
    return out
