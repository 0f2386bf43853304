"""Every Zenoh key expression of shapeform: build keys, parse them back, say who may publish.

DESIGN.md §2. Layout (``<fleet>`` defaults to the scenario name)::

    shapeform/<fleet>/agent/<i>/state      State     published by "agent-<i>"
    shapeform/<fleet>/agent/<i>/cmd        Command   published by "agent-<i>"
    shapeform/<fleet>/agent/<i>/bearing    Bearing   published by "agent-<i>"
    shapeform/<fleet>/agent/<i>/status     Status    published by "agent-<i>"
    shapeform/<fleet>/agent/<i>/consensus  Consensus published by "agent-<i>" (consensus mode)
    shapeform/<fleet>/agent/<i>/vehicle    Vehicle   published by "bridge"
    shapeform/<fleet>/coordinator/gains    Gains     published by "coordinator"
    shapeform/<fleet>/coordinator/status   Status    published by "coordinator"
    shapeform/<fleet>/localizer/estimate   Estimate  published by "localizer"
    shapeform/<fleet>/localizer/status     Status    published by "localizer"
    shapeform/<fleet>/bridge/<i>/setpoint  Setpoint  published by "bridge"
    shapeform/<fleet>/bridge/<i>/flight    FlightStatus published by "bridge"
    shapeform/<fleet>/bridge/status        Status    published by "bridge"
    shapeform/<fleet>/alive/<sender>       liveliness token of a process (no payload)
    shapeform/<fleet>/coordinator/snapshot queryable of the coordinator (replies: payload =
                                           a message, attachment = its data key)
    shapeform/<fleet>/agent/<i>/snapshot   queryable of agent i in consensus mode (the same
                                           replies: what it holds of itself and neighbours)
"""

from __future__ import annotations

import re
from typing import NamedTuple

from shapeform.protocols.errors import KeyExprError
from shapeform.protocols.messages import (
    MAX_AGENTS,
    Bearing,
    Command,
    Consensus,
    Estimate,
    FlightStatus,
    Gains,
    Message,
    Setpoint,
    State,
    Status,
    Vehicle,
)

__all__ = [
    "PREFIX",
    "group_name",
    "AGENT_TOPICS",
    "SERVICE_SENDERS",
    "KeyInfo",
    "validate_fleet",
    "validate_sender",
    "agent_sender",
    "sender_agent",
    "agent_key",
    "state_key",
    "cmd_key",
    "bearing_key",
    "consensus_key",
    "agent_snapshot_key",
    "snapshot_agent",
    "vehicle_key",
    "agent_status_key",
    "gains_key",
    "coordinator_status_key",
    "estimate_key",
    "localizer_status_key",
    "setpoint_key",
    "flight_key",
    "all_flights_wildcard",
    "BRIDGE_TOPICS",
    "bridge_status_key",
    "alive_key",
    "alive_wildcard",
    "snapshot_key",
    "fleet_wildcard",
    "all_agents_wildcard",
    "parse_key",
    "try_parse_key",
    "parse_alive_key",
]

PREFIX = "shapeform"
#: Topics under ``agent/<i>/``, with their type.
AGENT_TOPICS: dict[str, type[Message]] = {
    "state": State,
    "cmd": Command,
    "bearing": Bearing,
    "status": Status,
    "vehicle": Vehicle,
    "consensus": Consensus,
}
#: Topics under ``bridge/<i>/``, with their type (published by the bridge only).
BRIDGE_TOPICS: dict[str, type[Message]] = {
    "setpoint": Setpoint,
    "flight": FlightStatus,
}
#: Senders that are not agents.
SERVICE_SENDERS = ("coordinator", "localizer", "bridge", "recorder")

_SERVICE_TOPICS: dict[tuple[str, str], type[Message]] = {
    ("coordinator", "gains"): Gains,
    ("coordinator", "status"): Status,
    ("localizer", "estimate"): Estimate,
    ("localizer", "status"): Status,
    ("bridge", "status"): Status,
}
_FORBIDDEN_FLEET = re.compile(r"[/*$#?\s]")
_AGENT_ID = re.compile(r"^[1-9][0-9]{0,5}$")
_AGENT_SENDER = re.compile(r"^agent-([1-9][0-9]{0,5})$")


class KeyInfo(NamedTuple):
    """A parsed data key: where it sits, what it carries and who may publish it."""

    fleet: str
    role: str  # "agent" | "coordinator" | "localizer" | "bridge"
    agent: int | None  # 1-based agent id for agent/<i>/* and bridge/<i>/*, else None
    topic: str  # "state", "cmd", "gains", ...
    msg_type: type[Message]
    sender: str  # the only sender allowed to publish on this key


