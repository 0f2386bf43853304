"""Running compose projects in the private engine: waits, stops, events, a bus watcher.

Helpers of ``test_engine.py`` (see there and ``engine.py``). The FAKE autopilot override
adds ``shapeform.testing.fake_autopilot`` (a test double, not SITL) as a service, so that
the bridge has vehicles that answer. ``watch`` runs ``bus_probe.py`` in a one-off container
on the compose network (the host cannot reach it) and collects its lines.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tests.deploy.engine import DOCKER, Compose, Engine, EventStream
from tests.deploy.standins import IMAGE
from tests.helpers import Child, spawn

__all__ = [
    "RUN_TIMEOUT_S",
    "STALL_S",
    "FAKE",
    "fake_autopilot",
    "wait_finished",
    "stop",
    "timeline",
    "watch",
    "seen",
    "state",
    "wait_state",
]

RUN_TIMEOUT_S = 150.0
#: With a progress count, a wait fails after this long without progress (not in all).
STALL_S = 90.0
#: The bus watcher's own lifetime: long enough for any wait bounded by progress.
WATCH_LIFETIME_S = 600.0
FAKE = "fake-autopilot"  # not a shapeform service: its exit code is not checked
PROBE = Path(__file__).parent / "bus_probe.py"


def fake_autopilot(path: Path, n: int) -> Path:
    """An override adding the FAKE autopilot the bridge talks to (udp 14550)."""
    service = {
        "image": IMAGE,
        "init": True,
        "entrypoint": ["python", "-m", "shapeform.testing.fake_autopilot"],
        "command": [
            "--listen",
            "udp:0.0.0.0:14550",
            "--sysids",
            ",".join(map(str, range(1, n + 1))),
        ]
        + ["--lifetime", "900"],
    }
    path.write_text(json.dumps({"version": "2.4", "services": {FAKE: service}}), encoding="utf-8")
    return path


def wait_finished(
    compose: Compose,
    finishers: Sequence[str],
    *,
    timeout: float = RUN_TIMEOUT_S,
    progress: Callable[[], int] | None = None,
) -> dict[str, Any]:
    """Wait until every one of ``finishers`` has exited with code 0 (the others run on).

    Bounded by ``timeout`` s in all, or, given ``progress`` (a count that grows while the
    fleet runs, such as the watcher's lines), by ``STALL_S`` s without growth: a loaded
    machine runs the fleet slower (a docker start took 12 s on one), not forever.
    """
    window = timeout if progress is None else STALL_S
    last = None if progress is None else progress()
    deadline = time.monotonic() + window
    while True:
        infos = compose.containers()
        states = {name: infos[name]["State"] for name in finishers if name in infos}
        if len(states) == len(finishers) and all(s["Status"] == "exited" for s in states.values()):
            codes = {name: s["ExitCode"] for name, s in states.items()}
            assert set(codes.values()) == {0}, f"{codes}\n{compose.logs()[-4000:]}"
            return infos
        if progress is not None and (now := progress()) != last:
            last, deadline = now, time.monotonic() + window
        if time.monotonic() > deadline:
            what = "in" if progress is None else "with no progress for"
            raise AssertionError(
                f"not finished {what} {window} s: { {n: s['Status'] for n, s in states.items()} }\n"
                f"{compose.logs()[-6000:]}"
            )
        time.sleep(0.5)


def stop(compose: Compose) -> float:
    """``docker-compose stop`` (SIGTERM); every shapeform container exited 0. Seconds taken."""
    started = time.monotonic()
    compose("stop", "-t", "20", timeout=120)
    took = time.monotonic() - started
    infos = compose.containers()
    codes = {name: info["State"]["ExitCode"] for name, info in infos.items() if name != FAKE}
    assert all(info["State"]["Status"] == "exited" for info in infos.values()), infos
    assert set(codes.values()) == {0}, f"exit codes after stop: {codes}\n{compose.logs()[-4000:]}"
    return took


def timeline(events: EventStream, project: str) -> dict[str, dict[str, list[Any]]]:
    """Per service: Unix times of start, healthy, and (time, exit code) of die."""
    out: dict[str, dict[str, list[Any]]] = {}
    for event in events.stop():
        attrs = event["Actor"]["Attributes"]
        if attrs.get("com.docker.compose.project") != project:
            continue
        entry = out.setdefault(attrs["com.docker.compose.service"], {})
        t = event["timeNano"] / 1e9
        action = event["Action"]
        if action == "start":
            entry.setdefault("start", []).append(t)
        elif action == "health_status: healthy":
            entry.setdefault("healthy", []).append(t)
        elif action == "die":
            entry.setdefault("die", []).append((t, int(attrs.get("exitCode", -1))))
    return out


def watch(engine: Engine, network: str, fleet: str) -> Child:
    """The bus watcher (bus_probe.py) in a one-off container on the compose network."""
    argv = [str(DOCKER), "run", "--rm", "--network", network, "-v", f"{PROBE}:/probe.py:ro"]
    argv += ["--entrypoint", "python", IMAGE, "/probe.py", fleet, "100", str(WATCH_LIFETIME_S)]
    child = spawn(argv, timeout=WATCH_LIFETIME_S + 30, env=engine.env)
    child.wait_for_line("^listening$", timeout=60)
    return child


def seen(child: Child, what: str, *, after: int = 0, timeout: float = 90) -> str:
    """The first watcher line (from line ``after`` on) starting with ``what`` (or a tick >=)."""

    def find() -> str | None:
        for line in child.stdout_lines[after:]:
            if what.startswith("tick ") and line.startswith("tick "):
                if int(line.split()[1]) >= int(what.split()[1]):
                    return line
            elif not what.startswith("tick ") and line.startswith(what):
                return line
        return None

    # bounded by progress, not wall time: a loaded machine runs the fleet slower, and the
    # watcher prints a line per 100 ticks; only ``timeout`` s without a new line fails
    count, deadline = -1, 0.0
    while (line := find()) is None:
        if len(child.stdout_lines) != count:
            count, deadline = len(child.stdout_lines), time.monotonic() + timeout
        elif time.monotonic() > deadline:
            raise AssertionError(f"watcher: no {what!r}: {child.stdout_lines[-20:]}")
        time.sleep(0.05)
    return line


def state(compose: Compose, service: str) -> dict[str, Any]:
    (info,) = compose.engine.inspect(compose.container(service))
    return {"RestartCount": info["RestartCount"], **info["State"]}


def wait_state(
    compose: Compose,
    service: str,
    what: str,
    ok: Callable[[dict[str, Any]], bool],
    timeout: float = 60,
) -> None:
    deadline = time.monotonic() + timeout
    while not ok(now := state(compose, service)):
        assert time.monotonic() < deadline, f"{service} never {what}: {now}"
        time.sleep(0.2)
