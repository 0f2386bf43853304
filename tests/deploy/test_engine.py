"""docker-compose in a REAL Docker engine, with STAND-INS for what no registry gives here.

The engine is Debian's dockerd (docker.io 20.10) in private network, mount and PID
namespaces (``tests/deploy/engine.py``), driven by docker-compose 1.29 through its socket.
STAND-INS, because no container registry is reachable (``tests/deploy/standins.py``):
the base image (Debian bookworm minbase + python3, imported, instead of python:3.11-slim)
and the router image (the shapeform image running ``shapeform router --config FILE`` for
zenohd's ``-c FILE``, tagged eclipse/zenoh:<pin> in the private engine only). A FAKE
autopilot (``shapeform.testing.fake_autopilot``, added by an override) answers the bridge's
MAVLink, so that the recording holds vehicles that flew. Everything else is as a user runs
it: the real Dockerfile built offline from a wheel directory, the checked-in compose files
(or the generator's, for the kill cases), ``docker-compose up -d`` / ``stop`` / ``down -v``.

The images are built once per module. Where the engine cannot run at all (no root, no
docker.io, dockerd refusing to start) every test here is skipped with the reason in capitals.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from shapeform.app.compose import write_secrets

from tests.deploy import engine_compose as ec
from tests.deploy.compose_env import generated_text
from tests.deploy.engine import Compose, Engine, EngineError, EventStream, engine_unavailable
from tests.deploy.standins import (
    BASE_IMAGE,
    IMAGE,
    Built,
    build_images,
    cache_dir,
    offline_line,
)
from tests.helpers import REPO, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

E1 = REPO / "scenarios" / "paper-e1.toml"
BASE = REPO / "docker-compose.yml"
SECURE = REPO / "docker-compose.secure.yml"
AGENTS = [f"agent-{i}" for i in range(1, 5)]
FINISHERS = [*AGENTS, "coordinator"]  # end by themselves after the last tick
FIGURES: dict[str, Any] = {}
_KILL_AGENT = """
import os, signal
for pid in filter(str.isdigit, os.listdir('/proc')):
    argv = open(f'/proc/{pid}/cmdline', 'rb').read().split(b'\\0')
    if int(pid) > 1 and len(argv) > 2 and argv[1].endswith(b'/shapeform') and argv[2] == b'agent':
        print(pid, flush=True)
        os.kill(int(pid), signal.SIGKILL)
