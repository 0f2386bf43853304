"""``shapeform up --secure``: credentials, per-child password files and the router's ACL.

DESIGN.md §2 (security). ``RUN_DIR/credentials`` is the router's usrpwd dictionary (mode
0600, never logged); each child gets its own user and a password *file*
(``RUN_DIR/secrets/<user>``, mode 0600) through ``SHAPEFORM_ZENOH_USER`` and
``SHAPEFORM_ZENOH_PASSWORD_FILE`` — never on the command line. The ACL is
``runtime.security.acl_config`` with one extra read-only user, ``launcher``, for the
launcher's own observer session.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shapeform.runtime.config import ENV_VARS
from shapeform.runtime.security import acl_config, generate_credentials, write_credentials

__all__ = ["LAUNCHER_USER", "SecureRun", "runtime_acl", "prepare_secure"]

#: The launcher's own (read-only) bus user.
LAUNCHER_USER = "launcher"


def runtime_acl(fleet: str, n_agents: int) -> dict[str, Any]:
    """The scenario's ACL (``runtime.security.acl_config``) with the read-only ``launcher``."""
    return acl_config(fleet, n_agents, readers=[LAUNCHER_USER])


@dataclass(frozen=True)
class SecureRun:
    """Where the secrets of a secured run live."""

    credentials: Path  # router's usrpwd dictionary
    router_config: Path  # JSON5 zenoh config holding the ACL
    secrets_dir: Path

    def router_args(self) -> tuple[str, ...]:
        return ("--credentials", str(self.credentials), "--config", str(self.router_config))

    def password_file(self, user: str) -> Path:
        return self.secrets_dir / user

    def child_env(self, user: str) -> dict[str, str]:
        """Environment of a child logging in as ``user`` (a file path, not the password)."""
        return {ENV_VARS["user"]: user, ENV_VARS["password_file"]: str(self.password_file(user))}


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(text)
    os.chmod(path, 0o600)


def prepare_secure(run_dir: Path, *, fleet: str, n_agents: int) -> SecureRun:
    """Write the credentials, one password file per user, and the router's ACL config."""
    creds = generate_credentials(n_agents, extra_users=[LAUNCHER_USER])
    credentials = write_credentials(run_dir / "credentials", creds)
    secrets_dir = run_dir / "secrets"
    secrets_dir.mkdir(mode=0o700, exist_ok=True)
    for user, password in creds.items():
        _write_private(secrets_dir / user, password + "\n")
    config = {
        "access_control": runtime_acl(fleet, n_agents),
        "scouting": {"multicast": {"enabled": False}},
    }
    router_config = run_dir / "router.json5"
    _write_private(router_config, json.dumps(config, indent=1))
    return SecureRun(credentials=credentials, router_config=router_config, secrets_dir=secrets_dir)
