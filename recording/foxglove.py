"""The Foxglove messages of the formation view, built with the Foxglove SDK's well-known
schemas (``foxglove-sdk``: ``foxglove.messages``), used by the recorder's derived channels
and by the live view (``shapeform.viewer``).

Encoding. The SDK encodes its well-known messages as protobuf; each schema (a protobuf
``FileDescriptorSet``) comes from the SDK (`schema_of`), never copied by hand. A recording
stores them on channels with message encoding ``protobuf``: the ``mcap`` reader reads
them (raw, or decoded with ``mcap-protobuf-support``), ``analyze`` skips derived channels,
and Foxglove / Lichtblick decode them with the stored schema.

Frame. The formation plane has x = north, y = east (DESIGN.md §3, NED-like). Foxglove's
3D panel is right-handed with z up, so the views use frame ``formation`` as ENU:
Foxglove x = east (formation y), Foxglove y = north (formation x), z = 0 (up), i.e. the
usual NED -> ENU change, a proper rotation in 3D (z down becomes z up). Nothing is
mirrored physically: the top-down view shows north up and east right, as on a map.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    Duration,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    PosesInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

__all__ = [
    "FRAME_ID",
    "WellKnownSchema",
    "schema_of",
    "POSES_IN_FRAME",
    "SCENE_UPDATE",
    "foxglove_time",
    "enu_point",
    "poses_in_frame",
    "graph_scene_update",
    "segments_entity",
    "spheres_entity",
    "arrows_entity",
    "ellipse_points",
    "scene_update",
    "rgba",
    "encode",
]

#: Frame of the views (ENU, see the module docstring).
FRAME_ID = "formation"

#: A formation-plane point ``(x north m, y east m)``.
PlanePoint = tuple[float, float]


class _Encodable(Protocol):
    def encode(self) -> bytes: ...


@dataclass(frozen=True)
class WellKnownSchema:
    """A Foxglove well-known schema as the SDK defines it (what an MCAP channel stores)."""

    name: str  # "foxglove.PosesInFrame", ...
    encoding: str  # schema encoding: "protobuf"
    data: bytes  # the FileDescriptorSet
    message_encoding: str  # "protobuf"


def schema_of(message_type: type) -> WellKnownSchema:
    """The SDK's schema of a ``foxglove.messages`` type (e.g. ``PosesInFrame``)."""
    schema = message_type.get_schema()  # type: ignore[attr-defined]
    return WellKnownSchema(schema.name, schema.encoding, bytes(schema.data), schema.encoding)


POSES_IN_FRAME = schema_of(PosesInFrame)
SCENE_UPDATE = schema_of(SceneUpdate)

_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_FOREVER = Duration(sec=0, nsec=0)


def rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def foxglove_time(time_ns: int) -> Timestamp:
    """A Foxglove timestamp from ns since the Unix epoch."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def enu_point(x_north: float, y_east: float, z_up: float = 0.0) -> Point3:
    """Foxglove point (ENU, z up) of a formation-plane point (x north, y east)."""
    return Point3(x=float(y_east), y=float(x_north), z=float(z_up))


def _pose_at(x_north: float, y_east: float, z_up: float = 0.0, q: Quaternion = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=float(y_east), y=float(x_north), z=float(z_up)), orientation=q)


def poses_in_frame(
    time_ns: int, points: Sequence[PlanePoint], *, frame_id: str = FRAME_ID
) -> PosesInFrame:
    """One pose (identity orientation) per formation point ``(x_north, y_east)``, in order."""
    return PosesInFrame(
        timestamp=foxglove_time(time_ns),
        frame_id=frame_id,
        poses=[_pose_at(x, y) for x, y in points],
    )


def _entity(time_ns: int, entity_id: str, **primitives: object) -> SceneEntity:
    return SceneEntity(
        timestamp=foxglove_time(time_ns),
        frame_id=FRAME_ID,
        id=entity_id,
        lifetime=_FOREVER,
        **primitives,  # type: ignore[arg-type]
    )


def segments_entity(
    time_ns: int,
    entity_id: str,
    segments: Iterable[tuple[PlanePoint, PlanePoint]],
    *,
    color: Color,
    thickness: float = 0.03,
    loop: Sequence[PlanePoint] | None = None,
) -> SceneEntity:
    """Line segments (a line list) between formation points; ``loop`` adds a closed polygon."""
    points: list[Point3] = []
    for a, b in segments:
        points += [enu_point(*a), enu_point(*b)]
    lines = [
        LinePrimitive(
            type=LinePrimitiveLineType.LineList,
            pose=_pose_at(0.0, 0.0),
            thickness=thickness,
            points=points,
            color=color,
        )
    ]
    if loop:
        lines.append(
            LinePrimitive(
                type=LinePrimitiveLineType.LineLoop,
                pose=_pose_at(0.0, 0.0),
                thickness=thickness,
                points=[enu_point(*p) for p in loop],
                color=color,
            )
        )
    return _entity(time_ns, entity_id, lines=lines)


def spheres_entity(
    time_ns: int,
    entity_id: str,
    points: Mapping[int, PlanePoint],
    *,
    color: Color,
    colors: Mapping[int, Color] | None = None,
    size: float = 0.15,
    labels: bool = True,
) -> SceneEntity:
    """A sphere (and a label with the agent id) per agent, in ``colors[agent]`` or ``color``."""
    spheres, texts = [], []
    for agent, (x, y) in sorted(points.items()):
        color_of = color if colors is None else colors.get(agent, color)
        spheres.append(
            SpherePrimitive(
                pose=_pose_at(x, y), size=Vector3(x=size, y=size, z=size), color=color_of
            )
        )
        if labels:
            texts.append(
                TextPrimitive(
                    pose=_pose_at(x, y, 0.2),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=rgba(1.0, 1.0, 1.0),
                    text=str(agent),
                )
            )
    return _entity(time_ns, entity_id, spheres=spheres, texts=texts)


def _yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def arrows_entity(
    time_ns: int,
    entity_id: str,
    arrows: Mapping[int, tuple[PlanePoint, tuple[float, float]]],
    *,
    colors: Mapping[int, Color],
    seconds: float = 1.0,
) -> SceneEntity:
    """An arrow per agent from its position along its velocity ``(vx north, vy east)`` m/s,
    ``seconds`` s long (the distance covered at that speed); none for a zero velocity."""
    out = []
    for agent, ((x, y), (vx, vy)) in sorted(arrows.items()):
        speed = math.hypot(vx, vy)
        if speed == 0.0:
            continue
        length = speed * seconds
        head = min(0.3 * length, 0.15)
        out.append(
            ArrowPrimitive(
                pose=_pose_at(x, y, 0.0, _yaw_quaternion(math.atan2(vx, vy))),  # ENU: x east
                shaft_length=max(length - head, 0.0),
                shaft_diameter=0.03,
                head_length=head,
                head_diameter=0.08,
                color=colors[agent],
            )
        )
    return _entity(time_ns, entity_id, arrows=out)


def ellipse_points(
    center: PlanePoint, cov: Sequence[float], *, sigmas: float, count: int = 48
) -> list[PlanePoint]:
    """``count`` formation points on the ``sigmas``-sigma ellipse of the row-major 2x2
    covariance ``cov`` (m^2, north/east) about ``center``."""
    a, b, c, d = (float(v) for v in cov)
    off = 0.5 * (b + c)
    # eigen-decomposition of the symmetric [[a, off], [off, d]]
    mean, diff = 0.5 * (a + d), 0.5 * (a - d)
    rad = math.hypot(diff, off)
    l1, l2 = max(mean + rad, 0.0), max(mean - rad, 0.0)
    theta = 0.5 * math.atan2(2.0 * off, a - d)
    ct, st = math.cos(theta), math.sin(theta)
    r1, r2 = sigmas * math.sqrt(l1), sigmas * math.sqrt(l2)
    out = []
    for k in range(count):
        phi = 2.0 * math.pi * k / count
        u, v = r1 * math.cos(phi), r2 * math.sin(phi)
        out.append((center[0] + ct * u - st * v, center[1] + st * u + ct * v))
    return out


def scene_update(entities: Sequence[SceneEntity]) -> SceneUpdate:
    """A ``foxglove.SceneUpdate`` that adds or replaces ``entities`` (same ids replace)."""
    return SceneUpdate(deletions=[], entities=list(entities))


_EDGE_COLOR = rgba(0.3, 0.6, 1.0)
_AGENT_COLOR = rgba(1.0, 0.55, 0.1)


def graph_scene_update(
    time_ns: int,
    positions: Mapping[int, PlanePoint],
    edges: Sequence[tuple[int, int]],
    *,
    agent_colors: Mapping[int, Color] | None = None,
) -> SceneUpdate:
    """The graph's edges (a line list, drawn when both ends have a position) and a sphere
    and label per agent, as the entities ``formation-edges`` and ``formation-agents``.
    `positions` maps agent id to ``(x_north, y_east)``; `edges` are agent-id pairs."""
    segments = [(positions[a], positions[b]) for a, b in edges if a in positions and b in positions]
    return scene_update(
        [
            segments_entity(time_ns, "formation-edges", segments, color=_EDGE_COLOR),
            spheres_entity(
                time_ns, "formation-agents", positions, color=_AGENT_COLOR, colors=agent_colors
            ),
        ]
    )


def encode(message: _Encodable) -> bytes:
    """The protobuf bytes of an SDK message."""
    return message.encode()
