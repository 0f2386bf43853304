"""The recorder's bus glue: what a key carries and what a payload's header says, from
``protocols`` (DESIGN.md §2 and §3, "MCAP").

`Recorder` takes these as injected callables so that its core stays free of the wire
contract; this module is where the two meet:

* `classify(key)` -> ``("shapeform.<Type>", JSON schema)`` of a shapeform data key, or
  None for any other key (recorded raw, without a schema);
* `header(payload)` -> ``(t_ns, seq, sender, boot)`` of the common header, or None when
  the payload has no readable header (recorded raw and counted malformed);
* `state_position(key, decoded)` and `position_feed(edges)`: the Foxglove view of the
  agents' State messages.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import msgspec

from protocols import keys, messages
from recorder.positions import PositionFeed

__all__ = ["classify", "header", "state_position", "position_feed", "STATE_SCHEMA_NAME"]

#: Schema name of the messages that carry the agents' positions.
STATE_SCHEMA_NAME = messages.schema_name(messages.State)


class _Header(msgspec.Struct):
    """The common header fields the recorder needs (the others are ignored)."""

    t_ns: int
    seq: int
    sender: str
    boot: int


_HEADER = msgspec.json.Decoder(_Header)


@lru_cache(maxsize=len(messages.MESSAGE_TYPES))
def _schema(msg_type: type[messages.Message]) -> tuple[str, Mapping[str, Any]]:
    return messages.schema_name(msg_type), messages.json_schema(msg_type)


def classify(key: str) -> tuple[str, Mapping[str, Any]] | None:
    """Schema name and JSON schema of the type `key` carries (``protocols.keys``), or None
    for a key that is not a shapeform data key."""
    info = keys.try_parse_key(key)
    if info is None:
        return None
    return _schema(info.msg_type)


def header(payload: bytes) -> tuple[int, int, str, int] | None:
    """``(t_ns, seq, sender, boot)`` of a payload's common header; None if unreadable."""
    try:
        h = _HEADER.decode(payload)
    except msgspec.DecodeError:
        return None
    return h.t_ns, h.seq, h.sender, h.boot


def state_position(key: str, decoded: Any) -> tuple[int, float, float] | None:
    """``(agent, x north m, y east m)`` of a decoded State, or None if it has none."""
    if not isinstance(decoded, dict):
        return None
    agent, x, y = decoded.get("agent"), decoded.get("x"), decoded.get("y")
    if type(agent) is not int or agent < 1:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (x, y)):
        return None
    return agent, float(x), float(y)  # type: ignore[arg-type]


def position_feed(edges: Sequence[tuple[int, int]] = (), *, period_ns: int = 50_000_000) -> PositionFeed:
    """The Foxglove view channels of a fleet: poses of every agent and, given the graph's
    `edges` (1-based agent-id pairs), the edges drawn between them."""
    return PositionFeed(
        STATE_SCHEMA_NAME,
        state_position,
        edges=tuple((int(a), int(b)) for a, b in edges),
        period_ns=period_ns,
    )
