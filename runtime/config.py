"""Zenoh configuration of one process: :class:`BusConfig` (DESIGN.md §2).

Built from ``SHAPEFORM_ZENOH_*`` environment variables and flags, turned into a
``zenoh.Config`` with ``insert_json5`` (checked with eclipse-zenoh 1.10.2), or written as
a JSON5 file that the official ``zenohd`` reads (:func:`write_zenoh_config`).
Re-exported by ``runtime.bus``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh
from shapeform.runtime.errors import BusConfigError
from shapeform.runtime.security import read_password

__all__ = ["DEFAULT_ENDPOINT", "ENV_VARS", "MODES", "BusConfig", "write_zenoh_config"]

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
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")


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
    router listens there unless told otherwise; multicast scouting is off, and so is
    Zenoh's shared memory (its pool, mapped by every process once a payload passes Zenoh's
    size threshold, the Gains from about 25 agents on, added 20 MB to each agent's RSS and
    saved no CPU: docs/PERFORMANCE.md, issue 20).
    """

    mode: Literal["router", "client", "peer"] = "client"
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    multicast: bool | None = None  # None: off, or whatever config_file says
    shared_memory: bool | None = None  # None: off, or whatever config_file says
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
        :func:`~runtime.security.read_password` for ``user``.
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

    def settings(self) -> list[tuple[str, Any]]:
        """The (zenoh config path, value) pairs this BusConfig sets, in insertion order."""
        out: list[tuple[str, Any]] = [("mode", self.mode)]
        if self.effective_listen():
            out.append(("listen/endpoints", list(self.effective_listen())))
        if self.effective_connect():
            out.append(("connect/endpoints", list(self.effective_connect())))
        if self.multicast is not None or not self.config_file:
            out.append(("scouting/multicast/enabled", bool(self.multicast)))
        if self.shared_memory is not None or not self.config_file:
            out.append(("transport/shared_memory/enabled", bool(self.shared_memory)))
        if self.user is not None:
            out.append(("transport/auth/usrpwd/user", self.user))
            out.append(("transport/auth/usrpwd/password", self.password))
        if self.credentials_file:
            out.append(("transport/auth/usrpwd/dictionary_file", str(self.credentials_file)))
        if self.acl is not None:
            out.append(("access_control", dict(self.acl)))
        side = "listen" if self.mode == "router" else "connect"
        for value, key in (
            (self.tls_root_ca, "root_ca_certificate"),
            (self.tls_certificate, f"{side}_certificate"),
            (self.tls_private_key, f"{side}_private_key"),
        ):
            if value:
                out.append((f"transport/link/tls/{key}", str(value)))
        return out

    def _build(self) -> zenoh.Config:
        cfg = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        for key, value in self.settings():
            cfg.insert_json5(key, json.dumps(value))
        return cfg

    def as_dict(self) -> dict[str, Any]:
        """The settings as a nested zenoh config document (without ``config_file``'s)."""
        doc: dict[str, Any] = {}
        for path, value in self.settings():
            *parents, leaf = path.split("/")
            node = doc
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        return doc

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


def write_zenoh_config(path: str | os.PathLike[str], cfg: BusConfig) -> Path:
    """Write ``cfg`` as a JSON (hence JSON5) zenoh config file, mode 0600, for zenohd.

    ``cfg.config_file`` is not merged in; the file may name a credentials dictionary and
    hold a client password, hence the mode.
    """
    target = Path(path)
    fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        json.dump(cfg.as_dict(), out, indent=2)
        out.write("\n")
    os.chmod(target, 0o600)
    return target
