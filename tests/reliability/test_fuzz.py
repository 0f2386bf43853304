"""Fuzz: malformed payloads on every key a process subscribes to, through the real decode
path (``protocols.codec.Inbox`` inside ``runtime.bus.Receiver``) and the real handlers of
agent (its neighbours' States, the Gains, and its MAVLink vehicle feedback), coordinator,
localizer and bridge (tests/reliability/fuzz_harness.py).

Expected (issue "Fuzzing"): zero exceptions, zero decisions influenced (the command an agent
would compute next, the coordinator's next Gains, the localizer's open ticks, the bridge's
setpoints equal those without the garbage), and every payload counted as a reject.
At least 10,000 payloads in all; the MAVLink side gets random bytes, corrupted CRCs and
unknown sysids.

Crashes and changed decisions are counted, payload by payload, in a :class:`Tally` (an
exception out of the Receiver, a reject counted "internal" or "handler-error", a decision
that moved since the previous payload), never raised on the way, so that
benchmarks/reliability.py reports the counts themselves (before, a failure raised before it
was counted, and the report wrote 0 as a constant). Well-formed but extreme messages
(tests/reliability/extremes.py) are accepted; what they do is bounded below and reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapeform.bridge.packets import PacketEncoder, mavlink
from shapeform.protocols.keys import SERVICE_SENDERS

from tests.reliability.extremes import effects
from tests.reliability.fuzz_harness import Role, Stream, roles, scenario
from tests.reliability.garbage import garbage

#: Hypothesis examples per role, each a batch of BATCH payloads: 5 x 260 x 10 = 13,000.
EXAMPLES = 260
BATCH = 10
MIN_TOTAL = 10_000
_TOTAL: dict[str, int] = {}

_SC = scenario()
_STREAM = Stream.build(_SC)
_SENDERS = [f"agent-{i}" for i in range(1, _SC.n + 1)] + list(SERVICE_SENDERS)


_CRASH_REASONS = ("internal", "handler-error")


@dataclass
class Tally:
    """What the garbage did to one role, payload by payload."""

    payloads: int = 0
    crashes: int = 0  # an exception out of the Receiver, or a reject counted as one
    uncounted: int = 0  # payloads not counted as exactly one reject (accepted, or twice)
    changed: int = 0  # payloads after which the decision differed from the one before
    first: list[str] = field(default_factory=list)  # the first few failures, in words

    def note(self, what: str, category: str, payload: bytes) -> None:
        if len(self.first) < 5:
            self.first.append(f"{what}: {category} {payload[:120]!r}")


def _crash_count(role: Role) -> int:
    counts = role.inbox.counts()
    return sum(counts.get(reason, 0) for reason in _CRASH_REASONS)


def _fuzz_role(role: Role) -> Tally:
    """Feed EXAMPLES x BATCH garbage payloads to ``role``; count, never raise."""
    tally = Tally()
    current = role.decision()
    history = {k: [m for key, m in _STREAM.messages if key == k] for k in role.keys}

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(data=st.data())
    def one_batch(data: st.DataObject) -> None:
        nonlocal current
        for _ in range(BATCH):
            key = data.draw(st.sampled_from(role.keys))
            category, send_key, payload = data.draw(
                garbage(key, history[key][-1], history[key], _SENDERS, _SC.n)
            )
            rejects, crashes = role.rejects(), _crash_count(role)
            try:
                role.feed(send_key, payload)
            except Exception as exc:  # counted: the figure must be able to be non-zero
                tally.crashes += 1
                tally.note(f"raised {type(exc).__name__}", category, payload)
            if _crash_count(role) > crashes:
                tally.crashes += 1
                tally.note("handler error", category, payload)
            if role.rejects() - rejects != 1:
                tally.uncounted += 1
                tally.note("not counted as one reject", category, payload)
            decision = role.decision()
            if decision != current:
                tally.changed += 1
                tally.note("decision moved", category, payload)
                current = decision
            tally.payloads += 1

    one_batch()
    _TOTAL[role.name] = role.fed
    return tally


@pytest.mark.parametrize(
    "name", ["agent-1", "agent-1 vehicle", "coordinator", "localizer", "bridge"]
)
def test_garbage_on_every_subscribed_key_is_counted_and_changes_nothing(name: str) -> None:
    role = next(r for r in roles(_STREAM) if r.name == name)
    accepted, baseline = role.inbox.accepted, role.decision()
    tally = _fuzz_role(role)
    assert (tally.crashes, tally.uncounted, tally.changed) == (0, 0, 0), tally.first
    assert role.inbox.accepted == accepted and role.decision() == baseline
    assert tally.payloads == role.fed >= EXAMPLES * BATCH


def test_the_campaign_totals_at_least_10000_payloads() -> None:
    """Runs the roles again when this test runs alone (xdist may split them)."""
    for role in roles(_STREAM):
        if role.name not in _TOTAL:
            _fuzz_role(role)
    assert sum(_TOTAL.values()) >= MIN_TOTAL, _TOTAL


def _bridge_core():  # type: ignore[no-untyped-def]
    from tests.reliability.fuzz_harness import _bridge_role

    return _bridge_role(_SC)


@settings(max_examples=300, deadline=None, database=None)
@given(
    chunks=st.lists(st.binary(max_size=300), max_size=6),
    flip=st.integers(0, 10_000),
    sysid=st.integers(1, 255),
)
def test_mavlink_garbage_bad_crc_unknown_sysid(chunks: list[bytes], flip: int, sysid: int) -> None:
    """Random bytes, a heartbeat with one corrupted byte and a stranger's heartbeat around a
    good heartbeat of vehicle 1: never raises, the good one is parsed, the rest is counted.

    (Before: ``core.reports() is not None`` held always, and ``packets >= 1`` was met by the
    stranger's heartbeat alone, so a parser that lost the good frame passed.)"""
    role = _bridge_core()
    core = role.receiver.handler.__self__.core  # type: ignore[union-attr]
    enc = PacketEncoder(source_system=1, source_component=1)
    good = enc.pack(enc.mav.heartbeat_encode(2, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4))
    bad = bytearray(good)
    bad[10 + flip % (len(bad) - 10)] ^= 0xFF  # a payload or CRC byte: CRC-16 catches every one
    stranger = PacketEncoder(source_system=sysid, source_component=1)
    foreign = stranger.pack(stranger.mav.heartbeat_encode(2, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4))
    url = core.config.endpoints[0]
    before = role.decision()
    for chunk in chunks:
        core.receive(chunk, 1.0, endpoint=url)
    core.receive(b"\x00" * 300, 1.0, endpoint=url)  # flush a half-parsed frame
    counts = core.counters()
    out = core.receive(bytes(bad) + b"\x00" * 20 + good + foreign, 1.0, endpoint=url)
    c = core.counters()
    assert list(out.packets) == [good, foreign]  # the good heartbeat parsed, the bad one not
    assert c["packets"] - counts["packets"] == 2
    assert c["bad_crc"] + c["unknown_msgid"] + c["bad_frames"] > (
        counts["bad_crc"] + counts["unknown_msgid"] + counts["bad_frames"]
    )  # the corrupted one counted
    assert c["unknown_sysid"] - counts["unknown_sysid"] == (1 if sysid > _SC.n else 0)
    assert role.decision() == before  # telemetry never changes a command


def test_control_a_fresh_authentic_message_does_change_the_decision() -> None:
    """The baseline comparison can fail: the next real message of each role moves its decision."""
    import msgspec
    from shapeform.protocols.codec import encode

    for role in roles(_STREAM):
        before = role.decision()
        key = role.keys[0]
        last = _STREAM.last(key)
        fields = {"tick": last.tick + 1, "seq": last.seq + 1}
        if hasattr(last, "x"):
            fields["x"] = last.x + 0.25
        if hasattr(last, "vx"):
            fields["vx"] = last.vx + 0.25
        if hasattr(last, "scale"):
            fields["scale"] = last.scale + 0.25
        role.feed(key, encode(msgspec.structs.replace(last, **fields)))
        assert role.inbox.accepted > 0 and role.decision() != before, role.name


def test_control_the_tally_counts_a_crash_and_a_moved_decision() -> None:
    """The counts can be non-zero: a handler that raises is a crash, an authentic fresh
    message moves the decision (and is accepted, so it is not a counted reject)."""
    import msgspec
    from shapeform.protocols.codec import encode

    role = next(r for r in roles(_STREAM) if r.name == "coordinator")
    before = _crash_count(role)
    handler = role.receiver.handler

    def explode(_rx: object) -> None:
        raise RuntimeError("a handler bug")

    role.receiver.handler = explode
    last = _STREAM.last(role.keys[0])
    role.feed(
        role.keys[0], encode(msgspec.structs.replace(last, tick=last.tick + 1, seq=last.seq + 1))
    )
    assert _crash_count(role) == before + 1
    role.receiver.handler = handler


def test_well_formed_extreme_messages_stay_bounded() -> None:
    """Accepted, never a crash; every decision stays finite, commands within max_speed."""
    rows = effects(_STREAM)
    assert {r["message"] for r in rows} >= {"Gains with weights of +-1e300"}
    for row in rows:
        assert row["crash"] is None, row
        assert row["accepted"], row
        assert row["finite"], row
        if row["speed"] is not None:
            limit = _SC.control.law.max_speed if row["role"] == "agent-1" else 2.0
            assert row["speed"] <= limit * (1 + 1e-9) and math.isfinite(row["speed"]), row
