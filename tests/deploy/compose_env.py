"""docker-compose files as compose reads them, and their services run on this machine.

There is no YAML parser in the venv, so the document is the generator's JSON
(``shapeform compose --format json``); tests check with the real ``docker-compose config``
that the JSON and the checked-in YAML say the same, and that :func:`interpolate` and
:func:`merge` agree with compose's own variable substitution and override merging.

:class:`LocalStack` then runs a compose document's services as local processes: each
service's ``command`` exactly as written, with the entrypoint ``shapeform`` as ``python -m
shapeform``, container paths mapped to the host paths of its volumes and secrets, and
``router`` resolved to 127.0.0.1 on a free port; the ``router`` service (the zenohd image)
is replaced by ``shapeform router`` on the same JSON5 config. ``depends_on`` conditions
are honoured by running the services' healthcheck commands.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from shapeform.app.compose import ROUTER_HOST, ROUTER_PORT, ROUTER_SECRET

from shapeform.cli import main as cli_main
from tests.helpers import PYTHON, REPO, Child

__all__ = [
    "DOCKER_COMPOSE",
    "compose_config",
    "generated_json",
    "generated_text",
    "interpolate",
    "escape",
    "merge",
    "subcommands",
    "require_subcommands",
    "supports_check",
    "LocalStack",
]

DOCKER_COMPOSE = shutil.which("docker-compose")
_VAR = re.compile(
    r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?-)([^}]*))?\}|\$([A-Za-z_][A-Za-z0-9_]*)"
)


def compose_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """This environment without any SHAPEFORM_* variable, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPEFORM_")}
    return {**env, **(extra or {})}


def compose_config(
    files: Sequence[str | os.PathLike[str]],
    *,
    env: Mapping[str, str] | None = None,
    profiles: Sequence[str] = (),
    quiet: bool = False,
) -> subprocess.CompletedProcess[str]:
    """``docker-compose --project-directory REPO [-f F]... [--profile P]... config [-q]``."""
    if DOCKER_COMPOSE is None:
        raise RuntimeError("docker-compose is not on PATH (CI installs Debian's docker-compose)")
    cmd = [DOCKER_COMPOSE, "--project-directory", str(REPO)]
    for f in files:
        cmd += ["-f", str(f)]
    for p in profiles:
        cmd += ["--profile", p]
    cmd += ["config", *(["-q"] if quiet else [])]
    return subprocess.run(
        cmd, capture_output=True, text=True, env=compose_env(env), cwd=REPO, timeout=60
    )


def generated_text(*argv: str) -> str:
    """stdout of ``shapeform compose ARGV`` (in-process), run for the project directory REPO."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli_main(["compose", *argv, "--project-dir", str(REPO)])
    if code != 0:
        raise AssertionError(f"shapeform compose {' '.join(argv)} exited {code}")
    return out.getvalue()


def generated_json(scenario: str, *flags: str) -> dict[str, Any]:
    """The compose document of ``shapeform compose SCENARIO FLAGS --format json``."""
    return json.loads(generated_text(str(REPO / scenario), *flags, "--format", "json"))


def interpolate(value: Any, env: Mapping[str, str]) -> Any:
    """Compose's variable substitution: ``$$``, ``$VAR``, ``${VAR}``, ``${VAR:-d}``,
    ``${VAR-d}``."""
    if isinstance(value, str):

        def sub(m: re.Match[str]) -> str:
            if m.group(0) == "$$":
                return "$"
            name = m.group(1) or m.group(4)
            if m.group(2) == ":-":
                return env.get(name) or m.group(3)
            if m.group(2) == "-":
                return env[name] if name in env else m.group(3)
            return env.get(name, "")

        return _VAR.sub(sub, value)
    if isinstance(value, Mapping):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    return value


def escape(value: Any) -> Any:
    """Every ``$`` doubled: an interpolated document that compose leaves as it is."""
    if isinstance(value, str):
        return value.replace("$", "$$")
    if isinstance(value, Mapping):
        return {k: escape(v) for k, v in value.items()}
    if isinstance(value, list):
        return [escape(v) for v in value]
    return value


def _volume_target(spec: str) -> str:
    return spec.split(":")[1]


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Compose's override merge for the keys the generator writes (of interpolated files).

    Mappings (``environment``, ``depends_on``, top-level ``secrets``) merge key by key,
    ``volumes`` by container path, ``secrets`` lists append, anything else is replaced;
    a service named in the override gets its volumes sorted by container path and its
    ``extra_hosts`` as a mapping, as compose 1.29 writes them (order and form only).
    """
    out = json.loads(json.dumps(base))
    for top, body in override.items():
        if top != "services":
            out.setdefault(top, {}).update(body)
            continue
        for name, svc in body.items():
            target = out["services"].setdefault(name, {})
            if isinstance(target.get("extra_hosts"), list):  # compose merges them as a mapping
                target["extra_hosts"] = dict(h.split(":", 1) for h in target["extra_hosts"])
            for key, value in svc.items():
                if key == "volumes":
                    kept = [
                        v
                        for v in target.get(key, [])
                        if _volume_target(v) not in {_volume_target(x) for x in value}
                    ]
                    target[key] = kept + list(value)
                elif key == "secrets":
                    target[key] = target.get(key, []) + [
                        v for v in value if v not in target.get(key, [])
                    ]
                elif isinstance(value, Mapping):
                    target[key] = {**target.get(key, {}), **value}
                else:
                    target[key] = value
            if "volumes" in target:  # compose keys them by container path, in sorted order
                target["volumes"] = sorted(target["volumes"], key=_volume_target)
    return out


