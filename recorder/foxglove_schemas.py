"""JSON Schemas of the Foxglove messages the recorder writes, as dicts.

Built from shared blocks, with the names, titles, field names, types and `required` lists
of Foxglove's official JSON schemas (github.com/foxglove/foxglove-sdk,
``schemas/jsonschema/PosesInFrame.json`` and ``SceneUpdate.json``; every primitive list of
``foxglove.SceneEntity`` is present because Foxglove's schema requires them all).
Descriptions are shortened; the optional, newer ``message_id``/``lineage`` fields are left
out because the recorder never sets them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["POSES_IN_FRAME", "SCENE_UPDATE", "poses_in_frame_schema", "scene_update_schema"]

POSES_IN_FRAME = "foxglove.PosesInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"

JsonDict = dict[str, Any]

# -- schema building blocks (as in Foxglove's generated schemas) ---------------------


def _obj(title: str | None, description: str, props: JsonDict, required: Sequence[str]) -> JsonDict:
    out: JsonDict = {}
    if title is not None:
        out["title"] = title
    out.update(
        {
            "description": description,
            "type": "object",
            "properties": props,
            "required": list(required),
        }
    )
    return out


def _num(description: str) -> JsonDict:
    return {"type": "number", "description": description}


def _typed(kind: str, description: str) -> JsonDict:
    return {"type": kind, "description": description}


def _array(items: JsonDict, description: str) -> JsonDict:
    return {"type": "array", "items": items, "description": description}


def _time(description: str) -> JsonDict:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _duration(description: str) -> JsonDict:
    return {
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _vector3(description: str = "Point denoting position in 3D space") -> JsonDict:
    props = {k: _num(f"{k} coordinate length") for k in "xyz"}
    return _obj("foxglove.Vector3", description, props, "xyz")


def _point3() -> JsonDict:
    props = {k: _num(f"{k} coordinate position") for k in "xyz"}
    return _obj("foxglove.Point3", "A point representing a position in 3D space", props, "xyz")


def _quaternion() -> JsonDict:
    props = {k: _num(f"{k} value") for k in "xyzw"}
    return _obj("foxglove.Quaternion", "Quaternion denoting orientation in 3D space", props, "xyzw")


def _pose(description: str) -> JsonDict:
    props = {"position": _vector3(), "orientation": _quaternion()}
    return _obj("foxglove.Pose", description, props, ("position", "orientation"))


def _color(description: str) -> JsonDict:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    props = {k: _num(f"{v} value between 0 and 1") for k, v in names.items()}
    return _obj("foxglove.Color", description, props, "rgba")


def _indices() -> JsonDict:
    return _array(
        {"type": "integer", "minimum": 0}, "Indices into the `points` and `colors` attribute arrays"
    )


# -- PosesInFrame ------------------------------------------------------------------------


def poses_in_frame_schema() -> JsonDict:
    """JSON Schema of ``foxglove.PosesInFrame`` (a fresh dict)."""
    pose = _pose("A position and orientation for an object or reference frame in 3D space")
    props = {
        "timestamp": _time("Timestamp of pose"),
        "frame_id": _typed("string", "Frame of reference for pose position and orientation"),
        "poses": _array(pose, "Poses in 3D space"),
    }
    return _obj(
        POSES_IN_FRAME,
        "An array of timestamped poses for an object or reference frame in 3D space",
        props,
        ("timestamp", "frame_id", "poses"),
    )


# -- SceneUpdate -------------------------------------------------------------------------


def _arrow() -> JsonDict:
    props = {
        "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
        "shaft_length": _num("Length of the arrow shaft"),
        "shaft_diameter": _num("Diameter of the arrow shaft"),
        "head_length": _num("Length of the arrow head"),
        "head_diameter": _num("Diameter of the arrow head"),
        "color": _color("Color of the arrow"),
    }
    return _obj("foxglove.ArrowPrimitive", "A primitive representing an arrow", props, list(props))


def _sized(title: str, description: str, extra: Mapping[str, JsonDict] | None = None) -> JsonDict:
    props: JsonDict = {
        "pose": _pose(f"Position and orientation of the {title}"),
        "size": _vector3(f"Size of the {title}"),
    }
    props.update(extra or {})
    props["color"] = _color(f"Color of the {title}")
    return _obj(f"foxglove.{title}", description, props, list(props))


def _line() -> JsonDict:
    line_type = {
        "title": "foxglove.LineType",
        "description": "Drawing primitive to use for lines",
        "oneOf": [
            {"title": "LINE_STRIP", "const": 0, "description": "Connected line segments"},
            {"title": "LINE_LOOP", "const": 1, "description": "Closed polygon"},
            {"title": "LINE_LIST", "const": 2, "description": "Individual line segments"},
        ],
    }
    props = {
        "type": line_type,
        "pose": _pose("Origin of lines relative to reference frame"),
        "thickness": _num("Line thickness"),
        "scale_invariant": _typed("boolean", "Whether `thickness` is in screen pixels"),
        "points": _array(_point3(), "Points along the line"),
        "color": _color("Solid color to use for the whole line"),
        "colors": _array(_color("A color in RGBA format"), "Per-point colors"),
        "indices": _indices(),
    }
    return _obj(
        "foxglove.LinePrimitive",
        "A primitive representing a series of points connected by lines",
        props,
        list(props),
    )


def _triangles() -> JsonDict:
    props = {
        "pose": _pose("Origin of triangles relative to reference frame"),
        "points": _array(_point3(), "Vertices to use for triangles"),
        "color": _color("Solid color to use for the whole shape"),
        "colors": _array(_color("A color in RGBA format"), "Per-vertex colors"),
        "indices": _indices(),
    }
    return _obj(
        "foxglove.TriangleListPrimitive",
        "A primitive representing a set of triangles",
        props,
        list(props),
    )


def _text() -> JsonDict:
    props = {
        "pose": _pose("Position of the center of the text box and orientation of the text"),
        "billboard": _typed("boolean", "Whether the text always faces the camera"),
        "font_size": _num("Font size (height of one line of text)"),
        "scale_invariant": _typed("boolean", "Whether `font_size` is in screen pixels"),
        "color": _color("Color of the text"),
        "text": _typed("string", "Text"),
    }
    return _obj(
        "foxglove.TextPrimitive", "A primitive representing a text label", props, list(props)
    )


def _model() -> JsonDict:
    props = {
        "pose": _pose("Origin of model relative to reference frame"),
        "scale": _vector3("Scale factor to apply to the model along each axis"),
        "color": _color("Solid color to use for the whole model if `override_color` is true."),
        "override_color": _typed(
            "boolean", "Whether to use `color` instead of the model's materials"
        ),
        "url": _typed("string", "URL pointing to model file"),
        "media_type": _typed("string", "Media type of embedded model"),
        "data": {"type": "string", "contentEncoding": "base64", "description": "Embedded model"},
    }
    return _obj(
        "foxglove.ModelPrimitive", "A primitive representing a 3D model file", props, list(props)
    )


def _entity() -> JsonDict:
    kv = _obj(
        "foxglove.KeyValuePair",
        "A key with its associated value",
        {"key": _typed("string", "Key"), "value": _typed("string", "Value")},
        ("key", "value"),
    )
    props = {
        "timestamp": _time("Timestamp of the entity"),
        "frame_id": _typed("string", "Frame of reference"),
        "id": _typed("string", "Identifier for the entity"),
        "lifetime": _duration("Length of time after which the entity is removed; zero: never"),
        "frame_locked": _typed("boolean", "Whether the entity follows `frame_id` as it moves"),
        "metadata": _array(kv, "Additional user-provided metadata associated with the entity"),
        "arrows": _array(_arrow(), "Arrow primitives"),
        "cubes": _array(
            _sized("CubePrimitive", "A primitive representing a cube or rectangular prism"),
            "Cube primitives",
        ),
        "spheres": _array(
            _sized("SpherePrimitive", "A primitive representing a sphere or ellipsoid"),
            "Sphere primitives",
        ),
        "cylinders": _array(
            _sized(
                "CylinderPrimitive",
                "A primitive representing a cylinder",
                {
                    "bottom_scale": _num("Bottom face diameter ratio, 0-1"),
                    "top_scale": _num("Top face diameter ratio, 0-1"),
                },
            ),
            "Cylinder primitives",
        ),
        "lines": _array(_line(), "Line primitives"),
        "triangles": _array(_triangles(), "Triangle list primitives"),
        "texts": _array(_text(), "Text primitives"),
        "models": _array(_model(), "Model primitives"),
    }
    return _obj("foxglove.SceneEntity", "A visual element in a 3D scene", props, list(props))


def _deletion() -> JsonDict:
    kind = {
        "title": "foxglove.SceneEntityDeletionType",
        "description": "Type of deletion action to perform",
        "oneOf": [
            {
                "title": "MATCHING_ID",
                "const": 0,
                "description": "Delete the entity with the provided `id`",
            },
            {
                "title": "ALL",
                "const": 1,
                "description": "Delete all existing entities on the same topic",
            },
        ],
    }
    props = {
        "timestamp": _time("Only matching entities earlier than this timestamp will be deleted."),
        "type": kind,
        "id": _typed("string", "Identifier which must match if `type` is `MATCHING_ID`."),
    }
    return _obj(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        props,
        list(props),
    )


def scene_update_schema() -> JsonDict:
    """JSON Schema of ``foxglove.SceneUpdate`` (a fresh dict)."""
    props = {
        "deletions": _array(_deletion(), "Scene entities to delete"),
        "entities": _array(_entity(), "Scene entities to add or replace"),
    }
    return _obj(
        SCENE_UPDATE,
        "An update to the entities displayed in a 3D scene",
        props,
        ("deletions", "entities"),
    )
