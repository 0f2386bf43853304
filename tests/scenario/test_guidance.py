"""``[mission]`` and ``[safety]`` (issue 16): parsed, bounded, and refused with the key named."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapeform.formation.safety import pairwise_min_distance
from shapeform.scenario import ScenarioError, load_scenario, parse_scenario

from tests.helpers import REPO

E1 = (REPO / "scenarios" / "paper-e1.toml").read_text()  # max_speed = 10, shape_sq given
HEX = (REPO / "scenarios" / "hexagon-6.toml").read_text()  # shape_points given


def test_mission_and_safety_are_read() -> None:
    sc = parse_scenario(
        E1 + "\n[mission]\nwaypoints = [[5, 0], [5, 5, 2.5]]\ncruise = 1.5\n"
        "radius = 0.2\n\n[safety]\nmin_separation = 0.5\nrange = 30\n"
    )
    assert [(w.x, w.y, w.hold_s) for w in sc.mission.waypoints] == [(5, 0, 0), (5, 5, 2.5)]
    assert (sc.mission.cruise, sc.mission.radius, sc.mission.slow_radius) == (1.5, 0.2, 5.0)
    assert sc.min_separation == 0.5 and sc.safety.d_min == 0.5 and sc.safety.sensing_range == 30


def test_the_scale_floor_keeps_the_desired_points_apart() -> None:
    sc = parse_scenario(HEX + "\n[safety]\nmin_separation = 3.0\nfilter = false\n")
    floor = sc.control.law.scale_floor
    assert sc.safety is None and floor is not None
    realised = math.sqrt(2 * floor) * sc.shape_points
    assert pairwise_min_distance(realised)[0] == pytest.approx(3.0)
    law_scale = load_scenario(REPO / "scenarios" / "hexagon-6.toml")  # without: no floor
    assert law_scale.control.law.scale_floor is None


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ("[mission]\ncruise = 1\n", "[mission] waypoints: required, missing"),
        (
            "[mission]\nwaypoints = []\ncruise = 1\n",
            "[mission] waypoints: expected a non-empty list",
        ),
        ("[mission]\nwaypoints = [[1, 2]]\n", "[mission] cruise: required, missing"),
        (
            "[mission]\nwaypoints = [[1, 2]]\ncruise = 10\n",
            "[mission] cruise: 10 m/s leaves no speed for the shape: it must be below "
            "[control] max_speed = 10",
        ),
        ("[mission]\nwaypoints = [[1, 2, -1]]\ncruise = 1\n", "[mission] waypoints[0]: expected"),
        ("[mission]\nwaypoints = [[1, nan]]\ncruise = 1\n", "[mission] waypoints[0]: expected"),
        ("[mission]\nwaypoints = [[1e12, 0]]\ncruise = 1\n", "[mission] waypoints[0]: coordinates"),
        (
            "[mission]\nwaypoints = [[1, 2]]\ncruise = 1\nradius = 3\nslow_radius = 2\n",
            "[mission] slow_radius: 2 m is inside radius = 3 m",
        ),
        (
            "[mission]\nwaypoints = [[1, 2]]\ncruise = 1\nheading = 3\n",
            "[mission] unknown key 'heading'",
        ),
        ("[safety]\nfilter = true\n", "[safety] min_separation: required, missing"),
        ("[safety]\nmin_separation = -1\n", "[safety] min_separation: must be > 0, found -1"),
        ("[safety]\nmin_separation = 1\nfilter = 1\n", "[safety] filter: expected true or false"),
        ("[safety]\nmin_separation = 5\nrange = 2\n", "[safety] range: 2 m must exceed"),
    ],
)
def test_bad_tables_name_the_key(extra: str, words: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(E1 + "\n" + extra)
    assert words in str(info.value)


def test_a_fixed_scale_below_the_floor_is_refused_with_the_numbers() -> None:
    text = HEX.replace('scale = "varying"', "scale = 0.5") + "\n[safety]\nmin_separation = 3.0\n"
    with pytest.raises(
        ScenarioError,
        match=r"\[control\] scale: a fixed scale of 0.5 is below the "
        r"scale floor 4\.5",
    ):
        parse_scenario(text)
    assert np.isfinite(parse_scenario(text.replace("scale = 0.5", "scale = 5")).control.law.value)
