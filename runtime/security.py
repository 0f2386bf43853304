"""Zenoh user/password credentials and the access-control list generated from a scenario.

DESIGN.md §2 (security). The router reads a usrpwd dictionary file (``user:password``
per line) and an ``access_control`` section with default deny. Each process logs in
as its sender name (``agent-<i>``, ``coordinator``, ``localizer``, ``bridge``,
``recorder``) and may:

* everyone: declare subscribers and liveliness subscribers and run liveliness queries
  on ``shapeform/<fleet>/**``, and receive from there puts, deletes, tokens, replies and
  the declarations of subscribers and queryables (so declared publishers match);
* declare its own liveliness token ``shapeform/<fleet>/alive/<user>``;
* ``agent-<i>``: put on its own ``agent/<i>/state|cmd|bearing|status|consensus`` (not ``vehicle``,
  which is the bridge's);
* ``coordinator``: put under ``coordinator/**``; ``localizer``: under ``localizer/**``;
* ``bridge``: put under ``bridge/**`` and on ``agent/*/vehicle``;
* ``recorder``: no put at all;
* everyone may query ``coordinator/snapshot`` and (consensus mode) ``agent/*/snapshot``;
  agent i may answer only ``agent/i/snapshot``; only the coordinator may declare that
  queryable and reply to it.

ACL message names accepted by eclipse-zenoh 1.10.2 (checked): put, delete,
declare_subscriber, query, declare_queryable, reply, liveliness_token,
declare_liveliness_subscriber, liveliness_query ("declare_querier" is refused).
"""

from __future__ import annotations

import os
import re
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from shapeform.protocols.keys import (
    AGENT_TOPICS,
    PREFIX,
    SERVICE_SENDERS,
    agent_sender,
    agent_snapshot_key,
    sender_agent,
    snapshot_key,
    validate_fleet,
)
from shapeform.runtime.errors import CredentialsError

__all__ = [
    "ACL_MESSAGES",
    "RECEIVE_MESSAGES",
    "usernames",
    "generate_credentials",
    "write_credentials",
    "read_credentials",
    "read_password",
    "acl_config",
]

#: Every message kind a zenoh 1.10.2 ACL rule may name.
ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
#: What every user may receive from the router (egress). The declarations matter: without
#: them a publisher declared before its subscribers never learns of them and zenoh 1.10.2
#: drops its puts at the sender (checked on a real router).
RECEIVE_MESSAGES = [
    "put",
    "delete",
    "liveliness_token",
    "reply",
    "declare_subscriber",
    "declare_queryable",
]
_USER = re.compile(r"^[A-Za-z0-9._-]{1,64}$")


def _check_agents(n_agents: int) -> int:
    if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
        raise CredentialsError(f"n_agents must be an int >= 1, found {n_agents!r}")
    return n_agents


def usernames(n_agents: int) -> list[str]:
    """``agent-1 .. agent-n``, then coordinator, localizer, bridge, recorder."""
    agents = [agent_sender(i) for i in range(1, _check_agents(n_agents) + 1)]
    return [*agents, *SERVICE_SENDERS]


def generate_credentials(n_agents: int, *, extra_users: Sequence[str] = ()) -> dict[str, str]:
    """A fresh random password (``secrets.token_urlsafe(24)``) for every user of the fleet,
    plus ``extra_users`` (e.g. the ``readers`` of :func:`acl_config`)."""
    users = usernames(n_agents)
    for user in extra_users:
        _check_entry(user, "-")
        if user in users:
            raise CredentialsError(f"extra user {user!r} is already a user of the fleet")
        users.append(user)
    return {user: secrets.token_urlsafe(24) for user in users}


def _check_entry(user: str, password: str) -> None:
    if _USER.match(user) is None:
        raise CredentialsError(f"user name {user!r} must match {_USER.pattern}")
    if not password or any(c in password for c in "\r\n") or password != password.strip():
        raise CredentialsError(
            f"password of {user!r} must be non-empty, one line, without surrounding spaces"
        )


