"""Helpers of the runtime tests: start router, coordinator and agents as real processes,
and watch the bus from the test with the launcher's own Observer.

Every child goes through the ``spawn`` fixture (bounded lifetime, killed by PID at
teardown). Waits are on bus events with timeouts.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from shapeform.app.observer import Observer
from shapeform.runtime.bus import open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import Scenario, load_scenario

from shapeform.commands.scenario_args import add_scenario_args, overrides_from_args
from tests.helpers import REPO, Child, shapeform_cmd, wait_until

__all__ = ["SCENARIOS", "Fleet", "probe", "overrides_of"]

SCENARIOS = REPO / "scenarios"
#: Lifetime bound of every child of these tests, s.
CHILD_TIMEOUT = 150.0


def overrides_of(args: Sequence[str]) -> dict[str, object]:
    """The scenario overrides of CLI-style ``args`` (as the children parse them)."""
    parser = argparse.ArgumentParser()
    add_scenario_args(parser, mode=True)
    return overrides_from_args(parser.parse_args(["x.toml", *args]))


class Fleet:
    """Coordinator and agents of one scenario on one router, started by the spawn fixture."""

    def __init__(
        self,
        spawn: Callable[..., Child],
        endpoint: str,
        scenario_path: Path,
        args: Sequence[str] = (),
        *,
        fleet: str | None = None,
    ) -> None:
        self.spawn = spawn
        self.endpoint = endpoint
        self.path = scenario_path
        self.args = tuple(args)
        self.scenario: Scenario = load_scenario(scenario_path, overrides=overrides_of(args))
        self.fleet = fleet or self.scenario.name
        self.children: dict[str, Child] = {}

    def _bus(self) -> tuple[str, ...]:
        return ("--connect", self.endpoint, "--fleet", self.fleet)

    def start_coordinator(self) -> Child:
        child = self.spawn(
            shapeform_cmd("coordinator", str(self.path), *self.args, *self._bus()),
            timeout=CHILD_TIMEOUT,
        )
        self.children["coordinator"] = child
        return child

    def start_agent(self, agent: int) -> Child:
        child = self.spawn(
            shapeform_cmd("agent", str(self.path), *self.args, "--id", str(agent), *self._bus()),
            timeout=CHILD_TIMEOUT,
        )
        self.children[f"agent-{agent}"] = child
        return child

    def start_agents(self, ids: str) -> Child:
        """Several agents in one process (``--id 1-3``, issue 20), kept as ``agents-<ids>``."""
        child = self.spawn(
            shapeform_cmd("agent", str(self.path), *self.args, "--id", ids, *self._bus()),
            timeout=CHILD_TIMEOUT,
        )
        self.children[f"agents-{ids}"] = child
        return child

    def start(self) -> None:
        self.start_coordinator()
        for i in range(1, self.scenario.n + 1):
            self.start_agent(i)

    def wait_done(self, *, timeout: float) -> dict[str, int]:
        """Exit codes once the coordinator and every agent ended by themselves."""
        wait_until(
            lambda: all(c.proc.poll() is not None for c in self.children.values()),
            timeout=timeout,
            interval=0.05,
            what="the fleet to finish",
        )
        return {name: c.proc.returncode for name, c in self.children.items()}

    def logs(self) -> str:
        return "\n".join(
            f"--- {n}\n" + "\n".join(c.stdout_lines[-30:] + c.stderr_lines[-30:])
            for n, c in self.children.items()
        )


@contextmanager
def probe(fleet: Fleet, *, bus: BusConfig | None = None) -> Iterator[Observer]:
    """An Observer session on the fleet's router (subscribed before it returns)."""
    cfg = bus or BusConfig(mode="client", connect=(fleet.endpoint,))
    with (
        open_session(cfg, retry_s=10.0) as session,
        Observer(session, fleet.scenario, fleet=fleet.fleet) as obs,
    ):
        yield obs
