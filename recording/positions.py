"""The Foxglove view of the formation, derived from the agents' authentic State messages.

`PoseTracker` keeps each agent's newest position and, at most once per `period_ns` of log
time, emits a ``foxglove.PosesInFrame`` (agents in id order, so ``poses[k]`` is the k-th
agent) and, when the graph's edges are known, a ``foxglove.SceneUpdate`` drawing them
(protobuf, on the Foxglove SDK's schemas: `recording.foxglove`). The live view
(``shapeform.viewer``) serves the same two channels under the same topics.
Everything is recorded, but only authentic States are drawn: `StatePositions` passes each
one through `protocols.codec.Inbox`, the agents' own rule (fleet, scenario hash, sender,
agent id in range, no replay), so a forged or replayed State never adds or moves a pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from shapeform.protocols import messages
from shapeform.protocols.codec import Inbox
from shapeform.recording import foxglove

__all__ = [
    "STATE_SCHEMA_NAME",
    "POSES_TOPIC",
    "GRAPH_TOPIC",
    "PositionExtractor",
    "StatePositions",
    "DerivedMessage",
    "PoseTracker",
    "pose_tracker",
]

#: Schema name of the messages that carry the agents' positions.
STATE_SCHEMA_NAME = messages.schema_name(messages.State)
#: Topics of the derived channels.
POSES_TOPIC = "foxglove/poses"
GRAPH_TOPIC = "foxglove/graph"

#: ``(key, payload bytes) -> (agent id, x north m, y east m)``, or None for no position
#: (the extractor decodes, and decides which messages to believe).
PositionExtractor = Callable[[str, bytes], tuple[int, float, float] | None]


class StatePositions:
    """``(key, payload) -> (agent, x north m, y east m)`` of an authentic State, else None.

    Validated by an Inbox of the recorded fleet and scenario (its reject counters are in
    ``inbox.counts()``); the recorder still writes every payload as received.
    """

    def __init__(self, fleet: str, scenario_hash: str, n_agents: int) -> None:
        self.inbox = Inbox(fleet, scenario_hash, n_agents=n_agents)

    def __call__(self, key: str, payload: bytes) -> tuple[int, float, float] | None:
        msg = self.inbox.decode(key, payload)
        if not isinstance(msg, messages.State):
            return None
        return msg.agent, msg.x, msg.y


@dataclass(frozen=True)
class DerivedMessage:
    """One message for a derived channel."""

    topic: str
    schema_name: str
    payload: bytes
    time_ns: int


class PoseTracker:
    """Turns the ``shapeform.State`` messages the recorder sees into Foxglove messages.

    ``extract`` reads a position from a State payload; ``edges`` are the graph's edges as
    agent-id pairs (empty: no SceneUpdate channel); ``period_ns`` is the shortest log-time
    interval between two derived messages. Not thread-safe (the writer thread owns it).
    """

    #: The schema name of the messages :meth:`observe` takes.
    type_name = STATE_SCHEMA_NAME

    def __init__(
        self,
        extract: PositionExtractor,
        *,
        edges: Sequence[tuple[int, int]] = (),
        period_ns: int = 50_000_000,
    ) -> None:
        self._extract = extract
        self._edges = tuple((int(a), int(b)) for a, b in edges)
        self._period_ns = period_ns
        self._positions: dict[int, tuple[float, float]] = {}
        self._last_emit: int | None = None
        self.extract_errors = 0

    def schemas(self) -> Iterator[tuple[str, foxglove.WellKnownSchema]]:
        """(topic, the SDK's schema) of each derived channel."""
        yield POSES_TOPIC, foxglove.POSES_IN_FRAME
        if self._edges:
            yield GRAPH_TOPIC, foxglove.SCENE_UPDATE

    def observe(self, key: str, payload: bytes, log_time_ns: int) -> list[DerivedMessage]:
        """Takes one State message; returns the messages now due."""
        try:
            found = self._extract(key, payload)
        except Exception:  # a malformed State must not stop the recorder
            self.extract_errors += 1
            return []
        if found is None:
            return []
        agent, x, y = found
        if not (math.isfinite(x) and math.isfinite(y)):
            self.extract_errors += 1
            return []
        self._positions[int(agent)] = (float(x), float(y))
        if self._last_emit is not None and log_time_ns - self._last_emit < self._period_ns:
            return []
        self._last_emit = log_time_ns
        return self._messages(log_time_ns)

    def _messages(self, time_ns: int) -> list[DerivedMessage]:
        ordered = [self._positions[a] for a in sorted(self._positions)]
        poses = foxglove.poses_in_frame(time_ns, ordered)
        out = [
            DerivedMessage(
                POSES_TOPIC, foxglove.POSES_IN_FRAME.name, foxglove.encode(poses), time_ns
            )
        ]
        if self._edges:
            scene = foxglove.graph_scene_update(time_ns, self._positions, self._edges)
            out.append(
                DerivedMessage(
                    GRAPH_TOPIC, foxglove.SCENE_UPDATE.name, foxglove.encode(scene), time_ns
                )
            )
        return out


def pose_tracker(
    edges: Sequence[tuple[int, int]],
    *,
    fleet: str,
    scenario_hash: str,
    n_agents: int,
    period_ns: int = 50_000_000,
) -> PoseTracker:
    """The Foxglove view of a fleet: poses of its agents 1..``n_agents`` from authentic
    States only (`StatePositions`) and the graph's ``edges`` (1-based agent-id pairs)."""
    return PoseTracker(
        StatePositions(fleet, scenario_hash, n_agents), edges=edges, period_ns=period_ns
    )
