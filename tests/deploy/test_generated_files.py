"""The checked-in deployment files are the generator's output; the generator scales to n."""

from __future__ import annotations

import json
import re
import stat
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest
import zenoh
from shapeform.app.compose import _scalar, write_secrets
from shapeform.runtime.config import BusConfig
from shapeform.runtime.security import read_credentials, read_password, usernames

from shapeform.cli import main as cli_main
from tests.deploy.compose_env import generated_json, generated_text
from tests.helpers import REPO

E1 = "scenarios/paper-e1.toml"
CHECKED_IN = [
    ("docker-compose.yml", ()),
    ("docker-compose.secure.yml", ("--secure",)),
    ("deploy/zenoh/router.json5", ("--router-config",)),
    ("deploy/zenoh/paper-e1.secure.json5", ("--router-config", "--secure")),
]


@pytest.mark.parametrize(("path", "flags"), CHECKED_IN, ids=[p for p, _ in CHECKED_IN])
def test_checked_in_file_equals_generated(path: str, flags: tuple[str, ...]) -> None:
    expected = generated_text(str(REPO / E1), *flags)
    actual = (REPO / path).read_text(encoding="utf-8")
    assert actual == expected, (
        f"{path} is not the generator's output (protocols' ACL or the generator changed): "
        f"regenerate with `shapeform compose {E1} {' '.join(flags)} > {path}`".replace("  ", " ")
    )


def test_zenoh_image_matches_python_pin() -> None:
    pins = dict(
        line.split("==")
        for line in (REPO / "constraints.txt").read_text().splitlines()
        if "==" in line
    )
    doc = generated_json(E1)
    assert doc["services"]["router"]["image"] == f"eclipse/zenoh:{pins['eclipse-zenoh']}"
    assert pins["eclipse-zenoh"] == version("eclipse-zenoh") == "1.10.2"


@pytest.mark.parametrize(
    ("scenario", "agents", "has_target"),
    [(E1, 4, False), ("scenarios/hexagon-6.toml", 6, False), ("scenarios/paper-e4.toml", 3, True)],
)
def test_services_scale_with_the_scenario(scenario: str, agents: int, has_target: bool) -> None:
    doc = generated_json(scenario)
    services = doc["services"]
    names = [f"agent-{i}" for i in range(1, agents + 1)]
    assert list(services) == [
        "router", "recorder", *names, "localizer", "bridge", "coordinator", "view"
    ]  # fmt: skip
    for i, name in enumerate(names, start=1):
        assert services[name]["command"][:4] == [
            "agent",
            f"/scenarios/{Path(scenario).name}",
            "--id",
            str(i),
        ]
    coordinator_deps = services["coordinator"]["depends_on"]
    assert {n for n, c in coordinator_deps.items() if c["condition"] == "service_started"} == set(
        names
    )
    assert ("profiles" in services["localizer"]) is (not has_target)
    # the live view (issue 18): only with --profile view, on the host's loopback, healthy
    # once it listens (a reader declares no liveliness token)
    view = services["view"]
    assert view["profiles"] == ["view"] and view["command"][:4] == [
        "view", f"/scenarios/{Path(scenario).name}", "--foxglove", "0.0.0.0:8765"
    ]  # fmt: skip
    assert view["ports"] == ["127.0.0.1:${SHAPEFORM_VIEW_PORT:-8765}:8765"]
    assert ":223D " in view["healthcheck"]["test"][-1]  # 8765 in /proc/net/tcp
    for name, svc in services.items():
        if name == "router":
            continue
        cmd = svc["command"]
        assert cmd[-2:] == ["--connect", "tcp/router:7447"], f"{name}: {cmd}"
        assert f"./{scenario}:/scenarios/{Path(scenario).name}:ro" in svc["volumes"]
        if name != "view":
            assert svc["healthcheck"]["test"][-2:] == ["--alive", name]
        assert svc["depends_on"]["router"] == {"condition": "service_healthy"}
        assert svc["restart"] == ("no" if name == "recorder" else "on-failure")
    secure = generated_json(scenario, "--secure")
    users = usernames(agents)
    assert set(secure["services"]) == {"router", *users, "view"}
    assert set(secure["secrets"]) == {"zenoh-users", *users, "view"}
    for user in [*users, "view"]:
        env = secure["services"][user]["environment"]
        assert env == {
            "SHAPEFORM_ZENOH_USER": user,
            "SHAPEFORM_ZENOH_PASSWORD_FILE": f"/run/secrets/{user}",
        }


