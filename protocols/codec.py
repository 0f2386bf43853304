"""Encode, stamp, and decode-and-validate every payload on the bus (DESIGN.md §2).

``Inbox.decode(key, payload)`` is the one place a received payload becomes a message.
It never raises: a payload it refuses is dropped, counted by reason (``counts()``) and
logged at most once per reason per ``log_interval_s``.
"""

from __future__ import annotations

import json
import logging
import math
import re
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Final, NamedTuple, TypedDict, TypeVar, final

import msgspec
from shapeform.protocols.errors import MessageError
from shapeform.protocols.keys import try_parse_key, validate_fleet, validate_sender
from shapeform.protocols.messages import MESSAGE_TYPES, Message

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "REJECT_REASONS",
    "HeaderFields",
    "Stamper",
    "Inbox",
    "encode",
    "decode_message",
    "new_boot_id",
]

M = TypeVar("M", bound=Message)

#: Payloads above this size are rejected before parsing ("too-large").
MAX_PAYLOAD_BYTES: Final = 1 << 20
#: Every reason ``Inbox`` counts a reject under.
REJECT_REASONS: Final = (
    "too-large",  # payload over MAX_PAYLOAD_BYTES
    "unknown-key",  # not a shapeform data key (protocols.keys)
    "foreign-fleet",  # a data key of another fleet
    "unknown-agent",  # agent id above the scenario's agent count
    "not-json",  # not parseable as JSON at all
    "non-finite",  # NaN / Infinity literal, or a number that overflows to inf
    "schema",  # wrong type, missing or unknown field, out-of-range value, broken invariant
    "foreign-scenario",  # header.scenario differs from this process's scenario hash
    "forged-sender",  # header.sender is not the one allowed on this key
    "agent-mismatch",  # body.agent differs from the <i> in the key
    "old-boot",  # a boot id this key already moved on from
    "old-tick",  # tick lower than the last accepted tick of this (key, boot)
    "duplicate-seq",  # seq not above the last accepted seq of this (key, boot)
    "internal",  # an unexpected error while checking (a bug; still never raised)
)
_HEX: Final = re.compile(r"^[0-9a-f]{1,128}$")
_OLD_BOOTS_KEPT: Final = 16
#: Keys an Inbox keeps parsed (a process hears a few hundred; beyond, it parses each time).
_ROUTES_KEPT: Final = 4096

_ENCODER: Final = msgspec.json.Encoder()
_DECODERS: Final[dict[type[Message], msgspec.json.Decoder[Any]]] = {
    t: msgspec.json.Decoder(t) for t in MESSAGE_TYPES
}
_log = logging.getLogger(__name__)


def new_boot_id() -> int:
    """A random boot id in [0, 2**53) (exact in JSON numbers everywhere)."""
    return secrets.randbits(53)


def encode(msg: Message, *, validate: bool = True) -> bytes:
    """JSON bytes of ``msg``; with ``validate`` also check that receivers will accept it.

    Raises MessageError when the message would be rejected as "schema" (for example an
    out-of-range value), so a sender bug is loud at the sender.
    """
    if type(msg) not in _DECODERS:
        raise MessageError(f"{type(msg).__name__} is not a shapeform wire type")
    data = _ENCODER.encode(msg)
    if validate:
        try:
            _DECODERS[type(msg)].decode(data)
        except msgspec.ValidationError as exc:
            raise MessageError(f"{type(msg).__name__} would be rejected: {exc}") from None
    return data


def decode_message(msg_type: type[M], payload: bytes) -> M:
    """Strictly decode one payload as ``msg_type`` (no key/sender/freshness checks).

    For readers of recorded data (replay, analysis). Raises MessageError.
    """
    decoder = _DECODERS.get(msg_type)
    if decoder is None:
        raise MessageError(f"{msg_type!r} is not a shapeform wire type")
    try:
        msg: M = decoder.decode(payload)
    except msgspec.DecodeError as exc:
        raise MessageError(f"payload is not a valid {msg_type.__name__}: {exc}") from None
    return msg


class HeaderFields(TypedDict):
    """The common header as keyword arguments: ``State(**stamper.next(k, key=...), ...)``."""

    sender: str
    tick: int
    t_ns: int
    seq: int
    boot: int
    scenario: str


