"""The shipped Foxglove layout (viewer/shapeform.layout.json, issue 18): what viewer/layout.py
builds with the SDK's panel types, in the app's import format, naming only the view's own
channels and fields that their schemas have."""

from __future__ import annotations

import json
import re

import pytest
from shapeform.recording.foxglove import FRAME_ID
from shapeform.viewer import layout, outputs


@pytest.fixture(scope="module")
def doc() -> dict:
    return json.loads(layout.layout_path().read_text(encoding="utf-8"))


def test_the_shipped_file_is_what_the_module_builds(capsys: pytest.CaptureFixture[str]) -> None:
    assert layout.layout_path().read_text(encoding="utf-8") == layout.layout_json()
    assert layout._main(["--check"]) == 0 and "up to date" in capsys.readouterr().out


def _leaves(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict) and node["direction"] in ("row", "column"), node
    assert 0 < node["splitPercentage"] < 100, node
    return _leaves(node["first"]) + _leaves(node["second"])


def test_the_mosaic_and_the_panel_configs_match(doc: dict) -> None:
    assert set(doc) >= {"configById", "layout", "globalVariables", "playbackConfig"}
    leaves = _leaves(doc["layout"])
    assert sorted(leaves) == sorted(doc["configById"]) and len(set(leaves)) == len(leaves)
    kinds = sorted(panel_id.split("!")[0] for panel_id in leaves)
    assert kinds == ["3D", "Plot", "StateTransitions", "Table"], kinds


def test_the_3d_panel_shows_every_scene_channel_on_the_formation_frame(doc: dict) -> None:
    (three_d,) = [c for k, c in doc["configById"].items() if k.startswith("3D!")]
    assert set(three_d["topics"]) == {outputs.POSES_TOPIC, *outputs.SCENE_TOPICS}
    assert all(t["visible"] for t in three_d["topics"].values())
    assert three_d["followTf"] == FRAME_ID


def _schema_has(schema: dict, defs: dict, fields: list[str]) -> bool:
    """Whether a JSON schema (msgspec's) has the field path ``fields`` (``[:]`` for arrays)."""
    node = schema
    for field in fields:
        while "$ref" in node or "anyOf" in node:
            if "$ref" in node:
                node = defs[node["$ref"].split("/")[-1]]
            else:
                node = next(n for n in node["anyOf"] if n.get("type") != "null")
        name, _, index = field.partition("[")
        if name not in node.get("properties", {}):
            return False
        node = node["properties"][name]
        if index:
            while "$ref" in node:
                node = defs[node["$ref"].split("/")[-1]]
            if node.get("type") != "array":
                return False
            node = node["items"]
    return True


def test_every_message_path_names_a_channel_and_a_field_it_has(doc: dict) -> None:
    paths = layout.message_paths(doc["configById"])
    assert len(paths) >= 7, paths
    for path in paths:
        topic, *fields = path.split(".")
        assert re.fullmatch(r"[a-zA-Z0-9_/-]+", topic), path  # unquoted topic in the grammar
        assert topic in outputs.JSON_CHANNELS, path
        name, struct = outputs.JSON_CHANNELS[topic]
        schema = outputs.json_schema(struct, name)
        assert _schema_has(schema, schema.get("$defs", {}), fields), path


def test_the_plot_holds_the_formation_figures(doc: dict) -> None:
    (plot,) = [c for k, c in doc["configById"].items() if k.startswith("Plot!")]
    values = [p["value"] for p in plot["paths"]]
    for field in ("scale", "shape_error", "inv_dos"):
        assert f"{outputs.METRICS_TOPIC}.{field}" in values