def validate_fleet(fleet: str) -> str:
    """Return ``fleet`` if it is one usable Zenoh chunk, else raise KeyExprError."""
    if not isinstance(fleet, str) or not fleet:
        raise KeyExprError(f"fleet name must be a non-empty string, found {fleet!r}")
    if len(fleet) > 100:
        raise KeyExprError(f"fleet name is {len(fleet)} characters long; at most 100 allowed")
    bad = _FORBIDDEN_FLEET.search(fleet)
    if bad is not None:
        raise KeyExprError(
            f"fleet name {fleet!r} contains {bad.group()!r}; "
            "'/', '*', '$', '#', '?' and whitespace are not allowed"
        )
    if fleet.startswith("@") or not fleet.isprintable():
        raise KeyExprError(f"fleet name {fleet!r} must be printable and not start with '@'")
    return fleet


def _check_agent(agent: int) -> int:
    if isinstance(agent, bool) or not isinstance(agent, int) or not 1 <= agent <= MAX_AGENTS:
        raise KeyExprError(f"agent id must be an int in 1..{MAX_AGENTS}, found {agent!r}")
    return agent


def agent_sender(agent: int) -> str:
    """Sender name of agent ``i``: ``"agent-<i>"``."""
    return f"agent-{_check_agent(agent)}"


def sender_agent(sender: str) -> int | None:
    """Agent id of an ``"agent-<i>"`` sender name; None for other names."""
    match = _AGENT_SENDER.match(sender)
    if match is None:
        return None
    agent = int(match.group(1))
    return agent if agent <= MAX_AGENTS else None


def validate_sender(sender: str) -> str:
    """Return ``sender`` if it is ``agent-<i>`` or a service name, else raise KeyExprError."""
    if sender in SERVICE_SENDERS or sender_agent(sender) is not None:
        return sender
    raise KeyExprError(
        f"sender {sender!r} is neither 'agent-<i>' (1..{MAX_AGENTS}) nor one of {SERVICE_SENDERS}"
    )


def group_name(ids: tuple[int, ...]) -> str:
    """The name of a process hosting agents ``ids`` (its log, its bus user): ``agent-3``
    (one agent: its sender), ``agents-1-3`` (a range), ``agents-1,4``."""
    if len(ids) == 1:
        return f"agent-{ids[0]}"
    if list(ids) == list(range(ids[0], ids[0] + len(ids))):
        return f"agents-{ids[0]}-{ids[-1]}"
    return "agents-" + ",".join(map(str, ids))


def agent_key(fleet: str, agent: int, topic: str) -> str:
    """``shapeform/<fleet>/agent/<i>/<topic>`` for a topic of :data:`AGENT_TOPICS`."""
    if topic not in AGENT_TOPICS:
        raise KeyExprError(f"agent topic {topic!r} unknown; expected one of {list(AGENT_TOPICS)}")
    return f"{PREFIX}/{validate_fleet(fleet)}/agent/{_check_agent(agent)}/{topic}"


def state_key(fleet: str, agent: int) -> str:
    return agent_key(fleet, agent, "state")


def cmd_key(fleet: str, agent: int) -> str:
    return agent_key(fleet, agent, "cmd")


def bearing_key(fleet: str, agent: int) -> str:
    return agent_key(fleet, agent, "bearing")


def consensus_key(fleet: str, agent: int) -> str:
    """``shapeform/<fleet>/agent/<i>/consensus``: agent i's Consensus rounds (issue 17)."""
    return agent_key(fleet, agent, "consensus")


def agent_snapshot_key(fleet: str, agent: int | None = None) -> str:
    """``shapeform/<fleet>/agent/<i>/snapshot`` (``*`` for every agent when ``agent`` is None):
    an agent's queryable in consensus mode (not a data key; replies as the coordinator's)."""
    who = "*" if agent is None else str(_check_agent(agent))
    return f"{PREFIX}/{validate_fleet(fleet)}/agent/{who}/snapshot"


def snapshot_agent(key: str) -> int | None:
    """The agent id of an ``agent/<i>/snapshot`` key (a reply's key), or None."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "agent" or parts[4] != "snapshot":
        return None
    if _AGENT_ID.match(parts[3]) is None or int(parts[3]) > MAX_AGENTS:
        return None
    return int(parts[3])


def vehicle_key(fleet: str, agent: int) -> str:
    return agent_key(fleet, agent, "vehicle")


def agent_status_key(fleet: str, agent: int) -> str:
    return agent_key(fleet, agent, "status")


def _service_key(fleet: str, role: str, topic: str) -> str:
    return f"{PREFIX}/{validate_fleet(fleet)}/{role}/{topic}"


def gains_key(fleet: str) -> str:
    return _service_key(fleet, "coordinator", "gains")


def coordinator_status_key(fleet: str) -> str:
    return _service_key(fleet, "coordinator", "status")


def estimate_key(fleet: str) -> str:
    return _service_key(fleet, "localizer", "estimate")


def localizer_status_key(fleet: str) -> str:
    return _service_key(fleet, "localizer", "status")


def bridge_status_key(fleet: str) -> str:
    return _service_key(fleet, "bridge", "status")


def setpoint_key(fleet: str, agent: int) -> str:
    """``shapeform/<fleet>/bridge/<i>/setpoint``."""
    return f"{PREFIX}/{validate_fleet(fleet)}/bridge/{_check_agent(agent)}/setpoint"


def flight_key(fleet: str, agent: int) -> str:
    """``shapeform/<fleet>/bridge/<i>/flight``: agent i's vehicle as a flyer (FlightStatus)."""
    return f"{PREFIX}/{validate_fleet(fleet)}/bridge/{_check_agent(agent)}/flight"


