"""A realtime agent SIGSTOPped for a second must not fly its last command for the whole
stop when it wakes (found by the fault campaign: it did, the kinematic vehicle moved by
last velocity x stop time). Now the command is kept only until it is stale (stale_ticks)."""

from __future__ import annotations

import random
import signal
import time

import pytest

from tests.app.fleet import SCENARIOS
from tests.reliability.campaign import Run, stop_drift

STOP_S = 1.0


@pytest.mark.slow
def test_stopped_agent_does_not_apply_its_stale_command_for_the_whole_stop() -> None:
    rng = random.Random(5)
    with Run(
        SCENARIOS / "paper-e1.toml",
        ("--mode", "realtime", "--duration", "10", "--gain", "0.25"),
        fleet=f"drift-{rng.randrange(10**6)}",
    ) as run:
        run.wait_tick(30)
        run.signal("agent-2", signal.SIGSTOP)
        time.sleep(STOP_S)  # the stop itself, not a wait for an event
        before = run.obs.newest_state(2)
        assert before is not None and (before.vx, before.vy) != (0.0, 0.0)
        run.signal("agent-2", signal.SIGCONT)
        drift = stop_drift(run, before)
        run.wait_done(timeout=60)
    # before the fix: drift ~ speed x 1 s = 50 ticks' worth; the bound is 4 ticks' worth
    assert drift["drift_m"] <= drift["drift_bound_m"], drift
