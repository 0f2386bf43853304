"""formation.sensing, the bearing sensor: true bearing plus seeded noise, per-agent streams,
the rate schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapeform.formation.errors import BearingSensorError
from shapeform.formation.sensing import BearingSensor
from shapeform.scenario.model import TargetConfig

TARGET = (2.3, 0.5)
SIGMA = math.radians(1.0)


def test_noise_free_bearing_is_atan2() -> None:
    sensor = BearingSensor(TARGET, SIGMA, seed=7, agent_id=1)
    assert sensor.true_bearing((0.0, 0.0)) == pytest.approx(math.atan2(0.5, 2.3), abs=1e-15)
    assert sensor.true_bearing((4.0, 0.5)) == pytest.approx(math.pi, abs=1e-15)


def test_noise_is_reproducible_per_agent_and_has_sigma() -> None:
    a1 = BearingSensor(TARGET, SIGMA, seed=7, agent_id=1)
    a1_again = BearingSensor(TARGET, SIGMA, seed=7, agent_id=1)
    a2 = BearingSensor(TARGET, SIGMA, seed=7, agent_id=2)
    pos = (0.0, 0.0)
    s1 = np.array([a1.measure(pos) for _ in range(4000)])
    s1_again = np.array([a1_again.measure(pos) for _ in range(4000)])
    s2 = np.array([a2.measure(pos) for _ in range(4000)])
    np.testing.assert_array_equal(s1, s1_again)
    assert not np.array_equal(s1, s2)
    err = s1 - a1.true_bearing(pos)
    # 4000 draws: the sample sd is within 5 % of sigma and the mean within 5 sd/sqrt(n).
    assert np.std(err) == pytest.approx(SIGMA, rel=0.05)
    assert abs(np.mean(err)) < 5 * SIGMA / math.sqrt(err.size)
    assert abs(np.corrcoef(s1, s2)[0, 1]) < 0.1


def test_measurement_wraps_into_minus_pi_pi() -> None:
    sensor = BearingSensor((0.0, 0.0), 0.5, seed=1, agent_id=3)
    values = [sensor.measure((1.0, 1e-12)) for _ in range(500)]  # true bearing ~ pi
    assert all(-math.pi < v <= math.pi for v in values)
    assert min(values) < -2.0 and max(values) > 2.0


def test_from_target_uses_the_scenario_table() -> None:
    cfg = TargetConfig(position=TARGET, bearing_noise_deg=2.0, rate_hz=10.0, seed=3)
    sensor = BearingSensor.from_target(cfg, agent_id=2)
    assert sensor.sigma_rad == pytest.approx(math.radians(2.0))
    assert sensor.rate_hz == 10.0 and sensor.seed == 3 and sensor.agent_id == 2
    same = BearingSensor(TARGET, math.radians(2.0), seed=3, agent_id=2)
    assert sensor.measure((0, 0)) == same.measure((0, 0))


@pytest.mark.parametrize(
    ("rate_hz", "control_hz", "expected_due"),
    [
        (None, 50.0, 50),
        (10.0, 50.0, 10),
        (50.0, 50.0, 50),
        (200.0, 50.0, 50),  # faster than the loop: every tick
        (20.0, 50.0, 20),  # 2.5 ticks per period
        (3.0, 10.0, 3),
    ],
)
def test_due_schedule_counts_one_period(
    rate_hz: float | None, control_hz: float, expected_due: int
) -> None:
    sensor = BearingSensor(TARGET, SIGMA, seed=0, agent_id=1, rate_hz=rate_hz)
    dt = 1.0 / control_hz
    ticks = int(round(control_hz))  # one second
    due = [k for k in range(ticks) if sensor.due(k, dt=dt)]
    assert due[0] == 0
    assert len(due) == expected_due


def test_due_at_10hz_of_50hz_is_every_fifth_tick() -> None:
    sensor = BearingSensor(TARGET, SIGMA, seed=0, agent_id=1, rate_hz=10.0)
    assert [k for k in range(20) if sensor.due(k, dt=0.02)] == [0, 5, 10, 15]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": (math.nan, 0.0)}, "target must be finite"),
        ({"target": (1.0, 2.0, 3.0)}, "target must be finite"),
        ({"sigma_rad": 0.0}, "sigma_rad must be finite and > 0"),
        ({"sigma_rad": math.inf}, "sigma_rad must be finite and > 0"),
        ({"seed": -1}, "seed must be a non-negative integer"),
        ({"agent_id": 0}, "agent_id must be a 1-based integer"),
        ({"rate_hz": -5.0}, "rate_hz must be finite and > 0"),
    ],
)
def test_bad_configuration_is_refused(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"target": TARGET, "sigma_rad": SIGMA, "seed": 0, "agent_id": 1}
    args.update(kwargs)
    target, sigma = args.pop("target"), args.pop("sigma_rad")
    with pytest.raises(BearingSensorError, match=match):
        BearingSensor(target, sigma, **args)  # type: ignore[arg-type]


def test_bad_measurement_input_is_refused() -> None:
    sensor = BearingSensor(TARGET, SIGMA, seed=0, agent_id=1)
    with pytest.raises(BearingSensorError, match="position must be finite"):
        sensor.measure((math.inf, 0.0))
    with pytest.raises(BearingSensorError, match="is at the target"):
        sensor.measure(TARGET)
    with pytest.raises(BearingSensorError, match="tick must be an integer"):
        sensor.due(-1, dt=0.02)
    with pytest.raises(BearingSensorError, match="dt must be finite and > 0"):
        sensor.due(3, dt=0.0)
