"""Simulation: the J_c identity, the paper's E1 claims, normalisation, Euler -> ODE, Pi."""

from __future__ import annotations

import numpy as np
import pytest
from shapeform.formation import FinalScaleUnreachableError, FormationLaw, LawSpec, build_graph
from shapeform.formation.gains import final_scale_gains
from shapeform.formation.metrics import run_metrics
from shapeform.formation.rigidity import half_sq_lengths
from shapeform.formation.simulate import observed_samples, simulate_euler, simulate_ode

E1_EDGES = [[0, 1], [1, 2], [2, 3], [0, 2], [3, 0]]
E1_SBAR = np.array([3.0, 3.0, 3.0, 2.0, 3.0])
E1_Z0 = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
NO_SATURATION = 1e9


def e1_law(**spec) -> FormationLaw:
    spec.setdefault("max_speed", NO_SATURATION)
    return FormationLaw(build_graph(4, E1_EDGES), E1_SBAR, LawSpec(**spec), z0=E1_Z0)


def run(law: FormationLaw, duration: float = 20.0) -> dict:
    traj = simulate_ode(law, E1_Z0, duration=duration, sample_dt=0.02, rtol=1e-10, atol=1e-12)
    return run_metrics(traj, law) | {"traj": traj}


@pytest.mark.parametrize("scale", [0.2, 0.5, 0.8])
def test_constant_scale_cost_equals_the_gradient_flow_identity(scale: float) -> None:
    # u = -k R^T d is a gradient flow of ½|d|^2, so k J_c = ½|d(0)|^2 - ½|d(T)|^2 exactly.
    law = e1_law(mode="fixed", value=scale, gain=1.0)
    m = run(law)
    d0 = half_sq_lengths(E1_Z0, law.graph.edges) - scale * E1_SBAR
    d_t = half_sq_lengths(m["traj"].z[-1], law.graph.edges) - scale * E1_SBAR
    assert m["cost_J"] == pytest.approx(0.5 * d0 @ d0 - 0.5 * d_t @ d_t, rel=1e-6)


def test_e1_claims_of_table_1() -> None:
    scales = np.round(np.arange(0.1, 0.95, 0.1), 10)
    j_c = {s: run(e1_law(mode="fixed", value=float(s)))["cost_J"] for s in scales}
    opt = run(e1_law(mode="optimal-constant"))
    var = run(e1_law(mode="varying"))
    assert opt["optimal_constant_scale"] == 0.5
    assert min(j_c, key=j_c.get) == pytest.approx(0.5)
    assert var["cost_J"] < opt["cost_J"]
    assert var["total_route"] < opt["total_route"]
    assert var["converged"] and opt["converged"]


def test_final_scale_is_the_same_under_unit_and_paper_normalisation() -> None:
    unit = run(e1_law(mode="varying", normalize="unit"))
    # The paper's gain s_D^2/2 ~ 6e4 here: the same path, traversed ~1e5 times faster.
    paper = run(e1_law(mode="varying", normalize="paper"), duration=0.2)
    assert unit["converged"] and paper["converged"]
    assert paper["final_scale"] == pytest.approx(unit["final_scale"], rel=1e-6)
    assert paper["cost_J"] < 1e-3 * unit["cost_J"]


def test_euler_converges_to_the_ode_solution_as_dt_shrinks() -> None:
    law = e1_law(mode="varying", max_speed=2.0)
    ref = simulate_ode(law, E1_Z0, duration=4.0, sample_dt=0.1, rtol=1e-11, atol=1e-13).z[-1]
    errors = [
        np.abs(simulate_euler(law, E1_Z0, duration=4.0, dt=dt).z[-1] - ref).max()
        for dt in (0.04, 0.02, 0.01)
    ]
    assert errors[0] > errors[1] > errors[2]
    # First order: halving dt roughly halves the error.
    assert 1.6 < errors[0] / errors[1] < 2.5 and 1.6 < errors[1] / errors[2] < 2.5


def _euler_final(duration: float, dt: float):
    return lambda law: simulate_euler(law, E1_Z0, duration=duration, dt=dt).z[-1]


@pytest.mark.parametrize("lam", [0.1, 0.4, 0.8])
def test_pi_reaches_the_requested_final_scale_within_one_percent(lam: float) -> None:
    law = e1_law(mode="final", value=lam, max_speed=10.0)
    found = final_scale_gains(law, E1_Z0, lam, simulate=_euler_final(20.0, 0.02))
    assert np.all(found.axis_gains > 0)
    final = simulate_euler(law.with_axis_gains(found.axis_gains), E1_Z0, duration=20.0, dt=0.02)
    m = run_metrics(final, law)
    assert m["final_scale"] == pytest.approx(lam, rel=0.01)
    assert m["converged"]


def test_unreachable_final_scale_is_a_clear_error() -> None:
    law = e1_law(mode="final", value=50.0, max_speed=10.0)
    with pytest.raises(FinalScaleUnreachableError, match=r"final scale 50 is unreachable"):
        final_scale_gains(law, E1_Z0, 50.0, simulate=_euler_final(10.0, 0.05))


def test_similarity_flags_a_mirror_image_only() -> None:
    from shapeform.formation.shapes import similarity_error

    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.3, 1.7]])
    rot = np.array([[0.6, -0.8], [0.8, 0.6]])
    similar = 3.0 * pts @ rot.T + [5.0, -1.0]
    mirror = similar * [1.0, -1.0]
    assert (
        similarity_error(similar, pts).error < 1e-12 and not similarity_error(similar, pts).mirrored
    )
    assert similarity_error(mirror, pts).error < 1e-12 and similarity_error(mirror, pts).mirrored
    flipped = pts.copy()
    flipped[3] = [2.3, -0.7]  # a different shape
    assert similarity_error(flipped, pts).error > 0.1
    equilateral = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    assert not similarity_error(equilateral * 2.0, equilateral).mirrored  # symmetric: no flag


def test_observed_samples_fill_gaps_forward_and_a_late_start_back_never_from_the_scenario() -> None:
    """A missing State carries the agent's previous one; before an agent's first State its
    first observed position (a vehicle 30 m from the scenario's start stays there: the
    tick-0 sample is never the scenario's initial point); an agent never seen keeps
    ``initial``; ``filled`` marks exactly the filled samples."""
    initial = np.array([[0.0, 0.0], [1.0, 2.0], [5.0, 5.0]])
    positions = {
        (0, 1): (10.0, 0.0),
        (2, 1): (12.0, 0.0),  # tick 1 missing: carried forward from tick 0
        (2, 2): (31.0, -18.0),  # went live at tick 2
        (3, 2): (31.5, -18.0),
        (9, 2): (99.0, 99.0),  # beyond ticks: ignored
    }
    z, filled = observed_samples(positions, ticks=3, initial=initial)
    assert z.shape == (4, 3, 2) and filled.shape == (4, 3)
    np.testing.assert_array_equal(z[:, 0], [[10, 0], [10, 0], [12, 0], [12, 0]])
    np.testing.assert_array_equal(z[:, 1], [[31, -18], [31, -18], [31, -18], [31.5, -18]])
    np.testing.assert_array_equal(z[:, 2], np.repeat(initial[2:], 4, axis=0))
    assert filled.tolist() == [
        [False, True, True],
        [True, True, True],
        [False, False, True],
        [True, False, True],
    ]
