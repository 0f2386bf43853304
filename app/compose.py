"""docker-compose files, Zenoh router configs and secrets generated from a scenario.

DESIGN.md §2 (one process per role, a router, auth + ACL) and §3 (the CLI). Pure
functions of a :class:`~scenario.Scenario` and :class:`ComposeOptions`, except
:func:`write_secrets`:

* :func:`compose_file` — the base ``docker-compose.yml``: ``router`` (the official
  ``eclipse/zenoh`` image at the eclipse-zenoh Python pin), ``recorder``, ``agent-1..n``,
  ``localizer``, ``bridge``, ``coordinator``, and ``view`` (the live Foxglove view, profile
  ``view``); every Python service runs ``shapeform …
  --connect tcp/router:7447`` (multicast does not cross container networks).
* :func:`secure_override` — ``docker-compose.secure.yml``: the router with usrpwd auth and
  the generated ACL, each process logged in through ``SHAPEFORM_ZENOH_USER`` /
  ``SHAPEFORM_ZENOH_PASSWORD_FILE`` with its password as a compose secret.
* :func:`router_config` — the JSON5 file read by zenohd (``-c``) and by ``shapeform router
  --config`` alike.
* :func:`to_yaml`, :func:`to_json5` — deterministic text (the checked-in files are compared
  byte for byte with the generator's output).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path, PurePosixPath
from typing import Any

from shapeform.protocols.keys import agent_sender, validate_fleet
from shapeform.runtime.config import BusConfig
from shapeform.runtime.security import (
    acl_config,
    generate_credentials,
    usernames,
    write_credentials,
)
from shapeform.scenario import Scenario

from shapeform import __version__

__all__ = [
    "ROUTER_HOST",
    "ROUTER_PORT",
    "ROUTER_CONFIG_TARGET",
    "ROUTER_SECRET",
    "SECRETS_TARGET",
    "RUN_FILE",
    "DEFAULT_MAVLINK_URL",
    "ComposeOptions",
    "zenoh_image",
    "compose_file",
    "secure_override",
    "router_config",
    "secure_router_config_path",
    "to_yaml",
    "to_json5",
    "write_secrets",
]

ROUTER_HOST = "router"  # the router's service name = its DNS name on the compose network
ROUTER_PORT = 7447
ROUTER_CONFIG_TARGET = "/etc/zenoh/router.json5"
ROUTER_SECRET = "zenoh-users"  # the router's usrpwd dictionary (user:password lines)
SECRETS_TARGET = "/run/secrets"
SCENARIOS_TARGET = "/scenarios"
RUN_FILE = "/runs/run.mcap"
VIEW_USER = "view"  # the live view's read-only bus user in the secured files (issue 18)
VIEW_PORT = 8765  # the Foxglove WebSocket port inside the view's container
DEFAULT_MAVLINK_URL = "udpout:host.docker.internal:14550"
_HEALTH_PYTHON = {"interval": "5s", "timeout": "8s", "retries": 5, "start_period": "30s"}
_HEALTH_ROUTER = {"interval": "2s", "timeout": "2s", "retries": 15, "start_period": "5s"}


def zenoh_image() -> str:
    """``eclipse/zenoh:<the installed eclipse-zenoh version>`` (1.10.2 with constraints.txt)."""
    return f"eclipse/zenoh:{version('eclipse-zenoh')}"


@dataclass(frozen=True, kw_only=True)
class ComposeOptions:
    """How to lay the scenario out as compose services.

    ``scenario_path`` is the scenario file relative to the compose file's directory (the
    project directory); it is mounted read-only at ``/scenarios/<name>``. ``fleet`` None
    means the scenario name (and no ``--fleet`` flag in the commands).
    """

    scenario_path: str
    fleet: str | None = None
    mavlink_url: str = DEFAULT_MAVLINK_URL
    router_connect: Sequence[str] = ()  # router-config only: other sites' routers
    coordination: str | None = None  # --coordination: passed to every service (issue 17)

    def __post_init__(self) -> None:
        if self.fleet is not None:
            validate_fleet(self.fleet)
        BusConfig(mode="router", connect=self.router_connect)  # BusConfigError names a bad one


def _fleet(scenario: Scenario, options: ComposeOptions) -> str:
    return validate_fleet(options.fleet or scenario.name)


def _host_path(path: str) -> str:
    posix = PurePosixPath(Path(path).as_posix())
    if posix.is_absolute() or str(posix).startswith("../"):
        return str(posix)
    return f"./{posix}"


def _scenario_target(options: ComposeOptions) -> str:
    return f"{SCENARIOS_TARGET}/{PurePosixPath(Path(options.scenario_path).as_posix()).name}"


def _bus_args(scenario: Scenario, options: ComposeOptions) -> list[str]:
    args = ["--connect", f"tcp/{ROUTER_HOST}:{ROUTER_PORT}"]
    if options.fleet is not None:
        args += ["--fleet", options.fleet]
    return args


def _healthcheck(scenario: Scenario, options: ComposeOptions, sender: str) -> dict[str, Any]:
    """``shapeform ping``: the process's liveliness token ``alive/<sender>`` is present."""
    test = ["CMD", "shapeform", "ping", "--connect", f"tcp/{ROUTER_HOST}:{ROUTER_PORT}"]
    test += ["--fleet", _fleet(scenario, options), "--alive", sender]
    return {"test": test, **_HEALTH_PYTHON}


