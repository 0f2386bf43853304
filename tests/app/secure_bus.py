"""What gets through a ``--secure`` router (auth + the scenario's ACL; the ``secured``
fixture in tests/conftest.py starts one): shared by tests/app/test_secure.py,
tests/reliability/test_security.py and benchmarks/reliability.py."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import zenoh
from shapeform.app.secure import LAUNCHER_USER
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig

from tests.helpers import wait_until

__all__ = ["FLEET", "login", "puts_delivered"]

FLEET = "paper-e1"
#: Plain puts default to congestion control DROP: under load a control put could be dropped
#: and the wait for all of them time out. BLOCK gives every put, forged or not, its chance.
BLOCK = zenoh.CongestionControl.BLOCK


def login(endpoint: str, secrets_dir: Path, user: str) -> BusConfig:
    """A client config of ``user`` with its password from the run's secrets."""
    from shapeform.runtime.security import read_password

    return BusConfig(
        mode="client",
        connect=(endpoint,),
        user=user,
        password=read_password(secrets_dir / user, user=user),
    )


def puts_delivered(
    endpoint: str,
    secrets: Path,
    user: str,
    targets: dict[str, str],
    *,
    control_user: str,
    control: str,
    puts: int,
) -> dict[str, int]:
    """``user`` puts ``puts`` times on every target key while ``control_user`` puts as often
    on ``control``, a key it may use; returns the deliveries per target name and "control",
    counted by the launcher user (who may read everything). The run waits until every
    control put arrived, so the others (interleaved, the same router) had every chance."""
    received = dict.fromkeys([*targets, "control"], 0)
    lock = threading.Lock()

    def counter(name: str) -> Callable[[zenoh.Sample], None]:
        def count(_sample: zenoh.Sample) -> None:
            with lock:
                received[name] += 1

        return count

    same = control_user == user
    with (
        open_session(login(endpoint, secrets, LAUNCHER_USER)) as watcher,
        open_session(login(endpoint, secrets, user)) as attacker,
        open_session(
            login(endpoint, secrets, control_user if not same else LAUNCHER_USER)
        ) as other,
    ):
        honest = attacker if same else other
        subs = [watcher.declare_subscriber(key, counter(name)) for name, key in targets.items()]
        subs.append(watcher.declare_subscriber(control, counter("control")))
        wait_until(
            lambda: honest.put(control, b"{}") or received["control"] > 0,
            timeout=10,
            interval=0.05,
            what="the subscriptions to reach the router",
        )
        with lock:
            received["control"] = 0
        for k in range(puts):
            for key in targets.values():
                attacker.put(key, b'{"forged": %d}' % k, congestion_control=BLOCK)
            honest.put(control, b"{}", congestion_control=BLOCK)
        wait_until(
            lambda: received["control"] >= puts, timeout=30, interval=0.05, what="every control put"
        )
        for sub in subs:
            sub.undeclare()
    return received