def write_credentials(path: str | os.PathLike[str], creds: Mapping[str, str]) -> Path:
    """Write Zenoh's usrpwd dictionary (``user:password`` lines) with mode 0600, atomically."""
    for user, password in creds.items():
        _check_entry(user, password)
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.writelines(f"{user}:{password}\n" for user, password in creds.items())
        os.chmod(tmp, 0o600)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def read_credentials(path: str | os.PathLike[str]) -> dict[str, str]:
    """Read a usrpwd dictionary file back; errors name the file and line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CredentialsError(f"cannot read credentials file {str(path)!r}: {exc}") from None
    creds: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep:
            raise CredentialsError(f"{path}:{number}: expected 'user:password', found no ':'")
        _check_entry(user, password)
        creds[user] = password
    return creds


def read_password(path: str | os.PathLike[str], *, user: str) -> str:
    """A password from ``path``: either the file's single line, or ``user``'s dictionary line.

    A file whose lines start with ``<user>:`` is read as a usrpwd dictionary; otherwise it
    must hold exactly one non-empty line, the password itself.
    """
    try:
        lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip()]
    except OSError as exc:
        raise CredentialsError(f"cannot read password file {str(path)!r}: {exc}") from None
    prefix = f"{user}:"
    matching = [ln[len(prefix) :] for ln in lines if ln.startswith(prefix)]
    if len(matching) == 1:
        return matching[0]
    if len(matching) > 1:
        raise CredentialsError(f"password file {str(path)!r} lists user {user!r} twice")
    if len(lines) == 1 and ":" not in lines[0]:
        return lines[0].strip()
    raise CredentialsError(
        f"password file {str(path)!r} holds neither one password line nor a line '{user}:...'"
    )


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    }


def _publish_keys(user: str, base: str) -> list[str]:
    agent = sender_agent(user)
    if agent is not None:
        topics = [t for t in AGENT_TOPICS if t != "vehicle"]
        return [f"{base}/agent/{agent}/{topic}" for topic in topics]
    if user == "bridge":
        return [f"{base}/bridge/**", f"{base}/agent/*/vehicle"]
    if user in ("coordinator", "localizer"):
        return [f"{base}/{user}/**"]
    return []  # recorder: read only


def acl_config(fleet: str, n_agents: int, *, readers: Sequence[str] = ()) -> dict[str, Any]:
    """The router's ``access_control`` section for a fleet of ``n_agents`` (default deny).

    ``readers``: extra read-only users (e.g. a launcher's observer), with the recorder's
    rights minus a liveliness token.
    """
    base = f"{PREFIX}/{validate_fleet(fleet)}"
    everything = [f"{base}/**"]
    rules = [
        _rule(
            "subscribe",
            "ingress",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            everything,
        ),
        _rule("receive", "egress", RECEIVE_MESSAGES, everything),
        _rule("snapshot-query", "ingress", ["query"], [snapshot_key(fleet)]),
        _rule("snapshot-serve", "ingress", ["declare_queryable", "reply"], [snapshot_key(fleet)]),
        _rule("snapshot-queried", "egress", ["query"], [snapshot_key(fleet)]),
        # consensus mode (issue 17): every agent answers agent/<i>/snapshot; anyone may ask
        _rule("agent-snapshot-query", "ingress", ["query"], [agent_snapshot_key(fleet)]),
        _rule("agent-snapshot-queried", "egress", ["query"], [agent_snapshot_key(fleet)]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for user in usernames(n_agents):
        own = [f"alive-{user}"]
        if user == "coordinator":
            own += ["snapshot-serve", "snapshot-queried"]
        agent = sender_agent(user)
        if agent is not None:
            own += [f"snapshot-serve-{user}", "agent-snapshot-query", "agent-snapshot-queried"]
        rules.append(_rule(own[0], "ingress", ["liveliness_token"], [f"{base}/alive/{user}"]))
        if agent is not None:
            serve = [agent_snapshot_key(fleet, agent)]
            rules.append(
                _rule(f"snapshot-serve-{user}", "ingress", ["declare_queryable", "reply"], serve)
            )
        publish = _publish_keys(user, base)
        if publish:
            own.append(f"publish-{user}")
            rules.append(_rule(own[-1], "ingress", ["put", "delete"], publish))
        subjects.append({"id": f"user-{user}", "usernames": [user]})
        policies.append(
            {
                "id": f"policy-{user}",
                "rules": ["subscribe", "receive", "snapshot-query", *own],
                "subjects": [f"user-{user}"],
            }
        )
    for user in readers:
        _check_entry(user, "-")
        if user in usernames(n_agents):
            raise CredentialsError(f"reader {user!r} is already a user of the fleet")
        subjects.append({"id": f"user-{user}", "usernames": [user]})
        policies.append(
            {
                "id": f"policy-{user}",
                "rules": ["subscribe", "receive", "snapshot-query"],
                "subjects": [f"user-{user}"],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
