"""Zenoh configuration and session helpers (DESIGN.md §2), zenoh used plainly.

* :class:`BusConfig` — mode, endpoints, auth, ACL; ``from_env`` / ``to_zenoh_config``.
* :func:`open_session` — a ``with`` block that always closes the session.
* :class:`Publisher` — one declared zenoh publisher per key, one encoder.
* :class:`Receiver` + :func:`subscribe` — subscriber callbacks that decode with an
  :class:`~protocols.codec.Inbox` and never raise or block.
* :func:`declare_liveliness`, :func:`watch_liveliness`, :func:`alive_senders` — presence.

Credentials and the ACL live in ``protocols.security`` (re-exported here).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import zenoh

from protocols.codec import Inbox, encode
from protocols.errors import BusConfigError, BusOpenError
from protocols.keys import alive_key, alive_wildcard, parse_alive_key
from protocols.messages import Message, schema_name
from protocols.security import (
    acl_config,
    generate_credentials,
    read_credentials,
    read_password,
    write_credentials,
)

__all__ = [
    "DEFAULT_ENDPOINT",
    "DROP_REASONS",
    "ENV_VARS",
    "MODES",
    "BusConfig",
    "open_session",
    "Publisher",
    "Received",
    "Receiver",
    "subscribe",
    "declare_liveliness",
    "watch_liveliness",
    "alive_senders",
    "acl_config",
    "generate_credentials",
    "read_credentials",
    "read_password",
    "write_credentials",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("router", "client", "peer")
#: Environment variables read by :meth:`BusConfig.from_env` (field -> variable).
ENV_VARS = {
    "mode": "SHAPEFORM_ZENOH_MODE",
    "connect": "SHAPEFORM_ZENOH_CONNECT",  # comma separated
    "listen": "SHAPEFORM_ZENOH_LISTEN",  # comma separated
    "user": "SHAPEFORM_ZENOH_USER",
    "password": "SHAPEFORM_ZENOH_PASSWORD",
    "password_file": "SHAPEFORM_ZENOH_PASSWORD_FILE",
    "multicast": "SHAPEFORM_ZENOH_MULTICAST",  # 1/0, true/false
    "config_file": "SHAPEFORM_ZENOH_CONFIG",  # a JSON5 zenoh config file, the base
    "credentials_file": "SHAPEFORM_ZENOH_CREDENTIALS",  # router: usrpwd dictionary
}
#: Reasons a :class:`Receiver` counts in its inbox besides ``codec.REJECT_REASONS``.
DROP_REASONS = ("delete", "queue-full", "handler-error")
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
_log = logging.getLogger("protocols.bus")


def _endpoints(name: str, value: Sequence[str] | str) -> tuple[str, ...]:
    items = value.split(",") if isinstance(value, str) else list(value)
    out = tuple(item.strip() for item in items if item.strip())
    for endpoint in out:
        proto, sep, address = endpoint.partition("/")
        if not sep or proto not in _PROTOCOLS or not address:
            raise BusConfigError(
                f"{name} endpoint {endpoint!r} must look like '<proto>/<address>' with proto "
                f"in {_PROTOCOLS}, e.g. {DEFAULT_ENDPOINT!r}"
            )
    return out


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """How one process joins the bus. Lists may be given as lists; they are kept as tuples.

    With ``config_file`` the JSON5 file is the base and only the fields set here override
    it (``mode`` always does). Without it: clients connect to ``DEFAULT_ENDPOINT`` and a
    router listens there unless told otherwise; multicast scouting is off.
    """

    mode: Literal["router", "client", "peer"] = "client"
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    multicast: bool | None = None  # None: off, or whatever config_file says
    user: str | None = None
    password: str | None = field(default=None, repr=False)
    credentials_file: str | None = None  # router: usrpwd dictionary (user:password lines)
    acl: Mapping[str, Any] | None = field(default=None, repr=False)  # router: access_control
    config_file: str | None = None
    tls_root_ca: str | None = None  # TLS: mapped to zenoh keys, not yet exercised in tests
    tls_certificate: str | None = None
    tls_private_key: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise BusConfigError(f"zenoh mode must be one of {MODES}, found {self.mode!r}")
        object.__setattr__(self, "listen", _endpoints("listen", self.listen))
        object.__setattr__(self, "connect", _endpoints("connect", self.connect))
        if (self.password is None) != (self.user is None):
            raise BusConfigError("zenoh user and password must be given together")
        if self.acl is not None and self.credentials_file is None and self.config_file is None:
            raise BusConfigError("an ACL needs authentication: give credentials_file too")
        if self.mode != "router" and (self.acl is not None or self.credentials_file):
            raise BusConfigError(
                f"acl and credentials_file are router options, mode is {self.mode!r}"
            )

    @classmethod
    def from_env(
        cls,
        environ: Mapping[str, str] | None = None,
        *,
        default_mode: str = "client",
        **overrides: Any,
    ) -> BusConfig:
        """Options from ``SHAPEFORM_ZENOH_*`` variables; non-None ``overrides`` win (CLI flags).

        ``password_file`` (override or variable) is read with
        :func:`~protocols.security.read_password` for ``user``.
        """
        env = os.environ if environ is None else environ
        unknown = (
            set(overrides)
            - set(ENV_VARS)
            - {"acl", "tls_root_ca", "tls_certificate", "tls_private_key"}
        )
        if unknown:
            raise BusConfigError(f"unknown bus option(s) {sorted(unknown)}")
        values: dict[str, Any] = {}
        for name, var in ENV_VARS.items():
            if overrides.get(name) is not None:
                values[name] = overrides[name]
            elif env.get(var, "").strip():
                values[name] = env[var].strip()
        for name in ("acl", "tls_root_ca", "tls_certificate", "tls_private_key"):
            if overrides.get(name) is not None:
                values[name] = overrides[name]
        values.setdefault("mode", default_mode)
        if "multicast" in values and isinstance(values["multicast"], str):
            values["multicast"] = _parse_bool(ENV_VARS["multicast"], values["multicast"])
        password_file = values.pop("password_file", None)
        if password_file is not None and overrides.get("password") is None:
            if "user" not in values:
                raise BusConfigError(
                    "a password file needs a user (--user or SHAPEFORM_ZENOH_USER)"
                )
            values["password"] = read_password(password_file, user=values["user"])
        return cls(**values)

    def effective_listen(self) -> tuple[str, ...]:
        """Endpoints the node will listen on ('' of a config file means: the file's)."""
        if self.listen or self.config_file:
            return tuple(self.listen)
        return {"router": (DEFAULT_ENDPOINT,), "peer": ("tcp/127.0.0.1:0",)}.get(self.mode, ())

    def effective_connect(self) -> tuple[str, ...]:
        """Endpoints the node will connect to."""
        if self.connect or self.config_file or self.mode != "client":
            return tuple(self.connect)
        return (DEFAULT_ENDPOINT,)

    def to_zenoh_config(self) -> zenoh.Config:
        """A ``zenoh.Config`` built with ``insert_json5`` (on top of ``config_file`` if any)."""
        try:
            return self._build()
        except (zenoh.ZError, ValueError, OSError) as exc:
            raise BusConfigError(f"invalid zenoh configuration: {exc}") from None

    def _build(self) -> zenoh.Config:
        cfg = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()

        def put(key: str, value: Any) -> None:
            cfg.insert_json5(key, json.dumps(value))

        put("mode", self.mode)
        if self.effective_listen():
            put("listen/endpoints", list(self.effective_listen()))
        if self.effective_connect():
            put("connect/endpoints", list(self.effective_connect()))
        if self.multicast is not None or not self.config_file:
            put("scouting/multicast/enabled", bool(self.multicast))
        if self.user is not None:
            put("transport/auth/usrpwd/user", self.user)
            put("transport/auth/usrpwd/password", self.password)
        if self.credentials_file:
            put("transport/auth/usrpwd/dictionary_file", str(self.credentials_file))
        if self.acl is not None:
            put("access_control", dict(self.acl))
        side = "listen" if self.mode == "router" else "connect"
        for value, key in (
            (self.tls_root_ca, "root_ca_certificate"),
            (self.tls_certificate, f"{side}_certificate"),
            (self.tls_private_key, f"{side}_private_key"),
        ):
            if value:
                put(f"transport/link/tls/{key}", str(value))
        return cfg

    def describe(self) -> str:
        """One line for logs (never the password)."""
        where = self.effective_listen() if self.mode == "router" else self.effective_connect()
        auth = f" as {self.user!r}" if self.user else ""
        return f"zenoh {self.mode} {','.join(where) or '(config file)'}{auth}"


def _parse_bool(name: str, text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise BusConfigError(f"{name} must be 1/0 or true/false, found {text!r}")


@contextmanager
def open_session(cfg: BusConfig, *, retry_s: float = 0.0) -> Iterator[zenoh.Session]:
    """``with open_session(cfg) as session:`` — retries ``zenoh.open`` for ``retry_s`` s.

    Raises BusOpenError when no session can be opened (router down, wrong or missing
    credentials: zenoh reports both the same way). The session is closed on exit.
    """
    zcfg = cfg.to_zenoh_config()
    deadline = time.monotonic() + max(0.0, retry_s)
    while True:
        try:
            session = zenoh.open(zcfg)
            break
        except zenoh.ZError as exc:
            if time.monotonic() >= deadline:
                raise BusOpenError(
                    f"cannot open a session ({cfg.describe()}): {exc}; check that the router "
                    "runs and that user/password are right"
                ) from None
            time.sleep(0.2)
            zcfg = cfg.to_zenoh_config()  # zenoh.open consumes the config
    try:
        yield session
    finally:
        session.close()


class Publisher:
    """Publishes messages: one declared zenoh publisher per key, JSON with schema name.

    ``block=True`` (default) uses congestion control BLOCK so lockstep never loses a
    message to a full queue. Use as a ``with`` block, or call :meth:`close`.
    """

    def __init__(self, session: zenoh.Session, *, block: bool = True) -> None:
        self._session = session
        self._congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._publishers: dict[str, zenoh.Publisher] = {}

    def put(self, key: str, msg: Message) -> None:
        """Encode (validated, see ``codec.encode``) and publish ``msg`` on ``key``."""
        payload = encode(msg)
        publisher = self._publishers.get(key)
        if publisher is None:
            encoding = zenoh.Encoding.APPLICATION_JSON.with_schema(schema_name(type(msg)))
            publisher = self._session.declare_publisher(
                key, encoding=encoding, congestion_control=self._congestion
            )
            self._publishers[key] = publisher
        publisher.put(payload)

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()

    def __enter__(self) -> Publisher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class Received(NamedTuple):
    """One accepted message: its key, the decoded message, the raw payload, receive time."""

    key: str
    msg: Message
    payload: bytes
    rx_ns: int  # receiver wall-clock time, ns since the Unix epoch


class Receiver:
    """A zenoh subscriber callback: decode with ``inbox``, then queue or hand over.

    Never raises and never blocks. Without ``handler`` accepted messages go to
    :attr:`queue` (bounded; when full the message is dropped and counted "queue-full").
    With ``handler`` it is called in zenoh's thread (keep it short); its exceptions are
    counted "handler-error". DELETE samples are counted "delete". All counts land in
    ``inbox.counts()``.
    """

    def __init__(
        self,
        inbox: Inbox,
        handler: Callable[[Received], None] | None = None,
        *,
        maxsize: int = 10_000,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.inbox = inbox
        self.handler = handler
        self.queue: queue.Queue[Received] = queue.Queue(maxsize=maxsize)
        self._clock_ns = clock_ns

    def __call__(self, sample: zenoh.Sample) -> None:
        key = "?"
        try:
            key = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT:
                self.inbox.note("delete", key=key)
                return
            payload = sample.payload.to_bytes()
            msg = self.inbox.decode(key, payload)
            if msg is None:
                return
            item = Received(key, msg, payload, int(self._clock_ns()))
            if self.handler is None:
                self.queue.put_nowait(item)
            else:
                self.handler(item)
        except queue.Full:
            self.inbox.note("queue-full", key=key)
        except Exception as exc:  # a callback must never raise into zenoh
            self.inbox.note("handler-error", key=key, detail=repr(exc))

    def get(self, *, timeout: float | None = None) -> Received | None:
        """Next queued message, or None after ``timeout`` s."""
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            return None


def subscribe(session: zenoh.Session, key_expr: str, receiver: Receiver) -> zenoh.Subscriber[None]:
    """Declare a callback subscriber on ``key_expr`` feeding ``receiver``."""
    return session.declare_subscriber(key_expr, receiver)


def declare_liveliness(session: zenoh.Session, fleet: str, sender: str) -> zenoh.LivelinessToken:
    """Declare the process's presence token ``shapeform/<fleet>/alive/<sender>``.

    Keep the returned token referenced (or use it as a ``with`` block) for as long as
    the process is present: zenoh withdraws a token as soon as it is garbage collected
    (checked with 1.10.2), and when its session closes.
    """
    return session.liveliness().declare_token(alive_key(fleet, sender))


def watch_liveliness(
    session: zenoh.Session,
    fleet: str,
    on_change: Callable[[str, bool], None],
    *,
    history: bool = True,
) -> zenoh.Subscriber[None]:
    """Call ``on_change(sender, alive)`` as tokens appear (True) and vanish (False).

    With ``history`` the tokens already present are reported first. ``on_change`` runs in
    zenoh's thread; its exceptions are logged, never raised.
    """

    def callback(sample: zenoh.Sample) -> None:
        try:
            _, sender = parse_alive_key(str(sample.key_expr))
            on_change(sender, sample.kind == zenoh.SampleKind.PUT)
        except Exception as exc:  # never raise into zenoh
            _log.warning("liveliness callback on %s failed: %r", sample.key_expr, exc)

    return session.liveliness().declare_subscriber(alive_wildcard(fleet), callback, history=history)


def alive_senders(session: zenoh.Session, fleet: str, *, timeout: float = 2.0) -> set[str]:
    """Senders whose liveliness token is present now (a liveliness query).

    A token a liveliness subscriber has just reported may take a moment to show here.
    """
    senders: set[str] = set()
    for reply in session.liveliness().get(alive_wildcard(fleet), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            senders.add(parse_alive_key(str(reply.ok.key_expr))[1])
        except ValueError:
            continue
    return senders
