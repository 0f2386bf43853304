"""A real E4 fleet (coordinator + 3 agents, lockstep) publishes bearings; the localizer fuses them.

Router, localizer, coordinator and agents are separate processes on loopback. Checked:
one Estimate per tick 0..ticks with all three bearings, the sensor geometry equal to the
in-process Euler run (DOS to equilateral per tick), the fused estimate consistent
with its covariance at the true target, and the target metrics equal to the reference's.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np
from scipy.stats import chi2
from shapeform.formation.localization import dos_equilateral
from shapeform.formation.simulate import simulate_euler
from shapeform.localizer.metrics import reference_target_metrics, target_metrics
from shapeform.protocols.codec import Inbox
from shapeform.protocols.keys import estimate_key
from shapeform.protocols.messages import Estimate
from shapeform.runtime.bus import Receiver, open_session
from shapeform.runtime.config import BusConfig
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from tests.helpers import REPO, Child, shapeform_cmd, wait_until

SCENARIO = REPO / "scenarios" / "paper-e4.toml"
OVERRIDES = ("--duration", "2")
CHILD_TIMEOUT = 120.0


def test_fleet_bearings_reach_the_localizer(
    spawn: Callable[..., Child], zenoh_router: tuple[Child, str]
) -> None:
    scenario = load_scenario(SCENARIO, overrides={"duration": 2.0})
    assert scenario.target is not None
    endpoint, fleet = zenoh_router[1], f"fleet{os.getpid()}"
    bus = ("--connect", endpoint, "--fleet", fleet)
    estimates: list[Estimate] = []
    with (
        open_session(BusConfig(mode="client", connect=[endpoint]), retry_s=10) as session,
        session.declare_subscriber(
            estimate_key(fleet),
            Receiver(Inbox(fleet, scenario.hash, n_agents=3), lambda rx: estimates.append(rx.msg)),
        ),
    ):
        loc = spawn(
            shapeform_cmd("localizer", str(SCENARIO), *OVERRIDES, *bus), timeout=CHILD_TIMEOUT
        )
        loc.wait_for_line(r"^localizer ready", timeout=30)
        fleet_children = [
            spawn(
                shapeform_cmd("coordinator", str(SCENARIO), *OVERRIDES, *bus), timeout=CHILD_TIMEOUT
            )
        ]
        fleet_children += [
            spawn(
                shapeform_cmd("agent", str(SCENARIO), *OVERRIDES, "--id", str(i), *bus),
                timeout=CHILD_TIMEOUT,
            )
            for i in (1, 2, 3)
        ]
        wait_until(
            lambda: all(c.proc.poll() is not None for c in fleet_children),
            timeout=90,
            what="the fleet to finish",
        )
        assert [c.proc.returncode for c in fleet_children] == [0, 0, 0, 0]
        last = scenario.ticks
        wait_until(
            lambda: any(e.tick == last for e in estimates),
            timeout=10,
            what=f"the estimate of tick {last}",
        )
        assert loc.terminate(timeout=15) == 0
    by_tick = {e.tick: e for e in estimates}
    assert sorted(by_tick) == list(range(last + 1))
    assert all(e.sensors == 3 and e.observable for e in estimates)
    euler = simulate_euler(
        law_for(scenario),
        scenario.initial,
        duration=scenario.control.duration,
        dt=scenario.control.dt,
    )
    for k in (0, last // 2, last):
        assert by_tick[k].dos_equilateral is not None
        assert math.isclose(by_tick[k].dos_equilateral, dos_equilateral(euler.z[k]), rel_tol=1e-9)
    final = by_tick[last]
    assert final.fused_x is not None and final.fused_y is not None and final.fused_cov is not None
    err = np.array([final.fused_x, final.fused_y]) - np.array(scenario.target.position)
    d2 = float(err @ np.linalg.solve(np.reshape(final.fused_cov, (2, 2)), err))
    assert d2 < chi2.ppf(0.999, 2), (err, final.fused_cov)
    assert np.linalg.norm(err) < 0.02
    # Lockstep equals Euler and the sensors are seeded per agent: the in-process reference
    # produces the very same bearings, so the same target metrics, to the last bit.
    assert target_metrics(final, scenario.target.position) == reference_target_metrics(
        scenario, euler.z
    )
