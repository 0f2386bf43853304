"""The exception tree (issue 15): one root, one base per package, the CLI catches that one.

Every exception class shapeform defines derives from ``shapeform.errors.ShapeformError``;
the input errors also from ``ValueError``; no package raises a bare ``ValueError`` /
``TypeError`` / ``RuntimeError`` for input; ``shapeform.cli.main`` turns any escaped
ShapeformError into one line and exit 2 (bad input) or 1 (a run that failed).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import math
from pathlib import Path

import pytest

from shapeform import cli
from shapeform.errors import ShapeformError

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DIRS = ("agent", "app", "bridge", "coordinator", "formation", "localizer", "protocols",
                "recorder", "recording", "runtime", "scenario", "shapeform", "viewer")  # fmt: skip
#: The one base of each package (module, class).
BASES = {
    "shapeform.formation.errors": "FormationError",
    "shapeform.protocols.errors": "ProtocolError",
    "shapeform.runtime.errors": "BusError",
    "shapeform.viewer.errors": "ViewerError",
    "shapeform.scenario.errors": "ScenarioError",
    "shapeform.agent.errors": "AgentError",
    "shapeform.coordinator.errors": "CoordinatorError",
    "shapeform.localizer.errors": "LocalizerError",
    "shapeform.bridge.errors": "BridgeError",
    "shapeform.recorder.errors": "RecorderError",
    "shapeform.recording.errors": "RecordingError",
    "shapeform.app.analysis.errors": "AnalysisError",
}
#: Bare built-in raises still in the tree, with the reason each is not an input error.
ALLOWED_BARE_RAISES = {
    # mavgen's generated classes raise TypeError for a field of the wrong type; the
    # hand-built ones for the ids the dialect lacks do the same, as pymavlink's callers expect.
    "bridge/mavlink_extra.py",
    # owned by the compose helper (issue 14 brief); reported to the lead.
    "app/compose.py",
}


def _modules() -> list[str]:
    """Every module of the package folders, by its installed name (``shapeform.<folder>...``)."""
    names = []
    for folder in PACKAGE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] in ("__init__", "__main__"):
                parts = parts[:-1]
            if parts and parts[-1] != "__main__":
                names.append(".".join(("shapeform", *parts) if folder != "shapeform" else parts))
    return [n for n in names if n != "shapeform.__main__"]


def test_the_root_module_imports_nothing():
    tree = ast.parse((ROOT / "shapeform" / "errors.py").read_text(encoding="utf-8"))
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert imports == []


@pytest.mark.parametrize("module, name", sorted(BASES.items()))
def test_each_package_base_derives_from_the_root(module, name):
    base = getattr(importlib.import_module(module), name)
    assert issubclass(base, ShapeformError)


def test_every_exception_class_shapeform_defines_derives_from_the_root():
    strays = []
    for name in _modules():
        module = importlib.import_module(name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, BaseException):
                if not issubclass(cls, ShapeformError):
                    strays.append(f"{name}.{cls.__name__}")
    assert strays == []


def test_scenario_error_lives_in_the_scenario_errors_module():
    from shapeform.scenario import ScenarioError

    assert ScenarioError.__module__ == "shapeform.scenario.errors"
    assert issubclass(ScenarioError, ValueError)


def test_bearing_sensor_error_is_a_formation_input_error():
    from shapeform.formation.errors import BearingSensorError, FormationError

    assert issubclass(BearingSensorError, FormationError) and issubclass(
        BearingSensorError, ValueError
    )


def test_the_never_raised_arm_and_fly_error_is_gone():
    import shapeform.bridge.errors as bridge_errors

    assert not hasattr(bridge_errors, "ArmAndFlyError")


def _bare_raises(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
            func = node.exc.func
            if isinstance(func, ast.Name) and func.id in (
                "ValueError",
                "TypeError",
                "RuntimeError",
            ):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {func.id}")
    return found


def test_no_bare_builtin_raise_in_the_packages():
    found = []
    for folder in PACKAGE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if str(path.relative_to(ROOT)) not in ALLOWED_BARE_RAISES:
                found += _bare_raises(path)
    assert found == []


def test_the_named_input_errors_are_shapeform_value_errors():
    from shapeform.bridge.errors import PacketError
    from shapeform.bridge.packets import PacketEncoder
    from shapeform.formation import FormationError, LawSpec
    from shapeform.recording import RunWriter
    from shapeform.recording.errors import RecordConfigError

    with pytest.raises(FormationError, match="scale mode must be one of"):
        LawSpec(mode="sideways")
    with pytest.raises(PacketError, match="source_system must be an integer in 1..255"):
        PacketEncoder(source_system=0, source_component=1)
    with pytest.raises(PacketError, match="vx must be finite"):
        PacketEncoder(source_system=1, source_component=1).velocity_setpoint(
            target_system=1, vx=math.nan, vy=0.0
        )
    with pytest.raises(RecordConfigError, match="chunk_size must be > 0 bytes"):
        RunWriter("unused.mcap", chunk_size=0)
    for cls in (FormationError, PacketError, RecordConfigError):
        assert issubclass(cls, ShapeformError) and issubclass(cls, ValueError)


@pytest.mark.parametrize(
    "module, name, code",
    [("shapeform.formation.errors", "FormationError", 2),
     ("shapeform.recording.errors", "CorruptRecordingError", 2),
     ("shapeform.errors", "UsageError", 2), ("shapeform.runtime.errors", "BusConfigError", 2),
     ("shapeform.bridge.errors", "BridgeError", 1), ("shapeform.app.launcher", "LaunchError", 1),
     ("shapeform.runtime.errors", "BusOpenError", 1)],
)  # fmt: skip
def test_the_cli_turns_any_shapeform_error_into_one_line_and_2_for_bad_input_else_1(
    monkeypatch, capsys, module, name, code
):
    """Exit 2 for bad input (the ValueErrors), 1 for a run that failed (bus, launch, peer)."""
    error = getattr(importlib.import_module(module), name)

    def explode(_args: object) -> int:
        raise error("first line\n  second line")

    import shapeform.commands.simulate as simulate

    monkeypatch.setattr(simulate, "run_simulate", explode)
    assert cli.main(["simulate", "paper-e1"]) == code
    captured = capsys.readouterr()
    assert captured.err == "shapeform: error: first line; second line\n"
    assert captured.out == ""