def _python_service(
    scenario: Scenario,
    options: ComposeOptions,
    *,
    sender: str,
    command: list[str],
    after: Mapping[str, str],
    volumes: Sequence[str] = (),
) -> dict[str, Any]:
    scen = f"{_host_path(options.scenario_path)}:{_scenario_target(options)}:ro"
    return {
        "image": f"${{SHAPEFORM_IMAGE:-shapeform:{__version__}}}",
        "build": ".",
        "init": True,
        "command": [*command, *_override_args(options), *_bus_args(scenario, options)],
        "volumes": [scen, *volumes],
        "depends_on": {name: {"condition": cond} for name, cond in after.items()},
        "healthcheck": _healthcheck(scenario, options, sender),
        "restart": "on-failure",
        "stop_grace_period": "15s",
    }


def _override_args(options: ComposeOptions) -> list[str]:
    """The scenario override every service loads the scenario with (the same hash)."""
    return [] if options.coordination is None else ["--coordination", options.coordination]


def _router_service() -> dict[str, Any]:
    port_hex = f"{ROUTER_PORT:04X}"
    listening = f"grep -qsE ':{port_hex} [0-9A-F]+:0000 0A' /proc/net/tcp /proc/net/tcp6"
    return {
        "image": zenoh_image(),
        "init": True,
        "command": ["-c", ROUTER_CONFIG_TARGET],
        "ports": [f"${{SHAPEFORM_ROUTER_PORT:-{ROUTER_PORT}}}:{ROUTER_PORT}"],
        "volumes": [
            f"${{SHAPEFORM_ROUTER_CONFIG:-./deploy/zenoh/router.json5}}:{ROUTER_CONFIG_TARGET}:ro"
        ],
        "healthcheck": {"test": ["CMD-SHELL", listening], **_HEALTH_ROUTER},
        "restart": "unless-stopped",
    }


def _bridge_mavlink(scenario: Scenario, options: ComposeOptions) -> list[str]:
    if scenario.mavlink.endpoints:  # one endpoint per agent in the scenario: use those
        return []
    default = scenario.mavlink.url or options.mavlink_url
    return ["--mavlink", f"${{SHAPEFORM_MAVLINK_URL:-{default}}}"]


def compose_file(scenario: Scenario, options: ComposeOptions) -> dict[str, Any]:
    """The base compose document (services in start order, then the ``runs`` volume).

    Start order through ``depends_on``: router healthy -> recorder healthy (so the MCAP
    holds the first tick) -> agents, localizer, bridge -> coordinator (after the agents; none
    with ``coordination = "consensus"``, issue 17).
    Restarts: the router unless stopped; the processes on failure (an agent resumes from
    the coordinator's snapshot); the recorder never (a restart would overwrite the file).
    Without a ``[target]`` the localizer has nothing to do and sits in profile
    ``localizer`` (started only with ``--profile localizer``). The live view (issue 18) is
    in profile ``view`` (``--profile view``): read only, off the control path, on
    ``127.0.0.1:${SHAPEFORM_VIEW_PORT:-8765}`` of the host.
    """
    scen = _scenario_target(options)
    ready = {"router": "service_healthy", "recorder": "service_healthy"}
    services: dict[str, Any] = {"router": _router_service()}
    recorder = _python_service(
        scenario,
        options,
        sender="recorder",
        after={"router": "service_healthy"},
        command=["record", scen, "--out", RUN_FILE],
        volumes=["runs:/runs"],
    )
    # A restarted recorder would start run.mcap afresh: keep the cut file (salvageable).
    services["recorder"] = {**recorder, "restart": "no"}
    agents = [agent_sender(i) for i in range(1, scenario.n + 1)]
    for i, name in enumerate(agents, start=1):
        services[name] = _python_service(
            scenario, options, sender=name, after=ready, command=["agent", scen, "--id", str(i)]
        )
    localizer = _python_service(
        scenario, options, sender="localizer", after=ready, command=["localizer", scen]
    )
    if scenario.target is None:
        localizer = {"profiles": ["localizer"], **localizer}
    services["localizer"] = localizer
    bridge = _python_service(
        scenario,
        options,
        sender="bridge",
        after=ready,
        command=["bridge", scen, *_bridge_mavlink(scenario, options)],
    )
    services["bridge"] = {**bridge, "extra_hosts": ["host.docker.internal:host-gateway"]}
    if scenario.control.coordination == "coordinator":  # consensus: none (issue 17)
        services["coordinator"] = _python_service(
            scenario,
            options,
            sender="coordinator",
            after={**ready, **dict.fromkeys(agents, "service_started")},
            command=["coordinator", scen],
        )
    services["view"] = _view_service(scenario, options)
    return {"services": services, "volumes": {"runs": {}}}


