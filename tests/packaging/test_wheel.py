"""The wheel, installed alone into a throwaway venv and run from an empty directory.

One installed name (issue 15): ``import shapeform.agent`` works and ``import agent`` does
not; the bundled scenarios are package data (``shapeform simulate paper-e1`` by name);
``shapeform demo`` runs up + record + analyse there; every package folder of the checkout is
in the wheel, and the research (studies/, issue 25.3) is not: no studies folder, no research
command. Dependencies come from the package index with the project's pins
(``constraints.txt``), as a user's ``pip install`` would get them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from tests.helpers import REPO

pytestmark = pytest.mark.slow
PACKAGES = (
    "agent",
    "app",
    "bridge",
    "coordinator",
    "formation",
    "localizer",
    "protocols",
    "recorder",
    "recording",
    "runtime",
    "scenario",
    "scenarios",
    "viewer",
)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the venv's bin directory, the wheel) with only shapeform and its dependencies."""
    root = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "-q",
            "-w",
            str(root / "dist"),
            str(REPO),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = (root / "dist").glob("shapeform-*.whl")
    venv.create(root / "venv", with_pip=True)
    bin_dir = root / "venv" / "bin"
    install = subprocess.run(
        [
            str(bin_dir / "python"),
            "-m",
            "pip",
            "install",
            "-q",
            "-c",
            str(REPO / "constraints.txt"),
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert install.returncode == 0, install.stderr[-2000:]
    return bin_dir, wheel


def _run(
    bin_dir: Path, cwd: Path, *argv: str, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        [str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_every_package_folder_is_in_the_wheel(installed: tuple[Path, Path]) -> None:
    names = zipfile.ZipFile(installed[1]).namelist()
    tops = {n.split("/")[0] for n in names if not n.startswith("shapeform-")}
    assert tops == {"shapeform"}, tops  # one installed name
    for folder in PACKAGES:
        for path in (REPO / folder).glob("*.py"):
            assert f"shapeform/{folder}/{path.name}" in names, path
    assert "shapeform/scenarios/paper-e1.toml" in names
    research = [
        n
        for n in names
        if n.startswith(("studies/", "shapeform/studies/"))
        or n.startswith(("shapeform/commands/study", "shapeform/commands/e4"))
        or n in ("shapeform/formation/batch.py", "shapeform/formation/topology.py")
    ]
    assert research == []


def test_the_installed_cli_lists_no_research_command(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    shapeform = installed[0] / "shapeform"
    listed = _run(installed[0], tmp_path, shapeform, "--help")
    assert listed.returncode == 0 and "simulate" in listed.stdout, listed.stderr
    for name in ("e4", "study"):
        assert f"    {name} " not in listed.stdout, listed.stdout
        refused = _run(installed[0], tmp_path, shapeform, name)
        assert refused.returncode == 2 and f"invalid choice: '{name}'" in refused.stderr
    studies = _run(installed[0], tmp_path, installed[0] / "python", "-c", "import studies")
    assert studies.returncode != 0 and "ModuleNotFoundError" in studies.stderr


def test_one_name_is_importable_and_the_folders_are_not(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    python = installed[0] / "python"
    ok = _run(
        installed[0],
        tmp_path,
        python,
        "-c",
        "import shapeform.agent, shapeform.protocols, shapeform.testing.fake_autopilot;"
        "print(shapeform.agent.__file__)",
    )
    assert ok.returncode == 0 and "site-packages/shapeform/agent" in ok.stdout, ok.stderr
    for name in PACKAGES:
        bad = _run(installed[0], tmp_path, python, "-c", f"import {name}")
        assert bad.returncode != 0 and "ModuleNotFoundError" in bad.stderr, (name, bad.stdout)


def test_bundled_scenarios_by_name_from_an_empty_directory(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    out = _run(installed[0], tmp_path, installed[0] / "shapeform", "simulate", "paper-e1", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["optimal_constant_scale"] == pytest.approx(0.5)
    missing = _run(installed[0], tmp_path, installed[0] / "shapeform", "simulate", "no-such")
    assert missing.returncode == 2 and "(bundled: hexagon-6, " in missing.stderr
    assert all(name in missing.stderr for name in ("paper-e1", "paper-e4", "mission-square"))


def test_demo_then_analyze_from_an_empty_directory(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    shapeform = installed[0] / "shapeform"
    demo = _run(
        installed[0],
        tmp_path,
        shapeform,
        "demo",
        "--run-dir",
        "run",
        "--duration",
        "4",
        timeout=240,
    )
    assert demo.returncode == 0, demo.stderr[-3000:]
    analyzed = _run(installed[0], tmp_path, shapeform, "analyze", "run/run.mcap", "--json")
    assert analyzed.returncode == 0, analyzed.stderr
    assert json.loads(analyzed.stdout)["ticks"] == 200  # 4 s at 50 Hz
