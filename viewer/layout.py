"""The Foxglove layout shipped with shapeform (issue 18): the file the Foxglove app (and
Lichtblick) imports ("Import from file...": ``configById`` + a mosaic ``layout`` tree), its
panel configurations built with the Foxglove SDK's own types (``foxglove.layouts``) so that
they name only settings the app knows.

Three panels side by side: a 3D panel on the ``formation`` frame with every scene channel of
the view (poses, graph, complement, desired shape, velocity arrows, target); a plot of the
scale, the best-fit scale, the shape error and 1/DOS (``foxglove/metrics``); below it the
agents' HOLD states over time (one row per agent, ``foxglove/agents``) and a table of the
vehicles (armed / mode / lost, ``foxglove/vehicles``). The same file serves the live view
(``shapeform view``, ``up --foxglove``) and a replayed recording (``replay --foxglove``).

``python -m shapeform.viewer.layout`` prints the shipped file's path; with ``--check`` it
exits 1 when the file differs from what this module builds (tests/viewer/test_layout.py).
"""

from __future__ import annotations

import json
import sys
from importlib.resources import files
from pathlib import Path
from typing import Any

from shapeform.recording.foxglove import FRAME_ID
from shapeform.viewer import outputs

__all__ = ["LAYOUT_NAME", "layout", "layout_json", "layout_path", "message_paths"]

LAYOUT_NAME = "shapeform.layout.json"
#: Plotted fields of ``foxglove/metrics`` (shapeform.ViewMetrics), in legend order.
PLOTTED = (
    ("scale", "scale Theta"),
    ("fit_scale", "best-fit scale"),
    ("shape_error", "shape error"),
    ("inv_dos", "1/DOS"),
)


def layout() -> Any:
    """The layout as the SDK's ``foxglove.layouts.Layout``."""
    from foxglove import layouts as fl

    topics: dict[str, Any] = {
        outputs.POSES_TOPIC: fl.BaseRendererPosesTopicSettings(visible=True, type="arrow"),
        **{t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in outputs.SCENE_TOPICS},
    }
    three_d = fl.ThreeDeePanel(
        title="formation (x north, y east; ENU in Foxglove)",
        config=fl.ThreeDeeConfig(
            topics=topics,
            follow_tf=FRAME_ID,
            fixed_frame=FRAME_ID,
            follow_mode="follow-none",
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=40.0, phi=0.0),
        ),
    )
    plot = fl.PlotPanel(
        title="scale, shape error, 1/DOS",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"{outputs.METRICS_TOPIC}.{field}", label=label, enabled=True)
                for field, label in PLOTTED
            ],
            show_legend=True,
            x_axis_val="timestamp",
        ),
    )
    holds = fl.StateTransitionsPanel(
        title="HOLD per agent",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(
                    value=f"{outputs.AGENTS_TOPIC}.agents[:].state",
                    label="agent",
                    array_expansion="byIndex",
                ),
                fl.StateTransitionsSeries(
                    value=f"{outputs.AGENTS_TOPIC}.coordinator.state", label="coordinator"
                ),
            ],
            show_points=True,
        ),
    )
    vehicles = fl.TablePanel(
        title="vehicles", config=fl.TableConfig(topic_path=f"{outputs.VEHICLES_TOPIC}.vehicles")
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=plot),
            fl.SplitItem(proportion=1, content=holds),
            fl.SplitItem(proportion=1, content=vehicles),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(content=right)],
        )
    )


#: The SDK's panel types -> the app's panel id prefixes (``"3D!..."``).
APP_PANEL_TYPES = {"ThreeDee": "3D", "Plot": "Plot", "StateTransitions": "StateTransitions",
                   "Table": "Table"}  # fmt: skip


def _mosaic(node: dict[str, Any], config_by_id: dict[str, Any]) -> Any:
    """The SDK's container tree as the app's binary mosaic tree; fills ``config_by_id``."""
    if node.get("type") == "panel":
        panel_id = f"{APP_PANEL_TYPES[node['panelType']]}!shapeform{len(config_by_id)}"
        config = dict(node.get("config", {}))
        if node.get("title"):
            config["foxglovePanelTitle"] = node["title"]
        config_by_id[panel_id] = config
        return panel_id
    items = node["items"]
    if len(items) == 1:
        return _mosaic(items[0]["content"], config_by_id)
    first, rest = items[0], items[1:]
    total = sum(float(item.get("proportion", 1)) for item in items)
    return {
        "first": _mosaic(first["content"], config_by_id),
        "second": _mosaic({"direction": node["direction"], "items": rest}, config_by_id),
        "direction": node["direction"],
        "splitPercentage": round(100.0 * float(first.get("proportion", 1)) / total, 3),
    }


def layout_json() -> str:
    """The layout file's text: the app's import format, indented, one trailing newline."""
    config_by_id: dict[str, Any] = {}
    tree = _mosaic(json.loads(layout().to_json())["content"], config_by_id)
    doc = {
        "configById": config_by_id,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": tree,
    }
    return json.dumps(doc, indent=2) + "\n"


def layout_path() -> Path:
    """The shipped layout file (package data of ``shapeform.viewer``)."""
    return Path(str(files("shapeform.viewer") / LAYOUT_NAME))


def message_paths(doc: Any) -> list[str]:
    """Every message path (``value`` / ``topicPath``) in a layout document."""
    found: list[str] = []
    if isinstance(doc, dict):
        for key, value in doc.items():
            if key in ("value", "topicPath") and isinstance(value, str):
                found.append(value)
            else:
                found.extend(message_paths(value))
    elif isinstance(doc, list):
        for item in doc:
            found.extend(message_paths(item))
    return found


def _main(argv: list[str]) -> int:
    if argv == ["--check"]:
        same = layout_path().read_text(encoding="utf-8") == layout_json()
        print(f"{layout_path()}: {'up to date' if same else 'differs from viewer/layout.py'}")
        return 0 if same else 1
    if argv == ["--write"]:
        layout_path().write_text(layout_json(), encoding="utf-8")
    elif argv:
        print("usage: python -m shapeform.viewer.layout [--check | --write]", file=sys.stderr)
        return 2
    print(layout_path())
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
