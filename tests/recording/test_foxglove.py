"""The recorder's Foxglove views on the Foxglove SDK's schemas: the SDK's names and protobuf
descriptors, and built messages that decode, through Google's protobuf runtime with the
SDK's descriptor, to the formation's points in ENU."""

from __future__ import annotations

import math

import pytest
from shapeform.recording import foxglove

from tests.recording.foxglove_decode import proto_decoder


def _decode(schema: foxglove.WellKnownSchema, message: object):
    return proto_decoder(schema.name, schema.data)(foxglove.encode(message))  # type: ignore[arg-type]


def test_schemas_are_the_sdks_well_known_ones():
    assert foxglove.POSES_IN_FRAME.name == "foxglove.PosesInFrame"
    assert foxglove.SCENE_UPDATE.name == "foxglove.SceneUpdate"
    for schema in (foxglove.POSES_IN_FRAME, foxglove.SCENE_UPDATE):
        assert schema.encoding == schema.message_encoding == "protobuf"
        assert len(schema.data) > 100  # a FileDescriptorSet, not a name


def test_built_poses_decode_and_map_north_east_to_enu():
    msg = _decode(
        foxglove.POSES_IN_FRAME,
        foxglove.poses_in_frame(1_500_000_000_250, [(1.0, 2.0), (3.0, -4.0)]),
    )
    assert (msg.timestamp.seconds, msg.timestamp.nanos) == (1500, 250)
    assert msg.frame_id == "formation"
    p0 = msg.poses[0].position
    assert (p0.x, p0.y, p0.z) == (2.0, 1.0, 0.0)  # x = east, y = north
    q = msg.poses[1].orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)


def test_built_scene_update_draws_known_edges_and_each_agent():
    positions = {1: (0.0, 0.0), 2: (1.0, 0.0), 3: (1.0, 2.0)}
    msg = _decode(
        foxglove.SCENE_UPDATE,
        foxglove.graph_scene_update(2_000_000_000, positions, [(1, 2), (2, 3), (3, 4)]),
    )
    edges, agents = msg.entities
    assert (edges.id, agents.id) == ("formation-edges", "formation-agents")
    assert len(edges.lines[0].points) == 4  # edges 1-2 and 2-3; agent 4 is unknown
    assert edges.frame_id == "formation" and edges.timestamp.seconds == 2
    assert [t.text for t in agents.texts] == ["1", "2", "3"]
    assert [(s.pose.position.x, s.pose.position.y) for s in agents.spheres] == [
        (0.0, 0.0),
        (0.0, 1.0),
        (2.0, 1.0),
    ]


def test_arrow_points_along_the_velocity_in_enu():
    arrows = foxglove.arrows_entity(
        0,
        "v",
        {1: ((0.0, 0.0), (0.0, 2.0)), 2: ((1.0, 1.0), (0.0, 0.0))},
        colors={1: foxglove.rgba(1, 0, 0)},
    )
    msg = _decode(foxglove.SCENE_UPDATE, foxglove.scene_update([arrows]))
    (arrow,) = msg.entities[0].arrows  # a zero velocity draws none
    q = arrow.pose.orientation  # east (formation y) is ENU +x: no yaw
    assert math.isclose(q.w, 1.0) and math.isclose(q.z, 0.0, abs_tol=1e-15)
    assert arrow.shaft_length + arrow.head_length == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("cov", "axes"),
    [
        ([4.0, 0.0, 0.0, 1.0], (2.0, 1.0)),
        ([1.0, 0.0, 0.0, 9.0], (1.0, 3.0)),
        ([2.0, 1.0, 1.0, 2.0], None),
    ],
)
def test_ellipse_points_lie_on_the_sigma_contour(cov, axes):
    pts = foxglove.ellipse_points((10.0, -5.0), cov, sigmas=2.0, count=64)
    a, b, c, d = cov
    det = a * d - b * c
    inv = [d / det, -b / det, -c / det, a / det]
    for x, y in pts:  # the Mahalanobis distance of every point is 2
        dx, dy = x - 10.0, y + 5.0
        m2 = dx * (inv[0] * dx + inv[1] * dy) + dy * (inv[2] * dx + inv[3] * dy)
        assert m2 == pytest.approx(4.0)
    if axes is not None:
        assert max(abs(x - 10.0) for x, _ in pts) == pytest.approx(2.0 * axes[0])
        assert max(abs(y + 5.0) for _, y in pts) == pytest.approx(2.0 * axes[1], rel=1e-2)
