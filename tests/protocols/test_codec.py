"""Inbox.decode: every reject reason counted, never raised; freshness per (key, boot)."""

from __future__ import annotations

import logging

import msgspec
import pytest
import zenoh
from shapeform.protocols import keys
from shapeform.protocols.codec import (
    MAX_PAYLOAD_BYTES,
    REJECT_REASONS,
    HeaderFields,
    Inbox,
    Stamper,
    encode,
)
from shapeform.protocols.errors import MessageError
from shapeform.protocols.messages import Gains, Message, State

from tests.protocols.samples import FLEET, SCENARIO, sample_for, samples

STATE_KEY = keys.state_key(FLEET, 2)


def state_bytes(**overrides: object) -> bytes:
    _, msg = sample_for(State)
    return encode(msgspec.structs.replace(msg, **overrides), validate=False)


def test_accepts_every_sample() -> None:
    inbox = Inbox(FLEET, SCENARIO, n_agents=4)
    for key, msg in samples():
        assert inbox.decode(key, encode(msg)) == msg
    assert inbox.counts() == {}
    assert inbox.accepted == len(samples())


GOOD = state_bytes()
REJECTS = [
    ("garbage", STATE_KEY, b"\x00\xffgarbage", "not-json"),
    ("empty", STATE_KEY, b"", "not-json"),
    ("truncated", STATE_KEY, GOOD[: len(GOOD) // 2], "not-json"),
    ("trailing", STATE_KEY, GOOD + b"}", "not-json"),
    ("array", STATE_KEY, b"[1, 2]", "schema"),
    ("wrong-type", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":"1.0"'), "schema"),
    ("bool-as-float", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":true'), "schema"),
    ("missing-field", STATE_KEY, GOOD.replace(b'"x":1.0,', b""), "schema"),
    ("unknown-field", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":1.0,"z":0'), "schema"),
    ("absurd-position", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":1e10'), "schema"),
    ("negative-tick", STATE_KEY, GOOD.replace(b'"tick":0', b'"tick":-1'), "schema"),
    ("nan-literal", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":NaN'), "non-finite"),
    ("infinity-literal", STATE_KEY, GOOD.replace(b'"y":-2.5', b'"y":-Infinity'), "non-finite"),
    ("overflow", STATE_KEY, GOOD.replace(b'"x":1.0', b'"x":1e999'), "non-finite"),
    ("foreign-hash", STATE_KEY, state_bytes(scenario="ffff"), "foreign-scenario"),
    ("forged-sender", STATE_KEY, state_bytes(sender="agent-3"), "forged-sender"),
    ("coordinator-as-agent", STATE_KEY, state_bytes(sender="coordinator"), "forged-sender"),
    ("agent-mismatch", STATE_KEY, state_bytes(agent=3), "agent-mismatch"),
    ("unknown-key", f"shapeform/{FLEET}/agent/2/nope", GOOD, "unknown-key"),
    ("foreign-fleet", keys.state_key("other", 2), GOOD, "foreign-fleet"),
    (
        "unknown-agent",
        keys.state_key(FLEET, 9),
        state_bytes(agent=9, sender="agent-9"),
        "unknown-agent",
    ),
    ("too-large", STATE_KEY, b" " * (MAX_PAYLOAD_BYTES + 1), "too-large"),
    ("state-on-gains-key", keys.gains_key(FLEET), GOOD, "schema"),
    ("invariant", STATE_KEY, GOOD.replace(b'"hold":false', b'"hold":true'), "schema"),
]


@pytest.mark.parametrize(
    ("payload_key", "payload", "reason"), [r[1:] for r in REJECTS], ids=[r[0] for r in REJECTS]
)
def test_rejects(payload_key: str, payload: bytes, reason: str) -> None:
    assert reason in REJECT_REASONS
    inbox = Inbox(FLEET, SCENARIO, n_agents=4)
    assert inbox.decode(payload_key, payload) is None
    assert inbox.counts() == {reason: 1}
    assert inbox.accepted == 0


def stamped(stamper: Stamper, tick: int) -> bytes:
    return encode(
        stamper.make(
            State, key=STATE_KEY, tick=tick, agent=2, x=0.0, y=0.0, vx=0.0, vy=0.0, hold=False
        )
    )


def test_freshness_per_key_and_boot() -> None:
    inbox = Inbox(FLEET, SCENARIO)
    first = Stamper("agent-2", SCENARIO, boot=1)
    m0, m1, m2 = stamped(first, 0), stamped(first, 5), stamped(first, 3)
    assert inbox.decode(STATE_KEY, m0) is not None
    assert inbox.decode(STATE_KEY, m0) is None  # duplicate seq
    assert inbox.decode(STATE_KEY, m1) is not None
    assert inbox.decode(STATE_KEY, m2) is None  # tick 3 after tick 5
    assert inbox.counts() == {"duplicate-seq": 1, "old-tick": 1}
    same_tick = stamped(first, 5)  # same tick, higher seq: accepted
    assert inbox.decode(STATE_KEY, same_tick) is not None
    # a restarted process: new boot, seq and tick restart at 0 and are accepted
    restarted = Stamper("agent-2", SCENARIO, boot=2)
    assert inbox.decode(STATE_KEY, stamped(restarted, 0)) is not None
    # a late message of the old boot is refused
    assert inbox.decode(STATE_KEY, stamped(first, 9)) is None
    assert inbox.counts()["old-boot"] == 1
    # tracking is per key: the same seq on another key is fine
    _, gains = sample_for(Gains)
    assert inbox.decode(keys.gains_key(FLEET), encode(gains)) is not None


def test_check_order_off_accepts_replays() -> None:
    inbox = Inbox(FLEET, SCENARIO, check_order=False)
    assert inbox.decode(STATE_KEY, GOOD) is not None
    assert inbox.decode(STATE_KEY, GOOD) is not None


def test_logging_is_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    inbox = Inbox(FLEET, SCENARIO, clock=lambda: now[0], log_interval_s=5.0)
    with caplog.at_level(logging.WARNING, logger="shapeform.protocols.codec"):
        for _ in range(100):
            inbox.decode(STATE_KEY, b"junk")
        inbox.decode(STATE_KEY, state_bytes(scenario="ffff"))
        now[0] = 6.0
        inbox.decode(STATE_KEY, b"junk")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3
    assert "not-json" in lines[0] and "foreign-scenario" in lines[1]
    assert "99 more since the last report" in lines[2]
    assert inbox.counts() == {"not-json": 101, "foreign-scenario": 1}


@pytest.mark.parametrize("payload", [None, 12, "text", object(), 2**70])
def test_odd_payload_objects_never_raise(payload: object) -> None:
    inbox = Inbox(FLEET, SCENARIO)
    assert inbox.decode(STATE_KEY, payload) is None  # type: ignore[arg-type]
    assert inbox.counts() == {"not-json": 1}


def test_zenoh_types_accepted() -> None:
    inbox = Inbox(FLEET, SCENARIO)
    msg = inbox.decode(zenoh.KeyExpr(STATE_KEY), zenoh.ZBytes(GOOD))  # type: ignore[arg-type]
    assert msg == sample_for(State)[1]


def test_stamper_sequences_per_key() -> None:
    stamper = Stamper("coordinator", SCENARIO, boot=3, clock_ns=lambda: 42)
    a0, a1 = stamper.next(0, key="a"), stamper.next(1, key="a")
    b0 = stamper.next(1, key="b")
    assert (a0["seq"], a1["seq"], b0["seq"]) == (0, 1, 0)
    assert a0 == {
        "sender": "coordinator",
        "tick": 0,
        "t_ns": 42,
        "seq": 0,
        "boot": 3,
        "scenario": SCENARIO,
    }


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sender": "mallory", "scenario": SCENARIO}, "sender 'mallory'"),
        ({"sender": "bridge", "scenario": "XYZ"}, "lowercase hex"),
        ({"sender": "bridge", "scenario": SCENARIO, "boot": -1}, "boot id"),
    ],
)
def test_stamper_validates(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Stamper(**kwargs)  # type: ignore[arg-type]


def test_stamper_rejects_bad_tick_and_fields() -> None:
    stamper = Stamper("bridge", SCENARIO)
    with pytest.raises(MessageError, match="tick must be an int >= 0"):
        stamper.next(-1, key="k")
    with pytest.raises(MessageError, match="State: Missing required argument"):
        stamper.make(State, key="k", tick=0, agent=1)


def test_inbox_validates_its_config() -> None:
    with pytest.raises(ValueError, match="fleet name"):
        Inbox("a/b", SCENARIO)
    with pytest.raises(ValueError, match="scenario hash"):
        Inbox(FLEET, "not hex")


def test_the_header_fields_are_the_message_header() -> None:
    """``codec.HeaderFields`` (the typed keyword arguments) names exactly ``Message``'s header."""
    assert tuple(HeaderFields.__annotations__) == Message.__struct_fields__
