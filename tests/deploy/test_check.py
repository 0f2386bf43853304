"""Every service's command and healthcheck of the compose files passes ``shapeform … --check``.

Run in-process exactly as written (container paths mapped to the host, secure variant
with its environment and real secret files). A command whose subcommand or ``--check``
does not exist fails, naming what it needs: a compose file that names a vanished
subcommand is broken, not a test to skip.
"""

from __future__ import annotations

import io
import os
import shlex
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import pytest
from shapeform.app.compose import write_secrets

from shapeform.cli import main as cli_main
from tests.deploy.compose_env import (
    LocalStack,
    generated_json,
    generated_text,
    interpolate,
    merge,
    require_subcommands,
    supports_check,
)
from tests.helpers import REPO, free_port

SCENARIOS = {"paper-e1": "scenarios/paper-e1.toml", "paper-e4": "scenarios/paper-e4.toml"}
SNIPPET = (
    "add `add_check_arg(parser)` in register() and `if args.check: return run_check(args, "
    "role=...)` in run() (shapeform.commands.check)"
)


def _doc(scenario: str, secure: bool, secrets: Path) -> dict[str, Any]:
    env = {"SHAPEFORM_SECRETS": str(secrets)}
    if secure and scenario != SCENARIOS["paper-e1"]:  # only E1's router config is checked in
        conf = secrets.parent / "router.secure.json5"
        conf.write_text(generated_text(str(REPO / scenario), "--router-config", "--secure"))
        env["SHAPEFORM_ROUTER_CONFIG"] = str(conf)
    doc = interpolate(generated_json(scenario), env)
    if secure:
        doc = merge(doc, interpolate(generated_json(scenario, "--secure"), env))
    return doc


def _cases() -> list[Any]:
    cases = []
    for key, path in SCENARIOS.items():
        doc = generated_json(path)
        for variant in ("base", "secure"):
            for name, svc in doc["services"].items():
                if "profiles" in svc:
                    continue  # not started by `docker-compose up` for this scenario
                for what in ("command", "healthcheck"):
                    if name == "router" and what == "healthcheck":
                        continue  # a shell test of the listening socket (test_compose_run)
                    cases.append(
                        pytest.param(path, variant, name, what, id=f"{key}-{variant}-{name}-{what}")
                    )
    return cases


def _argv(stack: LocalStack, name: str, what: str) -> list[str]:
    if name == "router":
        return stack.command(name)[3:]
    argv = stack.healthcheck(name) if what == "healthcheck" else stack.command(name)
    return argv[3:]  # drop "python -m shapeform"


@pytest.mark.parametrize(("scenario", "variant", "name", "what"), _cases())
def test_service_passes_check(
    scenario: str,
    variant: str,
    name: str,
    what: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    secrets = tmp_path / "secrets"
    write_secrets(secrets, 4 if "e1" in scenario else 3)
    doc = _doc(scenario, variant == "secure", secrets)
    stack = LocalStack(
        doc, spawner=lambda *a, **k: None, volumes={"runs": tmp_path}, port=free_port()
    )
    argv = _argv(stack, name, what)
    command = argv[0]
    require_subcommands([command])
    if not supports_check(command):
        pytest.fail(f"`shapeform {command}` has no --check: {SNIPPET}")
    for key in list(os.environ):
        if key.startswith("SHAPEFORM_"):
            monkeypatch.delenv(key)
    for key, value in stack.environment(name).items():
        monkeypatch.setenv(key, value)
    out = io.StringIO()
    with redirect_stdout(out):
        code = cli_main([*argv, "--check"])
    err = capsys.readouterr().err
    assert code == 0, f"shapeform {shlex.join(argv)} --check -> {code}: {err}"
    assert out.getvalue().strip(), "--check printed nothing"


def test_a_vanished_subcommand_fails_and_is_never_skipped() -> None:
    """Issue 14: "not on main yet" skips turned a vanished subcommand into a skip."""
    with pytest.raises(AssertionError, match=r"runs `shapeform agent`, which does not exist"):
        require_subcommands(["agent", "record"], have={"record", "router"})
    require_subcommands(["agent", "record"], have={"agent", "record"})  # all there: passes