def subcommands() -> set[str]:
    """The subcommands ``shapeform`` has right now."""
    from shapeform.cli import build_parser

    parser = build_parser()
    for action in parser._actions:  # argparse keeps the subparsers here
        if hasattr(action, "choices") and isinstance(action.choices, dict):
            return set(action.choices)
    return set()


def require_subcommands(commands: Sequence[str], *, have: set[str] | None = None) -> None:
    """Fail (AssertionError, never a skip) naming each of ``commands`` that ``shapeform``
    lacks: a compose file that runs a vanished subcommand is broken (issue 14)."""
    known = subcommands() if have is None else have
    missing = sorted({c for c in commands if c not in known})
    if missing:
        raise AssertionError(
            f"the compose file runs `shapeform {'`, `shapeform '.join(missing)}`, which "
            f"{'does' if len(missing) == 1 else 'do'} not exist (subcommands: {sorted(known)})"
        )


def supports_check(command: str) -> bool:
    """Does ``shapeform COMMAND`` take ``--check``?"""
    from shapeform.cli import build_parser

    parser = build_parser()
    for action in parser._actions:
        if (
            hasattr(action, "choices")
            and isinstance(action.choices, dict)
            and command in action.choices
        ):
            return any("--check" in a.option_strings for a in action.choices[command]._actions)
    return False