def _view_service(scenario: Scenario, options: ComposeOptions) -> dict[str, Any]:
    """``shapeform view``: no liveliness token (a reader), so healthy once it listens."""
    view = _python_service(
        scenario,
        options,
        sender=VIEW_USER,
        after={"router": "service_healthy"},
        command=["view", _scenario_target(options), "--foxglove", f"0.0.0.0:{VIEW_PORT}"],
    )
    port_hex = f"{VIEW_PORT:04X}"
    listening = f"grep -qsE ':{port_hex} [0-9A-F]+:0000 0A' /proc/net/tcp /proc/net/tcp6"
    return {
        "profiles": ["view"],
        **view,
        "ports": [f"127.0.0.1:${{SHAPEFORM_VIEW_PORT:-{VIEW_PORT}}}:{VIEW_PORT}"],
        "healthcheck": {"test": ["CMD-SHELL", listening], **_HEALTH_PYTHON},
    }


def secure_router_config_path(scenario: Scenario, options: ComposeOptions) -> str:
    """Where the secured router config of this fleet lives:
    ``deploy/zenoh/<fleet>.secure.json5``."""
    return f"deploy/zenoh/{_fleet(scenario, options)}.secure.json5"


def secure_override(scenario: Scenario, options: ComposeOptions) -> dict[str, Any]:
    """The override that secures the base file (``-f docker-compose.yml -f <this>``)."""
    conf = secure_router_config_path(scenario, options)
    services: dict[str, Any] = {
        "router": {
            "volumes": [f"${{SHAPEFORM_ROUTER_CONFIG:-./{conf}}}:{ROUTER_CONFIG_TARGET}:ro"],
            "secrets": [ROUTER_SECRET],
        }
    }
    users = usernames(scenario.n)
    order = [
        "recorder",
        *(u for u in users if u.startswith("agent-")),
        "localizer",
        "bridge",
        *(["coordinator"] if scenario.control.coordination == "coordinator" else []),
        VIEW_USER,
    ]
    for user in order:
        services[user] = {
            "environment": {
                "SHAPEFORM_ZENOH_USER": user,
                "SHAPEFORM_ZENOH_PASSWORD_FILE": f"{SECRETS_TARGET}/{user}",
            },
            "secrets": [user],
        }
    where = "${SHAPEFORM_SECRETS:-./deploy/secrets}"
    secrets = {name: {"file": f"{where}/{name}"} for name in [ROUTER_SECRET, *order]}
    return {"services": services, "secrets": secrets}


def router_config(
    scenario: Scenario | None = None,
    options: ComposeOptions | None = None,
    *,
    secure: bool = False,
) -> dict[str, Any]:
    """The router's zenoh config (the same keys for zenohd and Python router mode).

    Listens on ``tcp/0.0.0.0:7447`` (not ``[::]``: Docker networks often have IPv6 off),
    multicast scouting off. ``secure`` adds the usrpwd dictionary (a compose secret) and
    ``runtime.security.acl_config`` for the fleet; it needs the scenario.
    """
    doc: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": [f"tcp/0.0.0.0:{ROUTER_PORT}"]},
    }
    if options is not None and options.router_connect:
        doc["connect"] = {"endpoints": list(options.router_connect)}
    doc["scouting"] = {"multicast": {"enabled": False}}
    if secure:
        if scenario is None or options is None:
            raise ValueError("a secured router config needs the scenario (for the ACL)")
        doc["transport"] = {
            "auth": {"usrpwd": {"dictionary_file": f"{SECRETS_TARGET}/{ROUTER_SECRET}"}}
        }
        doc["access_control"] = acl_config(
            _fleet(scenario, options), scenario.n, readers=[VIEW_USER]
        )
    return doc


