"""Research outside the product (issue 25.3): the studies are not shapeform commands, the
installed package neither holds nor imports them, and they use the public API only.

tests/packaging/test_wheel.py checks the built wheel itself (slow); these read the sources.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

from shapeform import cli
from tests.helpers import REPO

STUDIES = REPO / "studies"
RESEARCH_COMMANDS = ("e4", "study")
#: What a study may import from shapeform: the Python API, the mathematics, the scenario
#: contract and its vocabulary, the root error. Never a process's, the CLI's or the
#: launcher's modules.
PUBLIC = (
    "shapeform.api",
    "shapeform.formation",
    "shapeform.scenario",
    "shapeform.protocols.vocabulary",
    "shapeform.errors",
)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in ``path`` (``import shapeform`` included)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def _setuptools() -> dict[str, object]:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    return pyproject["tool"]["setuptools"]


def _package_folders() -> list[Path]:
    mapping = _setuptools()["package-dir"]
    assert isinstance(mapping, dict)
    return sorted({REPO / folder for folder in mapping.values()})


def test_the_cli_lists_no_research_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert not set(RESEARCH_COMMANDS) & set(cli.COMMAND_MODULES)
    commands = REPO / "shapeform" / "commands"
    left = [p.name for p in commands.glob("*.py") if p.stem.startswith(RESEARCH_COMMANDS)]
    assert left == []
    for name in RESEARCH_COMMANDS:
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 2
        assert f"invalid choice: '{name}'" in capsys.readouterr().err


def test_the_package_neither_ships_nor_imports_the_studies() -> None:
    setup = _setuptools()
    packages, mapping = setup["packages"], setup["package-dir"]
    assert isinstance(packages, list) and isinstance(mapping, dict)
    assert not [p for p in packages if "studies" in p.split(".")]
    assert "studies" not in mapping.values()
    copied = [
        line.split()[1]
        for line in (REPO / "Dockerfile").read_text(encoding="utf-8").splitlines()
        if line.startswith("COPY ")
    ]
    assert copied and not [c for c in copied if "studies" in Path(c).parts]
    offenders = [
        f"{path.relative_to(REPO)}:{line} {module}"
        for folder in _package_folders()
        for path in sorted(folder.rglob("*.py"))
        for line, module in _imports(path)
        if module.split(".")[0] == "studies"
    ]
    assert offenders == []


def test_the_studies_use_the_public_api_only() -> None:
    modules = sorted(STUDIES.rglob("*.py"))
    assert len(modules) > 10  # the scan found the studies
    offenders = [
        f"{path.relative_to(REPO)}:{line} {module}"
        for path in modules
        for line, module in _imports(path)
        if module.split(".")[0] == "shapeform"
        and module != "shapeform"
        and not any(module == p or module.startswith(p + ".") for p in PUBLIC)
    ]
    assert offenders == []