class Stamper:
    """Builds headers for one sending process: sequence numbers per key, one boot id.

    ``clock_ns`` is injected (default ``time.time_ns``) so replays and tests are exact.
    Thread-safe.
    """

    def __init__(
        self,
        sender: str,
        scenario: str,
        *,
        boot: int | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.sender = validate_sender(sender)
        if _HEX.match(scenario) is None:
            raise MessageError(
                f"scenario hash must be 1-128 lowercase hex digits, found {scenario!r}"
            )
        self.scenario = scenario
        self.boot = new_boot_id() if boot is None else int(boot)
        if not 0 <= self.boot < 2**53:
            raise MessageError(f"boot id must be in [0, 2**53), found {self.boot}")
        self._clock_ns = clock_ns
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()

    def next(self, tick: int, *, key: str) -> HeaderFields:
        """Header for the next message on ``key`` at ``tick`` (seq 0, 1, 2, ... per key)."""
        if isinstance(tick, bool) or not isinstance(tick, int) or tick < 0:
            raise MessageError(f"tick must be an int >= 0, found {tick!r}")
        with self._lock:
            seq = self._seq.get(key, 0)
            self._seq[key] = seq + 1
        return HeaderFields(
            sender=self.sender,
            tick=tick,
            t_ns=int(self._clock_ns()),
            seq=seq,
            boot=self.boot,
            scenario=self.scenario,
        )

    def make(self, msg_type: type[M], *, key: str, tick: int, **fields: Any) -> M:
        """Build a ``msg_type`` with the next header for ``key``; raises MessageError."""
        try:
            return msg_type(**self.next(tick, key=key), **fields)
        except TypeError as exc:
            raise MessageError(f"{msg_type.__name__}: {exc}") from None


def _contains_non_finite(payload: bytes) -> bool | None:
    """True/False if Python's lenient JSON parser reads ``payload`` with/without NaN/Inf.

    None when even Python's parser cannot read it. Only used on the reject path.
    """
    found = False

    def constant(_name: str) -> float:
        nonlocal found
        found = True
        return 0.0

    try:
        stack: list[Any] = [json.loads(payload, parse_constant=constant)]
    except Exception:  # anything unparseable is "not JSON"
        return None
    while stack and not found:
        item = stack.pop()
        if isinstance(item, float):
            found = not math.isfinite(item)
        elif isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return found


@final  # never subclassed: ``type(route) is not _Route`` tells it from a refusal
class _Route(NamedTuple):
    """A data key's decoder, the one sender allowed on it, its agent id (or None)."""

    decoder: msgspec.json.Decoder[Any]
    sender: str
    agent: int | None


class _Track:
    __slots__ = ("boot", "tick", "seq", "old_boots")

    def __init__(self, boot: int, tick: int, seq: int) -> None:
        self.boot, self.tick, self.seq = boot, tick, seq
        self.old_boots: deque[int] = deque(maxlen=_OLD_BOOTS_KEPT)


class Inbox:
    """Decode-and-validate for one receiving process (thread-safe; never raises).

    ``fleet`` and ``scenario_hash`` are this process's; ``n_agents`` (optional) also
    refuses agent ids above it; ``check_order=False`` skips the freshness checks
    (a recorder that wants every valid message).
    """

    def __init__(
        self,
        fleet: str,
        scenario_hash: str,
        *,
        n_agents: int | None = None,
        check_order: bool = True,
        log_interval_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
        logger: logging.Logger | None = None,
    ) -> None:
        self.fleet = validate_fleet(fleet)
        if _HEX.match(scenario_hash) is None:
            raise MessageError(
                f"scenario hash must be 1-128 lowercase hex digits, found {scenario_hash!r}"
            )
        self.scenario_hash = scenario_hash
        self.n_agents = n_agents
        self.check_order = check_order
        self._log_interval = log_interval_s
        self._clock = clock
        self._logger = logger or _log
        self._lock = threading.Lock()
        self._rejects: dict[str, int] = {}
        self._accepted = 0
        self._tracks: dict[str, _Track] = {}
        self._routes: dict[str, _Route | tuple[str, str]] = {}
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def counts(self) -> dict[str, int]:
        """Rejects so far, by reason (only reasons that occurred)."""
        with self._lock:
            return dict(self._rejects)

    @property
    def accepted(self) -> int:
        """Messages accepted so far."""
        return self._accepted

    def note(self, reason: str, *, key: str, detail: str = "") -> None:
        """Count a reject (also usable by callers for their own drop reasons) and log it."""
        now = self._clock()
        with self._lock:
            self._rejects[reason] = self._rejects.get(reason, 0) + 1
            last = self._last_log.get(reason)
            if last is not None and now - last < self._log_interval:
                self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
                return
            self._last_log[reason] = now
            suppressed = self._suppressed.pop(reason, 0)
        more = f" ({suppressed} more since the last report)" if suppressed else ""
        self._logger.warning(
            "dropped message on %r: %s%s%s",
            key[:200],
            reason,
            f" ({detail[:200]})" if detail else "",
            more,
        )

    def decode(self, key: str, payload: bytes) -> Message | None:
        """The validated message, or None (then counted under one of REJECT_REASONS).

        ``key`` may be a ``zenoh.KeyExpr`` and ``payload`` a ``zenoh.ZBytes``.
        """
        try:
            return self._decode(key if type(key) is str else str(key), payload)
        except Exception as exc:  # nothing received may raise out of here
            self.note("internal", key=str(key), detail=repr(exc))
            return None

    def _route(self, key: str) -> _Route | tuple[str, str]:
        """Where ``key`` leads: its decoder, sender and agent, or ``(reason, detail)`` of the
        reject. A pure function of the key (and this inbox's fleet and agent count), so
        :meth:`_decode` keeps it per key string instead of parsing every message's key."""
        info = try_parse_key(key)
        if info is None:
            return ("unknown-key", "")
        if info.fleet != self.fleet:
            return ("foreign-fleet", f"fleet {info.fleet!r}")
        if self.n_agents is not None and info.agent is not None and info.agent > self.n_agents:
            return ("unknown-agent", f"scenario has {self.n_agents} agents")
        return _Route(_DECODERS[info.msg_type], info.sender, info.agent)

    def _decode(self, key: str, payload: Any) -> Message | None:
        if type(payload) is not bytes:  # a zenoh callback hands over bytes: no other test
            if isinstance(payload, str):
                payload = payload.encode("utf-8", errors="surrogatepass")
            elif not isinstance(payload, bytes | bytearray | memoryview):
                to_bytes = getattr(payload, "to_bytes", None)  # zenoh.ZBytes (not int.to_bytes)
                if isinstance(payload, int) or not callable(to_bytes):
                    self.note("not-json", key=key, detail=f"payload is a {type(payload).__name__}")
                    return None
                payload = to_bytes()
        if len(payload) > MAX_PAYLOAD_BYTES:
            self.note("too-large", key=key, detail=f"{len(payload)} bytes")
            return None
        route = self._routes.get(key)
        if route is None:
            route = self._route(key)
            if len(self._routes) < _ROUTES_KEPT:  # bounded: keys come from the network
                self._routes[key] = route
        if type(route) is not _Route:
            reason, detail = route
            self.note(reason, key=key, detail=detail)
            return None
        try:
            msg: Message = route.decoder.decode(payload)
        except msgspec.DecodeError as exc:
            non_finite = _contains_non_finite(bytes(payload))
            if non_finite:
                self.note("non-finite", key=key)
            elif non_finite is None or not isinstance(exc, msgspec.ValidationError):
                self.note("not-json", key=key, detail=str(exc))
            else:
                self.note("schema", key=key, detail=str(exc))
            return None
        # the checks after the schema (inline: this runs for every message received)
        sender, agent = route.sender, route.agent
        if msg.scenario != self.scenario_hash:
            self.note("foreign-scenario", key=key, detail=f"scenario {msg.scenario[:16]}")
            return None
        if msg.sender != sender:
            self.note(
                "forged-sender", key=key, detail=f"sender {msg.sender!r}, expected {sender!r}"
            )
            return None
        if agent is not None and getattr(msg, "agent", agent) != agent:
            self.note("agent-mismatch", key=key, detail=f"agent {getattr(msg, 'agent', None)}")
            return None
        if self.check_order:
            why = self._order(key, msg)
            if why is not None:
                self.note(why, key=key, detail=f"tick {msg.tick} seq {msg.seq} boot {msg.boot}")
                return None
            return msg
        with self._lock:
            self._accepted += 1
        return msg

    def _order(self, key: str, msg: Message) -> str | None:
        """Why ``msg`` is out of order on ``key``, or None: then it is counted accepted
        (under the same lock hold)."""
        with self._lock:
            track = self._tracks.get(key)
            if track is None:
                self._tracks[key] = _Track(msg.boot, msg.tick, msg.seq)
            elif msg.boot != track.boot:
                if msg.boot in track.old_boots:
                    return "old-boot"
                track.old_boots.append(track.boot)
                track.boot, track.tick, track.seq = msg.boot, msg.tick, msg.seq
            elif msg.tick < track.tick:
                return "old-tick"
            elif msg.seq <= track.seq:
                return "duplicate-seq"
            else:
                track.tick, track.seq = msg.tick, msg.seq
            self._accepted += 1
            return None