"""


def _skip_loudly(reason: str) -> None:
    message = f"ENGINE TEST NOT RUN (docker-compose untested in a real engine): {reason}"
    warnings.warn(message, stacklevel=2)
    print(message, file=sys.stderr, flush=True)
    pytest.skip(message)


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    reason = engine_unavailable()
    if reason is not None:
        _skip_loudly(reason)
    try:
        eng = Engine()
    except EngineError as exc:
        _skip_loudly(f"dockerd cannot run here: {exc}")
    try:
        yield eng
    finally:
        closing = time.monotonic()
        eng.close()
        FIGURES["engine_close_s"] = round(time.monotonic() - closing, 1)
        FIGURES["engine_close"] = {k: round(v, 1) for k, v in eng.closed.items()}
        FIGURES["total_module_s"] = round(time.monotonic() - _STARTED, 1)
        out = cache_dir() / "last-engine-run.json"
        out.write_text(json.dumps(FIGURES, indent=2), encoding="utf-8")
        print(f"engine figures ({out}): {json.dumps(FIGURES)}", file=sys.stderr)


_STARTED = time.monotonic()


@pytest.fixture(scope="module")
def built(engine: Engine, tmp_path_factory: pytest.TempPathFactory) -> Built:
    result = build_images(engine, tmp_path_factory.mktemp("images"))
    FIGURES["images"] = {
        "rootfs_s": result.rootfs_s,
        "wheels_s": result.wheels_s,
        "import_s": round(result.import_s, 1),
        "build_s": round(result.build_s, 1),
        "router_s": round(result.router_s, 1),
        "image_mb": round(result.image_bytes / 1e6),
        "wheels": result.wheel_count,
        "dockerd": engine.server_version,
    }
    return result


# --- helpers ---------------------------------------------------------------------------


def _compose(engine: Engine, project: str, files: list[Path], **env: str) -> Compose:
    base_env = {"SHAPEFORM_MAVLINK_URL": f"udpout:{ec.FAKE}:14550", **env}
    return Compose(engine, project=project, files=files, env=base_env)


def _check_start_order(line: dict[str, dict[str, list[Any]]]) -> dict[str, float]:
    """depends_on held: router healthy -> recorder -> agents, bridge -> coordinator."""
    t0 = line["router"]["start"][0]
    router_ok, recorder_ok = line["router"]["healthy"][0], line["recorder"]["healthy"][0]
    assert line["recorder"]["start"][0] >= router_ok, line
    for name in [*AGENTS, "bridge"]:
        assert line[name]["start"][0] >= recorder_ok, (name, line)
    assert line["coordinator"]["start"][0] >= max(line[a]["start"][0] for a in AGENTS), line
    figures = {"router_healthy": router_ok - t0, "recorder_healthy": recorder_ok - t0}
    for name in [*AGENTS, "bridge", "coordinator"]:
        figures[f"{name}_started"] = line[name]["start"][0] - t0
        if line[name].get("healthy"):
            figures[f"{name}_healthy"] = line[name]["healthy"][0] - t0
    return {k: round(v, 2) for k, v in figures.items()}


def _parse_json(what: str, result: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    try:
        out: dict[str, Any] = json.loads(result.stdout)
    except ValueError as exc:
        raise AssertionError(f"{what} -> {result.returncode}: {result.stderr}") from exc
    return out


def _in_image(engine: Engine, data: Path, *argv: str) -> dict[str, Any]:
    """``shapeform ARGV --json`` in a one-off container of the fleet's image, ``data``
    mounted read-only at /data: the reference is computed in the containers' numeric
    environment. Host and image may pick different OpenBLAS kernels (a host that sets
    ``OPENBLAS_CORETYPE`` differed from the containers in the 17th digit), so "every digit"
    holds within one environment, not across them."""
    data.chmod(0o755)  # the image runs as uid 10001
    for path in data.iterdir():
        path.chmod(0o644)
    args = ["run", "--rm", "--network", "none", "-v", f"{data}:/data:ro", IMAGE, *argv, "--json"]
    return _parse_json(f"shapeform {argv} in the image", engine.docker(*args, check=False))


def _mcap_equals_euler(
    engine: Engine, compose: Compose, scenario: Path, dest: Path
) -> dict[str, Any]:
    """Copy the MCAP out, ``analyze`` it and ``simulate --integrator euler`` the scenario, both
    in the image, and compare them to every digit."""
    data = dest / "reference"
    data.mkdir(parents=True)
    recorder = compose.container("recorder")
    engine.docker("cp", f"{recorder}:/runs/run.mcap", str(data / "run.mcap"))
    shutil.copyfile(scenario, data / scenario.name)
    analyzed = _in_image(engine, data, "analyze", "/data/run.mcap")
    euler = _in_image(engine, data, "simulate", f"/data/{scenario.name}", "--integrator", "euler")
    assert analyzed["converged"] and euler["converged"], (analyzed, euler)
    assert analyzed["missing_states"] == 0 and not analyzed["truncated"], analyzed
    assert analyzed["gaps"]["missing"] == 0, analyzed["gaps"]  # no seq skipped on any key
    assert analyzed["vehicles_lost"] == [] and analyzed["vehicle_problems"] == [], analyzed
    for key in ("final_positions", "final_scale", "shape_error", "cost_J", "ticks"):
        assert analyzed[key] == euler[key], (key, analyzed[key], euler[key])  # every digit
    return analyzed


# --- the tests -------------------------------------------------------------------------


def test_image_builds_offline_from_the_standin_base(engine: Engine, built: Built) -> None:
    """The real Dockerfile, BASE_IMAGE = the stand-in, the wheels only (the engine has no
    route out): no wheel, build stage or anonymous volume in the image; runs as uid 10001."""
    line = offline_line(built.build_log)
    assert line == f"offline: installing from the {built.wheel_count} wheels in deploy/wheels only"
    FIGURES["images"]["build_line"] = line
    (info,) = engine.inspect(IMAGE)
    config = info["Config"]
    assert config["Entrypoint"] == ["shapeform"] and config["User"] == "10001:10001"
    assert not config.get("Volumes"), f"the image declares volumes: {config['Volumes']}"
    (base,) = engine.inspect(BASE_IMAGE)
    assert base["RootFS"]["Layers"][0] == info["RootFS"]["Layers"][0], "not FROM the stand-in"
    check = "import os, shapeform; print(shapeform.__version__, os.path.exists('/wheels'))"
    out = engine.docker("run", "--rm", "--entrypoint", "python", IMAGE, "-c", check).stdout
    assert out.split() == [IMAGE.split(":")[1], "False"], out
    help_text = engine.docker("run", "--rm", IMAGE, "simulate", "--help").stdout
    assert "simulate" in help_text


def test_compose_up_converges_equals_euler_and_stops(
    engine: Engine, built: Built, tmp_path: Path
) -> None:
    """docker-compose.yml as checked in: start order, E1 == Euler, SIGTERM stop, down -v."""
    project = "sfbase"
    compose = _compose(engine, project, [BASE, ec.fake_autopilot(tmp_path / "fake.json", 4)])
    events = engine.events()
    try:
        started = time.monotonic()
        compose("up", "-d", "--no-build", timeout=180)
        FIGURES.setdefault("base", {})["up_s"] = round(time.monotonic() - started, 1)
        ec.wait_finished(compose, FINISHERS)
        FIGURES["base"]["run_s"] = round(time.monotonic() - started, 1)
        done = _done_line(compose.logs("coordinator"))
        FIGURES["base"]["coordinator_done"] = done
        FIGURES["base"]["bridge_ready"] = _bridge_ready(compose.logs("bridge"))
        FIGURES["bridge_one_off"] = _one_off_bridge(engine, compose.network)
        FIGURES["base"]["stop_s"] = round(ec.stop(compose), 2)
        order = _check_start_order(ec.timeline(events, project))
        FIGURES["base"]["order_s"] = order
        analyzed = _mcap_equals_euler(engine, compose, E1, tmp_path)
        FIGURES["base"]["analyze"] = _summary(analyzed)
    finally:
        events.child.close()
        FIGURES.setdefault("down_s", {})["base"] = round(compose.down(), 1)
    left = engine.docker("volume", "ls", "-q").stdout.split()
    assert left == [], f"volumes left after down -v: {left}"


def _done_line(logs: str) -> str:
    """`docker-compose logs coordinator` answers "did it work": its final metrics."""
    lines = [line.split("|", 1)[-1].strip() for line in logs.splitlines() if "done at tick" in line]
    assert len(lines) == 1 and re.search(
        r"final scale [0-9.e+-]+, shape error [0-9.e+-]+, converged true", lines[0]
    ), logs[-2000:]
    return lines[0]


def _summary(analyzed: dict[str, Any]) -> dict[str, Any]:
    keys = ("final_scale", "shape_error", "cost_J", "converged", "ticks", "gaps", "messages")
    return {k: analyzed.get(k) for k in keys}


def _bridge_ready(logs: str) -> str:
    lines = [line for line in logs.splitlines() if "bridge ready" in line]
    assert len(lines) == 1, logs[-3000:]
    return lines[0].split("|", 1)[-1].strip()


def _one_off_bridge(engine: Engine, network: str) -> dict[str, str]:
    """``docker run`` of the bridge without extra_hosts: host.docker.internal does not
    resolve; the ready line says the link is not open, and a link-down event says why."""
    scen = f"{E1}:/scenarios/paper-e1.toml:ro"
    args = ["run", "-d", "--network", network, "-v", scen, IMAGE, "bridge"]
    args += ["/scenarios/paper-e1.toml", "--mavlink", "udpout:host.docker.internal:14550"]
    args += ["--connect", "tcp/router:7447", "--fleet", "one-off"]  # off the recorded fleet
    cid = engine.docker(*args).stdout.strip()
    try:

        def line(marker: str) -> str | None:
            logs = engine.docker("logs", cid)
            found = [x for x in (logs.stdout + logs.stderr).splitlines() if marker in x]
            return found[0] if found else None

        ready = str(wait_until(lambda: line("bridge ready"), timeout=60, interval=0.3))
        assert "udpout:host.docker.internal:14550 connecting (" in ready, ready
        assert " open" not in ready.split("links:")[1], ready
        down = str(wait_until(lambda: line("link-down"), timeout=60, interval=0.3))
        assert "host.docker.internal" in down, down
        return {"ready": ready, "link_down": down}
    finally:
        engine.docker("rm", "-f", cid, check=False)


def _ping(engine: Engine, network: str, *, user: str | None, password: Path | None) -> Any:
    """``shapeform ping`` in a one-off container, logged in as ``user`` (or anonymous)."""
    args = ["run", "--rm", "--network", network]
    if user is not None and password is not None:
        args += ["-e", f"SHAPEFORM_ZENOH_USER={user}", "-v", f"{password}:/run/secrets/pw:ro"]
        args += ["-e", "SHAPEFORM_ZENOH_PASSWORD_FILE=/run/secrets/pw"]
    args += [IMAGE, "ping", "--connect", "tcp/router:7447", "--fleet", "paper-e1"]
    return engine.docker(*args, "--alive", "recorder", check=False, timeout=60)


def test_secured_variant_converges_refuses_a_wrong_password_and_leaks_none(
    engine: Engine, built: Built, tmp_path: Path
) -> None:
    secrets = tmp_path / "secrets"
    write_secrets(secrets, 4)
    passwords = {
        p.name: p.read_text().strip() for p in secrets.iterdir() if p.name != "zenoh-users"
    }
    wrong = tmp_path / "wrong"
    wrong.write_text("not-the-password\n")
    files = [BASE, SECURE, ec.fake_autopilot(tmp_path / "fake.json", 4)]
    compose = _compose(engine, "sfsecure", files, SHAPEFORM_SECRETS=str(secrets))
    try:
        started = time.monotonic()
        compose("up", "-d", "--no-build", timeout=180)
        ec.wait_finished(compose, FINISHERS)
        run_s = round(time.monotonic() - started, 1)
        right = _ping(engine, compose.network, user="agent-1", password=secrets / "agent-1")
        assert right.returncode == 0, right.stderr  # the positive control
        refused = _ping(engine, compose.network, user="agent-1", password=wrong)
        anonymous = _ping(engine, compose.network, user=None, password=None)
        assert refused.returncode == 1 and anonymous.returncode == 1, (refused, anonymous)
        ec.stop(compose)
        seen = compose.logs() + json.dumps(list(compose.containers().values()))
        leaked = [user for user, pw in passwords.items() if pw in seen]
        assert leaked == [], f"passwords of {leaked} appear in the logs or docker inspect"
        analyzed = _mcap_equals_euler(engine, compose, E1, tmp_path)
        FIGURES["secure"] = {
            "run_s": run_s,
            "wrong_password": refused.stderr.strip().splitlines()[-1:],
            "anonymous": anonymous.stderr.strip().splitlines()[-1:],
            "analyze": _summary(analyzed),
        }
    finally:
        FIGURES.setdefault("down_s", {})["secure"] = round(compose.down(), 1)


def _restart_scenario(tmp_path: Path) -> Path:
    """E1 for 80 s (4000 lockstep ticks): time to kill an agent mid-run, twice."""
    text = E1.read_text(encoding="utf-8")
    changed = text.replace('name = "paper-e1"', 'name = "e1-restarts"').replace(
        "duration = 20", "duration = 80"
    )
    assert changed.count("e1-restarts") == 1 and "duration = 80" in changed
    path = tmp_path / "e1-restarts.toml"
    path.write_text(changed, encoding="utf-8")
    return path


def _kill_agent_process(engine: Engine, container: str) -> None:
    """SIGKILL the shapeform process inside the container (PID 1 is docker-init). The
    container stops with it, so the exec itself may end with 137 before it returns."""
    killed = engine.docker("exec", container, "python", "-c", _KILL_AGENT, check=False)
    assert killed.returncode in (0, 137) and len(killed.stdout.split()) == 1, killed


def test_agent_killed_restarts_container_killed_holds_until_started(
    engine: Engine, built: Built, tmp_path: Path
) -> None:
    """SIGKILL of agent-2's process: on-failure restarts it and the run goes on. ``docker
    kill`` of agent-3's container: no restart, the fleet HOLDs, the operator's ``start``
    resumes it. The run still converges and equals the Euler run to every digit."""
    scenario = _restart_scenario(tmp_path)
    generated = tmp_path / "compose.yml"
    generated.write_text(generated_text(str(scenario)), encoding="utf-8")
    compose = _compose(engine, "sfkill", [generated, ec.fake_autopilot(tmp_path / "fake.json", 4)])
    figures: dict[str, Any] = {}
    events = engine.events()
    try:
        compose("up", "-d", "--no-build", timeout=180)
        ids = {name: info["Id"] for name, info in compose.containers().items()}
        watch = ec.watch(engine, compose.network, "e1-restarts")
        figures["process_kill_after"] = ec.seen(watch, "tick 300")
        _kill_agent_process(engine, ids["agent-2"])
        ec.wait_state(
            compose, "agent-2", "restarted", lambda s: s["RestartCount"] == 1 and s["Running"]
        )
        mark = len(watch.stdout_lines)
        figures["resumed_to"] = ec.seen(watch, "tick 0", after=mark)  # ticks go on
        mark = len(watch.stdout_lines)
        kill_at = time.monotonic()
        engine.docker("kill", ids["agent-3"])
        figures["container_killed_after"] = watch.stdout_lines[mark - 1]
        try:
            figures["hold"] = ec.seen(watch, "hold ", after=mark)
        except AssertionError as exc:
            line = ec.timeline(events, "sfkill")
            raise AssertionError(f"{exc}; agent-3 {ec.state(compose, 'agent-3')}; {line}") from None
        figures["hold_after_s"] = round(time.monotonic() - kill_at, 2)
        state = ec.state(compose, "agent-3")
        assert state["Status"] == "exited" and state["RestartCount"] == 0, state
        start_at = time.monotonic()
        compose("start", "agent-3")
        mark = len(watch.stdout_lines)
        figures["after_start"] = ec.seen(watch, "tick 0", after=mark)
        figures["start_to_tick_s"] = round(time.monotonic() - start_at, 2)
        ec.wait_finished(compose, FINISHERS, progress=lambda: len(watch.stdout_lines))
        ec.seen(watch, "done")
        ec.stop(compose)
        figures.update(_kill_figures(events))
        analyzed = _mcap_equals_euler(engine, compose, scenario, tmp_path)
        figures["analyze"] = _summary(analyzed)
        figures["coordinator_log"] = compose.logs("coordinator").strip().splitlines()[-12:]
    finally:
        FIGURES["kills"] = figures
        events.child.close()
        FIGURES.setdefault("down_s", {})["kills"] = round(compose.down(), 1)
    assert figures["die"]["agent-2"][0] == 137 and figures["die"]["agent-3"][0] == 137


def _kill_figures(events: EventStream) -> dict[str, Any]:
    line = ec.timeline(events, "sfkill")
    dies = {name: line[name].get("die", []) for name in ("agent-2", "agent-3")}
    return {
        "die": {k: [code for _, code in v] for k, v in dies.items()},
        "restart_delay_s": round(line["agent-2"]["start"][1] - dies["agent-2"][0][0], 2),
        "starts": {k: len(line[k]["start"]) for k in ("agent-2", "agent-3")},
    }