def test_fleet_and_mavlink_options() -> None:
    doc = generated_json(E1, "--fleet", "blue", "--mavlink", "tcp:host.docker.internal:5760")
    services = doc["services"]
    assert services["agent-2"]["command"][-2:] == ["--fleet", "blue"]
    assert (
        "${SHAPEFORM_MAVLINK_URL:-tcp:host.docker.internal:5760}" in services["bridge"]["command"]
    )
    assert services["agent-2"]["healthcheck"]["test"][-4:] == [
        "--fleet",
        "blue",
        "--alive",
        "agent-2",
    ]
    text = generated_text(str(REPO / E1), "--fleet", "blue", "--router-config", "--secure")
    acl = json.loads(text.split("\n", 3)[3])["access_control"]
    assert all("shapeform/blue/" in k for rule in acl["rules"] for k in rule["key_exprs"])
    assert "${SHAPEFORM_ROUTER_CONFIG:-./deploy/zenoh/blue.secure.json5}" in json.dumps(
        generated_json(E1, "--fleet", "blue", "--secure")
    )


def test_router_connect_for_a_second_site() -> None:
    text = generated_text(
        str(REPO / E1), "--router-config", "--router-connect", "tcp/site-a.example.net:7447"
    )
    assert '"connect": {\n    "endpoints": [\n      "tcp/site-a.example.net:7447"' in text


@pytest.mark.parametrize(
    "path", ["deploy/zenoh/router.json5", "deploy/zenoh/paper-e1.secure.json5"]
)
def test_router_config_loads_in_python_zenoh(path: str) -> None:
    """zenoh-python parses with zenohd's config crate: unknown or mistyped keys are refused."""
    cfg = BusConfig(mode="router", config_file=str(REPO / path)).to_zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "router"
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    with pytest.raises(zenoh.ZError, match="unknown field"):
        zenoh.Config.from_json5('{ mode: "router", no_such_key: 1 }')


@pytest.mark.parametrize(
    ("value", "plain"),
    [
        ("agent", True),
        ("--id", True),
        ("-c", True),
        ("tcp/router:7447", True),
        ("on-failure", True),
        (".", True),
        ("5s", True),
        ("shapeform:0.1.0", True),
        ("1", False),
        ("7447:7447", False),
        ("1.10", False),
        ("yes", False),
        ("on", False),
        ("null", False),
        ("", False),
        ("-", False),
        ("a b", False),
        ("key:", False),
        ("${X:-y}", False),
        ("#x", False),
        ("@x", False),
        ("x#y", False),
        ("a,b", False),
    ],
)
def test_yaml_scalars_are_quoted_when_yaml_would_change_them(value: str, plain: bool) -> None:
    out = _scalar(value)
    assert (out == value) is plain
    if not plain:
        assert json.loads(out) == value


def test_write_secrets(tmp_path: Path) -> None:
    target = tmp_path / "secrets"
    written = write_secrets(target, 4)
    users = [*usernames(4), "view"]  # the live view's reader (issue 18)
    assert sorted(p.name for p in written) == sorted(["zenoh-users", *users])
    assert stat.S_IMODE(target.stat().st_mode) == 0o700
    assert stat.S_IMODE((target / "zenoh-users").stat().st_mode) == 0o600
    creds = read_credentials(target / "zenoh-users")
    assert set(creds) == set(users)
    for user in users:
        assert stat.S_IMODE((target / user).stat().st_mode) == 0o644
        assert read_password(target / user, user=user) == creds[user]
    with pytest.raises(FileExistsError, match="--force"):
        write_secrets(target, 4)
    write_secrets(target, 4, force=True)
    assert read_credentials(target / "zenoh-users") != creds


def test_secrets_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["compose", str(REPO / E1), "--secrets", str(tmp_path / "s")]) == 0
    assert "wrote 10 secret files" in capsys.readouterr().err
    assert cli_main(["compose", str(REPO / E1), "--secrets", str(tmp_path / "s")]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["/nonexistent.toml"], "no such scenario file"),
        (
            [E1, "--router-connect", "tcp/a:7447"],
            "--router-connect only applies to --router-config",
        ),
        ([E1, "--fleet", "a/b"], "fleet name 'a/b'"),
        ([E1, "--router-config", "--router-connect", "bogus"], "connect endpoint 'bogus'"),
    ],
)
def test_compose_bad_arguments(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(REPO / a) if a == E1 else a for a in argv]
    assert cli_main(["compose", *argv]) == 2
    assert match in capsys.readouterr().err


# --- Dockerfile ---------------------------------------------------------------------


def _dockerfile() -> str:
    return (REPO / "Dockerfile").read_text(encoding="utf-8")


def _instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, rest) in order, ``${ARG}`` replaced by the ARG's default."""
    joined = re.sub(r"\\\n", " ", _dockerfile())
    out: list[tuple[str, str]] = []
    defaults: dict[str, str] = {}
    for line in joined.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            if word.upper() == "ARG" and "=" in rest:
                name, _, value = rest.partition("=")
                defaults[name.strip()] = value.strip()
            rest = re.sub(r"\$\{(\w+)\}", lambda m: defaults.get(m.group(1), m.group(0)), rest)
            out.append((word.upper(), rest.strip()))
    return out