def all_flights_wildcard(fleet: str) -> str:
    """``shapeform/<fleet>/bridge/*/flight``: every vehicle's FlightStatus."""
    return f"{PREFIX}/{validate_fleet(fleet)}/bridge/*/flight"


def alive_key(fleet: str, sender: str) -> str:
    """Liveliness token key of a process: ``shapeform/<fleet>/alive/<sender>``."""
    return f"{PREFIX}/{validate_fleet(fleet)}/alive/{validate_sender(sender)}"


def snapshot_key(fleet: str) -> str:
    """``shapeform/<fleet>/coordinator/snapshot``: the coordinator's queryable (not a data key).

    Only the coordinator may declare it and reply (see ``runtime.security``).
    """
    return _service_key(fleet, "coordinator", "snapshot")


def alive_wildcard(fleet: str) -> str:
    """``shapeform/<fleet>/alive/*``: every liveliness token of the fleet."""
    return f"{PREFIX}/{validate_fleet(fleet)}/alive/*"


def fleet_wildcard(fleet: str) -> str:
    """``shapeform/<fleet>/**``: everything the fleet publishes (the recorder's subscription)."""
    return f"{PREFIX}/{validate_fleet(fleet)}/**"


def all_agents_wildcard(fleet: str, topic: str) -> str:
    """``shapeform/<fleet>/agent/*/<topic>``, e.g. every state for the coordinator."""
    if topic not in AGENT_TOPICS:
        raise KeyExprError(f"agent topic {topic!r} unknown; expected one of {list(AGENT_TOPICS)}")
    return f"{PREFIX}/{validate_fleet(fleet)}/agent/*/{topic}"


def _parse_agent_id(text: str, key: str) -> int:
    if _AGENT_ID.match(text) is None or int(text) > MAX_AGENTS:
        raise KeyExprError(f"key {key!r}: agent id {text!r} is not an integer in 1..{MAX_AGENTS}")
    return int(text)


def parse_key(key: str) -> KeyInfo:
    """Parse a data key into a :class:`KeyInfo`; raise KeyExprError for anything else.

    Liveliness keys (``alive/<sender>``) are not data keys: use :func:`parse_alive_key`.
    """
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != PREFIX:
        raise KeyExprError(f"key {key!r} is not of the form '{PREFIX}/<fleet>/<role>/...'")
    fleet, role, rest = parts[1], parts[2], parts[3:]
    validate_fleet(fleet)
    if role == "agent" and len(rest) == 2 and rest[1] in AGENT_TOPICS:
        agent = _parse_agent_id(rest[0], key)
        topic = rest[1]
        sender = "bridge" if topic == "vehicle" else f"agent-{agent}"
        return KeyInfo(fleet, role, agent, topic, AGENT_TOPICS[topic], sender)
    if role == "bridge" and len(rest) == 2 and rest[1] in BRIDGE_TOPICS:
        agent = _parse_agent_id(rest[0], key)
        return KeyInfo(fleet, role, agent, rest[1], BRIDGE_TOPICS[rest[1]], "bridge")
    if len(rest) == 1 and (role, rest[0]) in _SERVICE_TOPICS:
        return KeyInfo(fleet, role, None, rest[0], _SERVICE_TOPICS[(role, rest[0])], role)
    raise KeyExprError(f"key {key!r} is not a shapeform data key (see protocols.keys)")


def try_parse_key(key: str) -> KeyInfo | None:
    """:func:`parse_key`, returning None instead of raising."""
    try:
        return parse_key(key)
    except KeyExprError:
        return None


def parse_alive_key(key: str) -> tuple[str, str]:
    """``shapeform/<fleet>/alive/<sender>`` -> ``(fleet, sender)``; raise KeyExprError otherwise."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != PREFIX or parts[2] != "alive":
        raise KeyExprError(f"key {key!r} is not of the form '{PREFIX}/<fleet>/alive/<sender>'")
    return validate_fleet(parts[1]), validate_sender(parts[3])
