"""Shared fixtures: bounded child processes, killed by PID at teardown (tests/helpers.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.helpers import Child, start_router
from tests.helpers import spawn as _spawn


@pytest.fixture
def spawn() -> Iterator[Callable[..., Child]]:
    """``spawn(cmd, *, timeout, env=None, cwd=None) -> Child``; every child is killed at
    teardown."""
    children: list[Child] = []

    def start(cmd: list[str], *, timeout: float, **kwargs: object) -> Child:
        child = _spawn(cmd, timeout=timeout, **kwargs)  # type: ignore[arg-type]
        children.append(child)
        return child

    try:
        yield start
    finally:
        for child in reversed(children):
            child.close()


@pytest.fixture
def zenoh_router(spawn: Callable[..., Child]) -> tuple[Child, str]:
    """A ``shapeform router`` on a free loopback port: (child, "tcp/127.0.0.1:PORT")."""
    return start_router(spawn)


@pytest.fixture
def secured(spawn: Callable[..., Child], tmp_path: Path) -> tuple[str, Path]:
    """A router with ``--secure`` auth + the runtime ACL for paper-e1: (endpoint, secrets dir)
    (tests/app/secure_bus.py logs in and counts what gets through)."""
    from shapeform.app.secure import prepare_secure

    from tests.app.secure_bus import FLEET

    sec = prepare_secure(tmp_path, fleet=FLEET, n_agents=4)
    _, endpoint = start_router(spawn, extra_args=sec.router_args())
    return endpoint, sec.secrets_dir
