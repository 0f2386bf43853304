"""The batched Euler runs of the topology study against simulate_euler + run_metrics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest
from shapeform.formation import FormationLaw, LawSpec, build_graph
from shapeform.formation.errors import FormationError
from shapeform.formation.metrics import run_metrics
from shapeform.formation.rigid import rigid_graph
from shapeform.formation.shapes import shape_from_points
from shapeform.formation.simulate import simulate_euler, simulate_ode

from studies.rigidity.batch import PairFrame, simulate_batch
from studies.rigidity.laman import henneberg_sample, laman_graphs

DT = 0.02


def _reference(n, edges, points, z0, *, normalize, max_speed, ticks):
    graph = build_graph(n, [list(e) for e in edges], check_rigidity=False)
    sbar = shape_from_points(points, graph.edges)
    law = FormationLaw(graph, sbar, LawSpec(normalize=normalize, max_speed=max_speed), z0=z0)
    traj = simulate_euler(law, z0, duration=ticks * DT, dt=DT)
    return run_metrics(traj, law, shape_points=points), traj


def _assert_same(res, i, metrics, traj) -> None:
    assert res.cost_j[i] == pytest.approx(metrics["cost_J"], rel=1e-9)
    assert res.shape_error[i] == pytest.approx(metrics["shape_error"], rel=1e-6, abs=1e-12)
    assert res.final_scale[i] == pytest.approx(metrics["final_scale"], rel=1e-9)
    expected_t = metrics["time_to_converge"]
    assert (np.isnan(res.time_to_converge[i]) and expected_t is None) or (
        res.time_to_converge[i] == pytest.approx(expected_t)
    )
    np.testing.assert_allclose(res.route_lengths[i], metrics["route_lengths"], rtol=1e-9)
    np.testing.assert_allclose(res.z_final[i], traj.z[-1], rtol=0, atol=1e-9)
    assert res.similarity_error[i] == pytest.approx(metrics["similarity_error"], abs=1e-7)
    assert res.saturation_fraction[i] == pytest.approx(float(np.mean(traj.saturated[:-1])))


@pytest.mark.parametrize(
    ("normalize", "max_speed"), [("unit", np.inf), ("size-free", np.inf), ("unit", 0.3)]
)
def test_batch_equals_one_formation_law_per_graph(normalize: str, max_speed: float) -> None:
    rng = np.random.default_rng(7)
    n = 6
    graphs = [laman_graphs(n)[k] for k in rng.choice(3355, size=5, replace=False)]
    points = rng.uniform(-1, 1, (n, 2))
    z0 = points + 0.3 * rng.standard_normal((n, 2))
    frame = PairFrame.build(n, graphs, points)
    res = simulate_batch(
        frame, z0, points, normalize=normalize, max_speed=max_speed, dt=DT, ticks=400
    )
    for i, edges in enumerate(graphs):
        metrics, traj = _reference(
            n, edges, points, z0, normalize=normalize, max_speed=max_speed, ticks=400
        )
        _assert_same(res, i, metrics, traj)


def test_batch_runs_rigid_and_flexible_graphs_with_their_own_shapes() -> None:
    # Per-graph points and starts; a redundant graph, a minimal one, one missing an edge.
    rng = np.random.default_rng(11)
    n = 7
    graphs: list[Sequence[Sequence[int]]] = [
        rigid_graph(n, 3, rng),
        list(henneberg_sample(n, 1, rng)[0]),
    ]
    graphs.append(graphs[0][1:])
    points = rng.uniform(-1, 1, (3, n, 2))
    z0 = points + 0.25 * rng.standard_normal((3, n, 2))
    frame = PairFrame.build(n, graphs, points)
    res = simulate_batch(frame, z0, points, dt=DT, ticks=300)
    for i, edges in enumerate(graphs):
        metrics, traj = _reference(
            n, edges, points[i], z0[i], normalize="unit", max_speed=np.inf, ticks=300
        )
        _assert_same(res, i, metrics, traj)


def test_a_diverging_run_is_nan_not_an_exception() -> None:
    n = 5
    points = np.random.default_rng(2).uniform(-1, 1, (n, 2))
    frame = PairFrame.build(n, laman_graphs(n)[:2], points)
    res = simulate_batch(frame, 40.0 * points, points, dt=0.5, ticks=50)  # far too stiff
    assert np.all(np.isnan(res.cost_j)) and np.all(np.isnan(res.time_to_converge))


def test_adaptive_steps_give_the_continuous_laws_cost() -> None:
    # The ODE solver (LSODA, rtol 1e-10) as the reference; Euler at 50 Hz is 5-20 % high.
    rng = np.random.default_rng(21)
    n = 6
    graphs = [laman_graphs(n)[k] for k in rng.choice(3355, size=4, replace=False)]
    points = rng.uniform(-1, 1, (n, 2))
    z0 = 1.2 * points + 0.3 * rng.standard_normal((n, 2))
    frame = PairFrame.build(n, graphs, points)
    res = simulate_batch(frame, z0, points, dt=0.1, ticks=150, integrator="adaptive")
    for i, edges in enumerate(graphs):
        graph = build_graph(n, [list(e) for e in edges])
        spec = LawSpec(max_speed=1e3)
        law = FormationLaw(graph, shape_from_points(points, graph.edges), spec, z0=z0)
        traj = simulate_ode(law, z0, duration=15.0, sample_dt=0.1, rtol=1e-10, atol=1e-12)
        assert res.cost_j[i] == pytest.approx(traj.cost_j, rel=1e-3)
        np.testing.assert_allclose(res.z_final[i], traj.z[-1], atol=1e-3)
        np.testing.assert_allclose(res.route_lengths[i], traj.route_lengths, rtol=1e-3)


def test_unknown_integrator_is_refused() -> None:
    frame = PairFrame.build(5, laman_graphs(5)[:1], np.eye(5, 2))
    with pytest.raises(FormationError, match=r"integrator must be one of \('euler', 'adaptive'\)"):
        simulate_batch(frame, np.eye(5, 2), np.eye(5, 2), dt=0.1, ticks=1, integrator="rk4")
