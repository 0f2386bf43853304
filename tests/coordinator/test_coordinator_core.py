"""CoordinatorCore without a bus: complete ticks, staleness, and the Gains fields from the law."""

from __future__ import annotations

import numpy as np
import pytest
from shapeform.coordinator.core import CoordinatorCore
from shapeform.coordinator.run import stale_reason
from shapeform.scenario import load_scenario
from shapeform.scenario.law import law_for

from tests.agent.test_agent_core import state
from tests.app.fleet import SCENARIOS

DT_NS = 20_000_000


def core_for(scale: str = "varying") -> CoordinatorCore:
    sc = load_scenario(SCENARIOS / "paper-e1.toml", overrides={"scale": scale})
    return CoordinatorCore(law_for(sc))


def test_complete_tick_is_the_lowest_held_by_every_agent() -> None:
    core = core_for()
    for a in (1, 2, 3):
        core.add_state(state(a, 4, 0.0, float(a)), dt_ns=DT_NS)
    assert core.complete_tick(0) is None and core.missing(4) == [4]
    core.add_state(state(4, 4, 1.0, 1.0), dt_ns=DT_NS)
    for a in (1, 2, 3, 4):
        core.add_state(state(a, 5, 0.0, float(a)), dt_ns=DT_NS)
    assert (
        core.complete_tick(0) == 4 and core.complete_tick(5) == 5 and core.complete_tick(6) is None
    )
    np.testing.assert_array_equal(core.positions(4), [[0, 1], [0, 2], [0, 3], [1, 1]])


def test_stale_and_newest() -> None:
    core = core_for()
    assert core.newest_positions() is None and core.stale(0, stale_ticks=3) == [1, 2, 3, 4]
    for a in (1, 2, 3, 4):
        core.add_state(state(a, 10 if a != 2 else 6, 0.0, float(a)), dt_ns=DT_NS)
    assert core.stale(9, stale_ticks=3) == [2]
    assert (
        core.newest_positions() is not None
        and core.newest_tick() == 10
        and core.newest_tick_of(2) == 6
    )
    assert (
        stale_reason([2, 5], {2: 6, 5: None}, 9)
        == "stale state from agent-2 (3 ticks old), agent-5 (none yet)"
    )


def test_epoch_hint_is_the_earliest_tick_start() -> None:
    core = core_for()
    msg = state(1, 3, 0.0, 0.0)
    core.add_state(msg, dt_ns=DT_NS)
    assert core.epoch_hint_ns == msg.t_ns - 3 * DT_NS


@pytest.mark.parametrize("scale", ["varying", "optimal-constant", "0.4"])
def test_gains_fields_are_the_laws_weights(scale: str) -> None:
    core = core_for(scale)
    z = np.array([[0.1, 0.0], [1.2, 0.1], [0.9, 1.9], [0.0, 2.1]])
    expected_scale, w = core.law.weights(z)
    fields = core.gains_fields(z)
    assert fields["scale"] == expected_scale and fields["weights"] == list(w)
    assert fields["axis_gains"] == [1.0] * 8
    assert fields["mode"] == core.law.spec.mode
    assert fields["normalize"] == ("unit" if scale == "varying" else None)
    if scale == "optimal-constant":
        assert fields["scale"] == 0.5  # s_c* frozen from the scenario's initial geometry
    held = core.gains_fields(None)
    assert held["weights"] == [0.0] * core.law.graph.n_tri and held["mismatch"] is None


@pytest.mark.parametrize("z", [np.zeros((4, 2)), np.full((4, 2), 1e200)])
def test_degenerate_geometry_gives_nan_weights_not_an_exception(z: np.ndarray) -> None:
    fields = core_for().gains_fields(z)
    assert not np.all(np.isfinite(fields["weights"])) and fields["mismatch"] is None