def _stages() -> list[list[tuple[str, str]]]:
    """The instructions of each build stage (from its FROM on)."""
    stages: list[list[tuple[str, str]]] = []
    for word, rest in _instructions():
        if word == "FROM":
            stages.append([])
        if stages:
            stages[-1].append((word, rest))
    return stages


def test_dockerfile_contract() -> None:
    ins = _instructions()
    assert ins[0] == ("ARG", "BASE_IMAGE=python:3.11-slim")  # the default base, replaceable
    build, image = _stages()
    assert build[0] == ("FROM", "python:3.11-slim AS build") and image[0] == (
        "FROM",
        "python:3.11-slim",
    )
    runs = " ".join(rest for word, rest in build if word == "RUN")
    assert "pip-pinned -c constraints.txt ." in runs  # the project, with the pins
    assert "--no-index --find-links /wheels" in runs  # offline when wheels are given
    assert ("COPY", "deploy/wheels/ /wheels/") in build
    assert ("COPY", "--from=build /opt/shapeform /opt/shapeform") in image  # no wheel layer
    users = [rest for word, rest in image if word == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    assert ("ENTRYPOINT", '["shapeform"]') in image
    # No VOLUME: it gave every container an anonymous /runs that `down -v` left (issue 19).
    assert [rest for word, rest in ins if word == "VOLUME"] == []
    assert "chown 10001:10001 /runs" in " ".join(rest for word, rest in image if word == "RUN")


def test_wheel_dir_is_empty_in_git_and_sent_in_the_context() -> None:
    """deploy/wheels/ exists in a fresh clone (COPY needs it), keeps no wheel in git, and
    is not excluded from the build context."""
    ignore = (REPO / "deploy" / "wheels" / ".gitignore").read_text(encoding="utf-8").splitlines()
    assert "*" in ignore and "!.gitignore" in ignore
    excluded = (REPO / ".dockerignore").read_text(encoding="utf-8").splitlines()
    assert not any(line.strip().rstrip("/") in ("deploy", "deploy/wheels") for line in excluded)


def _setuptools() -> dict[str, object]:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folders() -> set[str]:
    """The repository folders a non-editable ``pip install .`` maps into ``shapeform``
    (pyproject ``[tool.setuptools.package-dir]``)."""
    return set(_setuptools()["package-dir"].values())  # type: ignore[union-attr]


def test_dockerfile_copies_every_package_and_nothing_ignored() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    packages = _folders()
    assert {
        "formation",
        "protocols",
        "shapeform",
        "agent",
        "bridge",
        "recorder",
        "scenarios",
    } <= packages
    copied: set[str] = set()
    for word, rest in _instructions():
        if word == "COPY" and not rest.startswith("--from="):  # from the build context
            copied.update(rest.split()[:-1])
    assert packages <= copied, f"not copied: {packages - copied}"
    assert {"pyproject.toml", "constraints.txt", pyproject["project"]["readme"]} <= copied
    ignored = [
        ln.strip()
        for ln in (REPO / ".dockerignore").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    assert {".git", ".venv", "deploy/secrets", "runs"} <= set(ignored)
    for source in copied:
        assert source not in ignored and (REPO / source).exists(), source


def test_dockerfile_requirements_step_runs(tmp_path: Path) -> None:
    """The RUN that lists the dependencies, run here on a copy of pyproject.toml."""
    import subprocess

    from tests.helpers import PYTHON

    run = next(rest for word, rest in _instructions() if word == "RUN" and "tomllib" in rest)
    script = re.search(r'python -c "(.*?)" > /tmp/requirements.txt', run)
    assert script is not None, run
    (tmp_path / "pyproject.toml").write_bytes((REPO / "pyproject.toml").read_bytes())
    out = subprocess.run(
        [PYTHON, "-c", script.group(1)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]


def test_pip_install_dot_gets_every_subpackage() -> None:
    """The image runs a non-editable ``pip install .``: a package missing from pyproject's
    ``packages`` is absent there (the venv's editable install hides it) and the CLI cannot
    start. (tests/packaging/test_wheel.py builds the wheel itself.)"""
    setup = _setuptools()
    listed = set(setup["packages"])  # type: ignore[arg-type]
    name_of = {folder: name for name, folder in setup["package-dir"].items()}  # type: ignore[union-attr]
    found = set()
    for folder in _folders():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder).parts
            found.add(".".join((name_of[folder], *rel)))
    assert {"shapeform.app.analysis", "shapeform.testing", "shapeform.agent"} <= found
    assert found <= listed, (
        f"not in pyproject's packages, so not installed: {sorted(found - listed)}"
    )
    assert all(p == "shapeform" or p.startswith("shapeform.") for p in listed)