# --- text -----------------------------------------------------------------------------

_PLAIN = re.compile(r"^(?:[A-Za-z0-9_./]|-+[A-Za-z0-9])[A-Za-z0-9_./:@=+-]*$")
_NUMERIC_LOOKING = re.compile(r"^(?=.*[0-9])[-+0-9a-fA-F.:_xXoO]*$")
_YAML11_WORDS = {"y", "n", "yes", "no", "on", "off", "true", "false", "null", "~", ".inf", ".nan"}
_WIDTH = 100


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if not isinstance(value, str):
        raise TypeError(f"cannot write {type(value).__name__} {value!r} as a YAML scalar")
    plain = (
        _PLAIN.match(value) is not None
        and not value.endswith(":")
        and _NUMERIC_LOOKING.match(value) is None
        and value.lower() not in _YAML11_WORDS
    )
    return value if plain else json.dumps(value)


def _flow(head: str, items: Sequence[Any]) -> list[str]:
    """``head [a, b, ...]`` with JSON-quoted strings, wrapped under the ``[`` at _WIDTH."""
    tokens = [json.dumps(v) if isinstance(v, str) else _scalar(v) for v in items]
    lines = [f"{head} ["]
    cont = " " * len(lines[0])
    for i, token in enumerate(tokens):
        piece = token + ("," if i < len(tokens) - 1 else "]")
        if lines[-1][-1] not in "[" and len(lines[-1]) + 1 + len(piece) > _WIDTH:
            lines[-1] = lines[-1].rstrip()
            lines.append(cont)
        elif lines[-1][-1] != "[" and not lines[-1].endswith(" "):
            lines[-1] += " "
        lines[-1] += piece
    if not tokens:
        lines[-1] += "]"
    return lines


def _yaml_lines(doc: Mapping[str, Any], indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    for key, value in doc.items():
        head = f"{pad}{_scalar(key)}:"
        if isinstance(value, Mapping):
            lines += [f"{head} {{}}"] if not value else [head, *_yaml_lines(value, indent + 2)]
        elif isinstance(value, list | tuple):
            lines += _flow(head, value)
        else:
            lines.append(f"{head} {_scalar(value)}")
    return lines


def to_yaml(doc: Mapping[str, Any], *, header: Sequence[str] = ()) -> str:
    """Block-style YAML of mappings, scalar lists and scalars; ``header`` as ``#`` lines.

    Top-level entries are separated by a blank line, and so are services.
    """
    lines = [f"# {line}".rstrip() for line in header]
    for key, value in doc.items():
        lines.append("")
        lines.append(f"{_scalar(key)}:")
        if isinstance(value, Mapping):
            for i, (name, body) in enumerate(value.items()):
                if i and key == "services":
                    lines.append("")
                lines += _yaml_lines({name: body}, 2)
        else:
            raise TypeError(f"top-level {key!r} must be a mapping")
    return "\n".join(lines).lstrip("\n") + "\n"


def to_json5(doc: Mapping[str, Any], *, header: Sequence[str] = ()) -> str:
    """JSON (valid JSON5) with ``//`` header lines, 2-space indentation."""
    lines = [f"// {line}".rstrip() for line in header]
    return "\n".join([*lines, json.dumps(doc, indent=2)]) + "\n"


def write_secrets(
    directory: str | os.PathLike[str], n_agents: int, *, force: bool = False
) -> list[Path]:
    """Fresh credentials for every user, as compose secret files in ``directory``.

    ``zenoh-users`` is the router's usrpwd dictionary (mode 0600; zenohd runs as root).
    ``<user>`` holds that user's password alone, mode 0644 so that the image's non-root
    user can read it through the bind mount compose uses for file secrets; the directory
    itself is 0700, so other host users cannot. Refuses to overwrite without ``force``.
    """
    target = Path(directory)
    dictionary = target / ROUTER_SECRET
    if dictionary.exists() and not force:
        raise FileExistsError(f"{dictionary} exists: pass --force to replace every password")
    target.mkdir(parents=True, exist_ok=True)
    os.chmod(target, 0o700)
    creds = generate_credentials(n_agents, extra_users=[VIEW_USER])
    written = [write_credentials(dictionary, creds)]
    for user, password in creds.items():
        path = target / user
        tmp = target / f".{user}.tmp"
        tmp.write_text(password + "\n", encoding="utf-8")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        written.append(path)
    return written