class LocalStack:
    """A compose document's services as local processes (see the module docstring)."""

    def __init__(
        self,
        doc: Mapping[str, Any],
        *,
        spawner: Callable[..., Child],
        volumes: Mapping[str, Path],
        port: int,
        child_timeout: float = 120.0,
    ) -> None:
        self.doc = doc
        self.services: Mapping[str, Any] = doc["services"]
        self.spawner = spawner
        self.named_volumes = volumes
        self.port = port
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.child_timeout = child_timeout
        self.children: dict[str, Child] = {}

    # --- paths and commands --------------------------------------------------------
    def mounts(self, name: str) -> dict[str, str]:
        """Container path -> host path for the service's volumes and secrets."""
        svc = self.services[name]
        out: dict[str, str] = {}
        for spec in svc.get("volumes", []):
            source, target = spec.split(":")[:2]
            if source.startswith((".", "/")):
                out[target] = str((REPO / source).resolve())
            else:
                out[target] = str(self.named_volumes[source])
        for secret in svc.get("secrets", []):
            out[f"/run/secrets/{secret}"] = str(
                (REPO / self.doc["secrets"][secret]["file"]).resolve()
            )
        return out

    def to_host(self, name: str, arg: str) -> str:
        """One argument or variable value with container paths and ``router:7447`` mapped."""
        for target, host in sorted(self.mounts(name).items(), key=lambda kv: -len(kv[0])):
            if arg == target or arg.startswith(target + "/"):
                return host + arg[len(target) :]
        return arg.replace(f"tcp/{ROUTER_HOST}:{ROUTER_PORT}", self.endpoint)

    def environment(self, name: str) -> dict[str, str]:
        env = self.services[name].get("environment", {})
        return {key: self.to_host(name, str(value)) for key, value in env.items()}

    def local_argv(self, name: str, argv: Sequence[str]) -> list[str]:
        """``shapeform ARGS`` (the image's entrypoint) as ``python -m shapeform ARGS``, mapped."""
        return [PYTHON, "-m", "shapeform", *(self.to_host(name, a) for a in argv)]

    def command(self, name: str) -> list[str]:
        """What runs locally for the service."""
        svc = self.services[name]
        if name != ROUTER_HOST:
            return self.local_argv(name, svc["command"])
        flag, config = svc["command"]
        if flag != "-c":
            raise AssertionError(f"router command {svc['command']} is not ['-c', CONFIG]")
        argv = [PYTHON, "-m", "shapeform", "router", "--config", self.to_host(name, config)]
        argv += ["--listen", self.endpoint]
        if ROUTER_SECRET in svc.get("secrets", []):
            argv += ["--credentials", self.to_host(name, f"/run/secrets/{ROUTER_SECRET}")]
        return argv

    def healthcheck(self, name: str) -> list[str]:
        """The service's healthcheck test, runnable here."""
        test = self.services[name]["healthcheck"]["test"]
        if test[0] == "CMD-SHELL":
            wanted = f":{ROUTER_PORT:04X} "
            if wanted not in test[1]:
                raise AssertionError(
                    f"router healthcheck {test[1]!r} does not name port {ROUTER_PORT}"
                )
            return ["/bin/sh", "-c", test[1].replace(wanted, f":{self.port:04X} ")]
        if test[0] != "CMD" or test[1] != "shapeform":
            raise AssertionError(f"{name}: healthcheck {test} is not ['CMD', 'shapeform', ...]")
        return self.local_argv(name, test[2:])

    # --- running -------------------------------------------------------------------
    def start_order(self, names: Sequence[str]) -> list[str]:
        """``names`` in an order where every dependency comes first (file order otherwise)."""
        done: list[str] = []

        def visit(name: str, path: tuple[str, ...]) -> None:
            if name in done:
                return
            if name in path:
                raise AssertionError(f"depends_on cycle: {' -> '.join((*path, name))}")
            for dep in self.services[name].get("depends_on", {}):
                if dep in names:
                    visit(dep, (*path, name))
            done.append(name)

        for name in names:
            visit(name, ())
        return done

    def run_healthcheck(self, name: str) -> subprocess.CompletedProcess[str]:
        env = {**compose_env(), **self.environment(name)}
        timeout = float(self.services[name]["healthcheck"]["timeout"].rstrip("s"))
        return subprocess.run(
            self.healthcheck(name),
            capture_output=True,
            text=True,
            env=env,
            cwd=REPO,
            timeout=timeout + 10,
        )

    def wait_healthy(self, name: str, *, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            result = self.run_healthcheck(name)
            if result.returncode == 0:
                return
            child = self.children.get(name)
            if child is not None and child.proc.poll() is not None:
                raise AssertionError(
                    f"{name} exited {child.proc.returncode} before healthy: {self.logs(name)}"
                )
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"{name} not healthy after {timeout} s: healthcheck {self.healthcheck(name)} "
                    f"-> {result.returncode} {result.stderr[-500:]}; {self.logs(name)}"
                )
            time.sleep(0.2)

    def start(self, names: Sequence[str], *, health_timeout: float = 40.0) -> None:
        """Start ``names`` (and only those; not twice) in dependency order, honouring conditions.

        A dependency outside ``names`` is not waited for (that service is not run).
        """
        for name in self.start_order(names):
            if name in self.children:
                continue
            for dep, cond in self.services[name].get("depends_on", {}).items():
                if dep not in names:
                    continue
                if cond["condition"] == "service_healthy":
                    self.wait_healthy(dep, timeout=health_timeout)
                elif cond["condition"] != "service_started":
                    raise AssertionError(f"{name}: unexpected condition {cond}")
            env = {**compose_env(), **self.environment(name)}
            self.children[name] = self.spawner(
                self.command(name), timeout=self.child_timeout, env=env
            )

    def logs(self, name: str) -> str:
        child = self.children.get(name)
        if child is None:
            return f"{name}: not started"
        return f"{name} stdout {child.stdout_lines[-15:]} stderr {child.stderr_lines[-15:]}"
