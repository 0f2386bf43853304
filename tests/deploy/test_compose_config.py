"""The real docker-compose (1.29, no engine needed) validates every variant, and reads the
checked-in YAML exactly as the generator's JSON (which the run tests execute)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shapeform.app.compose import to_yaml

from tests.deploy.compose_env import (
    compose_config,
    escape,
    generated_json,
    generated_text,
    interpolate,
    merge,
)
from tests.helpers import REPO

BASE = REPO / "docker-compose.yml"
SECURE = REPO / "docker-compose.secure.yml"
VARIANTS = {
    "base": ([BASE], ()),
    "secure": ([BASE, SECURE], ()),
    "base+localizer": ([BASE], ("localizer",)),
    "secure+localizer": ([BASE, SECURE], ("localizer",)),
}


def _ok(result: object) -> str:
    assert result.returncode == 0, f"docker-compose said: {result.stderr}"  # type: ignore[attr-defined]
    return result.stdout  # type: ignore[attr-defined]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_config_quiet_passes(variant: str) -> None:
    files, profiles = VARIANTS[variant]
    result = compose_config(files, profiles=profiles, quiet=True)
    _ok(result)
    assert result.stdout == ""


@pytest.mark.parametrize("scenario", ["scenarios/hexagon-6.toml", "scenarios/paper-e4.toml"])
def test_generated_files_for_other_scenarios_pass(scenario: str, tmp_path: Path) -> None:
    base, secure = tmp_path / "base.yml", tmp_path / "secure.yml"
    base.write_text(generated_text(str(REPO / scenario)))
    secure.write_text(generated_text(str(REPO / scenario), "--secure"))
    _ok(compose_config([base], quiet=True))
    _ok(compose_config([base, secure], profiles=("localizer",), quiet=True))
    services = compose_config([base, secure]).stdout
    assert "agent-6:" in services if "hexagon" in scenario else "agent-3:" in services


def test_yaml_reads_as_the_generated_json(tmp_path: Path) -> None:
    base_json, secure_json = tmp_path / "base.json", tmp_path / "secure.json"
    base_json.write_text(json.dumps(generated_json("scenarios/paper-e1.toml")))
    secure_json.write_text(json.dumps(generated_json("scenarios/paper-e1.toml", "--secure")))
    assert _ok(compose_config([BASE])) == _ok(compose_config([base_json]))
    assert _ok(compose_config([BASE, SECURE])) == _ok(compose_config([base_json, secure_json]))


def test_interpolate_and_merge_agree_with_compose(tmp_path: Path) -> None:
    """What the run tests execute (merged, interpolated JSON) is what compose would run."""
    env = {
        "SHAPEFORM_SECRETS": str(tmp_path / "secrets"),
        "SHAPEFORM_MAVLINK_URL": "udpout:127.0.0.1:14999",
        "SHAPEFORM_ROUTER_PORT": "17447",
        "SHAPEFORM_IMAGE": "",  # empty: ":-" falls back to the default
    }
    base = interpolate(generated_json("scenarios/paper-e1.toml"), env)
    doc = merge(base, interpolate(generated_json("scenarios/paper-e1.toml", "--secure"), env))
    resolved = tmp_path / "resolved.json"
    resolved.write_text(json.dumps(escape(doc)))
    expected = _ok(compose_config([BASE, SECURE], env=env))
    assert _ok(compose_config([resolved], env=env)) == expected
    assert "udpout:127.0.0.1:14999" in expected and "published: 17447" in expected


def test_yaml_scalars_keep_their_type_in_compose(tmp_path: Path) -> None:
    tricky = [
        "yes",
        "on",
        "off",
        "no",
        "null",
        "1",
        "1.10",
        "7447:7447",
        "0o17",
        "0x1F",
        "1e3",
        "--id",
        "-c",
        "a: b",
        "#x",
        "${A:-b}",
        "$$lit",
        "@x",
        "",
        "~",
        ".inf",
        "a,b",
        "[x]",
    ]
    env = {f"V{i}": v for i, v in enumerate(tricky)}
    doc = {"services": {"probe": {"image": "busybox", "environment": env, "command": tricky}}}
    as_yaml, as_json = tmp_path / "probe.yml", tmp_path / "probe.json"
    as_yaml.write_text(to_yaml(doc, header=["probe"]))
    as_json.write_text(json.dumps(doc))
    assert _ok(compose_config([as_yaml])) == _ok(compose_config([as_json]))


def test_consensus_has_no_coordinator(tmp_path: Path) -> None:
    """``compose ... --coordination consensus`` (issue 17): no coordinator service, in the
    base file and the secure override; every service loads the scenario with the flag (the
    same scenario hash); docker-compose accepts both."""
    flags = ("--coordination", "consensus")
    base, secure = tmp_path / "base.yml", tmp_path / "secure.yml"
    base.write_text(generated_text(str(REPO / "scenarios/hexagon-6.toml"), *flags))
    secure.write_text(generated_text(str(REPO / "scenarios/hexagon-6.toml"), *flags, "--secure"))
    _ok(compose_config([base], quiet=True))
    _ok(compose_config([base, secure], profiles=("localizer",), quiet=True))
    doc = generated_json("scenarios/hexagon-6.toml", *flags)
    assert "coordinator" not in doc["services"]
    assert (
        "coordinator"
        not in generated_json("scenarios/hexagon-6.toml", *flags, "--secure")["services"]
    )
    assert {f"agent-{i}" for i in range(1, 7)} <= set(doc["services"])
    for name, svc in doc["services"].items():
        if name != "router":
            cmd = svc["command"]
            assert cmd[cmd.index("--coordination") + 1] == "consensus", name
    plain = generated_json("scenarios/hexagon-6.toml")
    assert "coordinator" in plain["services"]
    assert all("--coordination" not in s["command"] for s in plain["services"].values())
    assert "--coordination consensus" in base.read_text().splitlines()[0]
