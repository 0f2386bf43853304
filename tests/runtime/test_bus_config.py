"""BusConfig, environment and flags, credentials files and the generated ACL (no network)."""

from __future__ import annotations

import argparse
import json
import os
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from shapeform.runtime.bus import watch_liveliness
from shapeform.runtime.config import DEFAULT_ENDPOINT, BusConfig
from shapeform.runtime.errors import BusConfigError, CredentialsError
from shapeform.runtime.security import (
    ACL_MESSAGES,
    RECEIVE_MESSAGES,
    acl_config,
    generate_credentials,
    read_credentials,
    read_password,
    usernames,
    write_credentials,
)

from shapeform.commands.common import add_bus_args, bus_config_from_args, fleet_from_args


def zget(cfg: zenoh.Config, key: str) -> object:
    return json.loads(cfg.get_json(key))


def test_client_defaults() -> None:
    cfg = BusConfig()
    assert cfg.mode == "client"
    assert cfg.effective_connect() == (DEFAULT_ENDPOINT,)
    z = cfg.to_zenoh_config()
    assert zget(z, "mode") == "client"
    assert zget(z, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert zget(z, "scouting/multicast/enabled") is False
    assert zget(z, "transport/shared_memory/enabled") is False  # issue 20: 20 MB per process


def test_shared_memory_is_off_unless_asked_for_or_a_config_file_says(tmp_path: Path) -> None:
    """Zenoh's shared memory is off by default (its pool added 20 MB to each agent's RSS
    once the Gains passed Zenoh's size threshold, for no CPU saved); ``shared_memory=True``
    turns it on; a config file's own setting stands unless the field is set."""
    assert zget(BusConfig(shared_memory=True).to_zenoh_config(), "transport/shared_memory/enabled")
    path = tmp_path / "zenoh.json5"
    path.write_text("{ transport: { shared_memory: { enabled: true } } }\n")
    assert zget(
        BusConfig(config_file=str(path)).to_zenoh_config(), "transport/shared_memory/enabled"
    )
    off = BusConfig(config_file=str(path), shared_memory=False).to_zenoh_config()
    assert zget(off, "transport/shared_memory/enabled") is False


def test_router_defaults_and_auth() -> None:
    acl = acl_config("f", 2)
    cfg = BusConfig(mode="router", listen=["tcp/127.0.0.1:7500"], credentials_file="/c", acl=acl)
    assert cfg.listen == ("tcp/127.0.0.1:7500",)
    z = cfg.to_zenoh_config()
    assert zget(z, "mode") == "router"
    assert zget(z, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    assert zget(z, "transport/auth/usrpwd/dictionary_file") == "/c"
    assert zget(z, "access_control/default_permission") == "deny"
    assert BusConfig(mode="router").effective_listen() == (DEFAULT_ENDPOINT,)


def test_password_never_in_repr() -> None:
    cfg = BusConfig(user="agent-1", password="s3cret")
    assert "s3cret" not in repr(cfg) and "s3cret" not in cfg.describe()
    z = cfg.to_zenoh_config()
    assert zget(z, "transport/auth/usrpwd/user") == "agent-1"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "server"}, "zenoh mode must be one of"),
        ({"connect": ["127.0.0.1:7447"]}, "connect endpoint '127.0.0.1:7447' must look like"),
        ({"listen": "carrier-pigeon/x"}, "listen endpoint"),
        ({"user": "agent-1"}, "user and password must be given together"),
        ({"mode": "router", "acl": {}}, "an ACL needs authentication"),
        ({"credentials_file": "/c"}, "router options"),
    ],
)
def test_bad_config(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(BusConfigError, match=match):
        BusConfig(**kwargs)  # type: ignore[arg-type]


def test_from_env_and_overrides(tmp_path: Path) -> None:
    pw = tmp_path / "pw"
    pw.write_text("from-file\n")
    env = {
        "SHAPEFORM_ZENOH_MODE": "peer",
        "SHAPEFORM_ZENOH_CONNECT": "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447",
        "SHAPEFORM_ZENOH_USER": "agent-2",
        "SHAPEFORM_ZENOH_PASSWORD": "from-env",
        "SHAPEFORM_ZENOH_MULTICAST": "true",
    }
    cfg = BusConfig.from_env(env)
    assert cfg.mode == "peer" and cfg.multicast is True
    assert cfg.connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    assert (cfg.user, cfg.password) == ("agent-2", "from-env")
    cfg = BusConfig.from_env(env, mode="client", connect="tcp/127.0.0.1:9", password_file=pw)
    assert cfg.mode == "client" and cfg.connect == ("tcp/127.0.0.1:9",)
    assert cfg.password == "from-file"
    assert BusConfig.from_env({}).mode == "client"
    assert BusConfig.from_env({}, default_mode="router").mode == "router"
    with pytest.raises(BusConfigError, match="SHAPEFORM_ZENOH_MULTICAST must be"):
        BusConfig.from_env({"SHAPEFORM_ZENOH_MULTICAST": "maybe"})
    with pytest.raises(BusConfigError, match="unknown bus option"):
        BusConfig.from_env({}, colour="red")
    with pytest.raises(BusConfigError, match="a password file needs a user"):
        BusConfig.from_env({"SHAPEFORM_ZENOH_PASSWORD_FILE": str(pw)})


def test_config_file_is_the_base(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:7600"] },\n'
        "  // comment\n  scouting: { multicast: { enabled: false } } }\n"
    )
    cfg = BusConfig(mode="router", config_file=str(path))
    assert cfg.effective_listen() == ()
    z = cfg.to_zenoh_config()
    assert zget(z, "listen/endpoints") == ["tcp/127.0.0.1:7600"]
    z = BusConfig(mode="router", config_file=str(path), listen=["tcp/127.0.0.1:7601"])
    assert zget(z.to_zenoh_config(), "listen/endpoints") == ["tcp/127.0.0.1:7601"]
    with pytest.raises(BusConfigError, match="invalid zenoh configuration"):
        BusConfig(config_file=str(tmp_path / "missing.json5")).to_zenoh_config()


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_args(parser)
    return parser.parse_args(argv)


def test_bus_args(tmp_path: Path) -> None:
    creds = tmp_path / "creds"
    write_credentials(creds, {"agent-3": "pw3", "bridge": "pwb"})
    env = {"SHAPEFORM_ZENOH_CONNECT": "tcp/10.0.0.9:7447"}
    args = parse(
        [
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--password-file",
            str(creds),
        ]
    )
    cfg = bus_config_from_args(args, default_user="agent-3", environ=env)
    assert cfg.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")
    assert (cfg.user, cfg.password) == ("agent-3", "pw3")
    cfg = bus_config_from_args(
        parse(["--user", "bridge", "--password-file", str(creds)]), environ=env
    )
    assert (cfg.user, cfg.password, cfg.connect) == ("bridge", "pwb", ("tcp/10.0.0.9:7447",))
    cfg = bus_config_from_args(parse(["--zenoh-mode", "peer"]), environ={})
    assert cfg.mode == "peer" and cfg.user is None
    assert fleet_from_args(parse([]), scenario_name="paper-e1") == "paper-e1"
    assert fleet_from_args(parse(["--fleet", "blue"]), scenario_name="paper-e1") == "blue"
    with pytest.raises(ValueError, match="fleet name"):
        fleet_from_args(parse(["--fleet", "a/b"]), scenario_name="x")


def test_password_flag_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(["--password", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "use --password-file" in err and "nope" not in err


def test_credentials_round_trip(tmp_path: Path) -> None:
    creds = generate_credentials(3)
    assert list(creds) == [
        "agent-1",
        "agent-2",
        "agent-3",
        "coordinator",
        "localizer",
        "bridge",
        "recorder",
    ]
    assert len(set(creds.values())) == len(creds)
    path = write_credentials(tmp_path / "usrpwd.txt", creds)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert read_credentials(path) == creds
    assert path.read_text().splitlines()[0] == f"agent-1:{creds['agent-1']}"
    assert read_password(path, user="bridge") == creds["bridge"]
    single = tmp_path / "one"
    single.write_text("just-the-password\n")
    assert read_password(single, user="agent-1") == "just-the-password"


@pytest.mark.parametrize(
    ("content", "call", "match"),
    [
        ("agent-1\n", "read_credentials", "expected 'user:password'"),
        ("a b:pw\n", "read_credentials", "user name 'a b'"),
        ("agent-1:\n", "read_credentials", "must be non-empty"),
        ("agent-1:x\nagent-1:y\n", "read_password", "lists user 'agent-1' twice"),
        ("bridge:x\n", "read_password", "neither one password line"),
    ],
)
def test_bad_credentials(tmp_path: Path, content: str, call: str, match: str) -> None:
    path = tmp_path / "f"
    path.write_text(content)
    with pytest.raises(CredentialsError, match=match):
        if call == "read_credentials":
            read_credentials(path)
        else:
            read_password(path, user="agent-1")


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(CredentialsError, match="cannot read credentials file"):
        read_credentials(tmp_path / "nope")
    with pytest.raises(CredentialsError, match="cannot read password file"):
        read_password(tmp_path / "nope", user="x")
    with pytest.raises(CredentialsError, match="n_agents must be an int >= 1"):
        usernames(0)


def test_acl_shape() -> None:
    acl = acl_config("paper-e1", 4)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    for rule in rules.values():
        assert set(rule["messages"]) <= set(ACL_MESSAGES)
        assert rule["permission"] == "allow"
    assert rules["publish-agent-3"]["key_exprs"] == [
        f"shapeform/paper-e1/agent/3/{t}"
        for t in ("state", "cmd", "bearing", "status", "consensus")
    ]
    assert rules["snapshot-serve-agent-3"]["key_exprs"] == ["shapeform/paper-e1/agent/3/snapshot"]
    assert rules["agent-snapshot-query"]["key_exprs"] == ["shapeform/paper-e1/agent/*/snapshot"]
    assert "shapeform/paper-e1/agent/*/vehicle" in rules["publish-bridge"]["key_exprs"]
    assert "publish-recorder" not in rules
    policies = {p["subjects"][0]: p["rules"] for p in acl["policies"]}
    assert policies["user-recorder"] == ["subscribe", "receive", "snapshot-query", "alive-recorder"]
    assert {"snapshot-serve", "snapshot-queried"} <= set(policies["user-coordinator"])
    assert rules["snapshot-serve"]["key_exprs"] == ["shapeform/paper-e1/coordinator/snapshot"]
    assert {s["id"]: s["usernames"] for s in acl["subjects"]}["user-agent-4"] == ["agent-4"]
    # zenoh 1.10.2 itself accepts the section
    cfg = zenoh.Config()
    cfg.insert_json5("access_control", json.dumps(acl))


def test_as_dict_nests_the_settings(tmp_path: Path) -> None:
    cfg = BusConfig(
        mode="router", listen=["tcp/127.0.0.1:7500"], credentials_file="/c", acl=acl_config("f", 1)
    )
    doc = cfg.as_dict()
    assert doc["mode"] == "router"
    assert doc["listen"] == {"endpoints": ["tcp/127.0.0.1:7500"]}
    assert doc["scouting"] == {"multicast": {"enabled": False}}
    assert doc["transport"]["auth"]["usrpwd"] == {"dictionary_file": "/c"}
    path = tmp_path / "z.json5"
    path.write_text(json.dumps(doc))
    loaded = zenoh.Config.from_file(str(path))
    assert zget(loaded, "access_control/enabled") is True


class FakeLiveliness:
    """Stands in for ``session.liveliness()``: captures the subscriber callback."""

    def __init__(self) -> None:
        self.callback: Callable[[object], None] | None = None

    def declare_subscriber(
        self, key: str, callback: Callable[[object], None], *, history: bool
    ) -> str:
        self.key, self.callback, self.history = key, callback, history
        return "subscriber"


class FakeSample:
    def __init__(self, key: str, kind: zenoh.SampleKind) -> None:
        self.key_expr, self.kind = key, kind


def test_watch_liveliness_reports_transitions_only() -> None:
    fake = FakeLiveliness()
    session = type("FakeSession", (), {"liveliness": lambda self: fake})()
    events: list[tuple[str, bool]] = []
    assert watch_liveliness(session, "f", lambda s, a: events.append((s, a))) == "subscriber"
    assert fake.key == "shapeform/f/alive/*" and fake.history is True
    put, delete = zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE
    assert fake.callback is not None
    for key, kind in [
        ("shapeform/f/alive/agent-1", put),
        ("shapeform/f/alive/agent-1", put),
        ("shapeform/f/alive/bogus-name", put),
        ("shapeform/f/alive/agent-1", delete),
        ("shapeform/f/alive/agent-1", delete),
        ("shapeform/f/alive/bridge", put),
    ]:
        fake.callback(FakeSample(key, kind))
    assert events == [("agent-1", True), ("agent-1", False), ("bridge", True)]


def test_acl_readers_and_declarations() -> None:
    acl = acl_config("f", 1, readers=["launcher"])
    rules = {r["id"]: r for r in acl["rules"]}
    assert {"declare_subscriber", "declare_queryable"} <= set(rules["receive"]["messages"])
    assert rules["receive"]["messages"] == RECEIVE_MESSAGES
    policies = {p["subjects"][0]: p["rules"] for p in acl["policies"]}
    assert policies["user-launcher"] == ["subscribe", "receive", "snapshot-query"]
    with pytest.raises(CredentialsError, match="already a user"):
        acl_config("f", 1, readers=["bridge"])
    creds = generate_credentials(1, extra_users=["launcher"])
    assert list(creds)[-1] == "launcher"
    with pytest.raises(CredentialsError, match="already a user"):
        generate_credentials(1, extra_users=["agent-1"])
