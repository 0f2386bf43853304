"""Rigid graphs with redundant edges, measured (issue 21 part 1, docs/RIGIDITY.md).

For each ``n`` and seeded instance (:mod:`studies.rigidity.common`): a random
minimally rigid graph (Henneberg) and the same graph with ``k`` extra random edges, nested
(``k = 1`` is contained in ``k = 2``, ...), all run to the same shape from the same start
with the same law. Three runs per graph: *intact*; *edge lost*, one edge of the minimal
graph (the same link for every ``k``) gone at ``loss_time``; *agent lost*, one agent (the
same for every ``k``) gone at ``loss_time``, the rest going on as an ``n - 1`` formation.
A run *keeps the shape* when it ends with the remaining agents similar to the remaining
desired points (Procrustes distance below ``SIMILAR_TOL``). Runs use
:func:`studies.rigidity.batch.simulate_batch` (adaptive steps); a few are re-run with one
:class:`formation.control.FormationLaw` per graph (``rigidity="rigid"``) and the ODE
solver as a cross-check.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from shapeform.formation import FormationLaw, LawSpec, build_graph, henneberg_graph
from shapeform.formation.metrics import run_metrics
from shapeform.formation.rigid import is_rigid, without_agent, without_edges
from shapeform.formation.shapes import shape_from_points
from shapeform.formation.simulate import simulate_ode

from studies.rigidity.batch import BatchResult, PairFrame
from studies.rigidity.common import Settings, make_instance, parallel_map
from studies.rigidity.topology import outcome

__all__ = ["RigidPlan", "DEFAULT_RIGID_PLAN", "Case", "cases_for", "run_rigid_n", "run_rigid"]

KINDS = ("intact", "edge-lost", "agent-lost")


@dataclass(frozen=True)
class RigidPlan:
    """``seeds`` instances of each size in ``sizes``, each with ``extras`` redundant edges."""

    seed: int = 21
    settings: Settings = field(default_factory=Settings)
    sizes: tuple[int, ...] = (6, 8, 10)
    extras: tuple[int, ...] = (0, 1, 2, 3, 5)
    seeds: int = 24
    loss_time: float = 2.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "settings": self.settings.as_dict(),
            "sizes": list(self.sizes),
            "extras": list(self.extras),
            "seeds": self.seeds,
            "loss_time": self.loss_time,
        }


DEFAULT_RIGID_PLAN = RigidPlan()


@dataclass(frozen=True)
class Case:
    """One instance's graphs: ``base`` (minimal) and ``extra`` edges, the lost edge (index
    into ``base``) and the lost agent."""

    n: int
    index: int
    base: list[list[int]]
    extra: list[list[int]]
    lost_edge: int
    lost_agent: int

    def edges(self, k: int) -> np.ndarray:
        return np.array(self.base + self.extra[:k], dtype=np.int64)


def cases_for(plan: RigidPlan, n: int) -> list[Case]:
    """The seeded graphs of every instance of ``n`` agents."""
    out = []
    for index in range(plan.seeds):
        rng = np.random.default_rng([plan.seed, n, index, 7])
        base = henneberg_graph(n, rng)
        have = {frozenset(e) for e in base}
        missing = [
            [a, b] for a in range(n) for b in range(a + 1, n) if frozenset((a, b)) not in have
        ]
        pick = rng.choice(len(missing), size=max(plan.extras), replace=False)
        extra = [missing[int(p)] for p in pick]
        out.append(Case(n, index, base, extra, int(rng.integers(len(base))), int(rng.integers(n))))
    return out


def _batch(
    n: int,
    edge_sets: list[np.ndarray],
    points: np.ndarray,
    z0: np.ndarray,
    settings: Settings,
    duration: float,
) -> BatchResult:
    frame = PairFrame.build(n, [e.tolist() for e in edge_sets], points)
    return settings.run(frame, z0, points, duration)


def _rows(
    kind: str,
    keys: list[tuple[Case, int]],
    res: BatchResult,
    extra_j: np.ndarray,
    rigid: list[bool],
    offset: float,
) -> list[dict[str, Any]]:
    rows = []
    for b, (case, k) in enumerate(keys):
        t = res.time_to_converge[b]
        rows.append(
            {
                "n": case.n,
                "instance": case.index,
                "extra": k,
                "kind": kind,
                "rigid_after": rigid[b],
                "outcome": outcome(res.shape_error[b], res.similarity_error[b]),
                "cost_J": float(extra_j[b] + res.cost_j[b]),
                "time_to_converge": None if not np.isfinite(t) else float(t + offset),
                "total_route": float(np.sum(res.route_lengths[b])),
                "shape_error": float(res.shape_error[b]),
                "similarity_error": float(res.similarity_error[b]),
            }
        )
    return rows


def run_rigid_n(task: tuple[int, RigidPlan]) -> list[dict[str, Any]]:
    """Every run of ``n`` agents: intact, edge lost and agent lost, for each ``k``."""
    n, plan = task
    s = plan.settings
    keys = [(c, k) for c in cases_for(plan, n) for k in plan.extras]
    insts = [make_instance(plan.seed, n, c.index) for c, _ in keys]
    points = np.array([i.points for i in insts])
    z0 = np.array([i.z0 for i in insts])
    edge_sets = [c.edges(k) for c, k in keys]
    intact = _batch(n, edge_sets, points, z0, s, s.duration)
    rows = _rows("intact", keys, intact, np.zeros(len(keys)), [True] * len(keys), 0.0)
    rest = s.duration - plan.loss_time
    before = _batch(n, edge_sets, points, z0, s, plan.loss_time)
    lost = [
        without_edges(e, np.ones(len(e)), [c.lost_edge])[0]
        for e, (c, _) in zip(edge_sets, keys, strict=True)
    ]
    after = _batch(n, lost, points, before.z_final, s, rest)
    rigid = [is_rigid(n, e) for e in lost]
    rows += _rows("edge-lost", keys, after, before.cost_j, rigid, plan.loss_time)
    gone = [
        without_agent(e, np.ones(len(e)), n, c.lost_agent)
        for e, (c, _) in zip(edge_sets, keys, strict=True)
    ]
    kept = [g[2] for g in gone]
    after = _batch(
        n - 1,
        [g[0] for g in gone],
        np.array([p[k] for p, k in zip(points, kept, strict=True)]),
        np.array([z[k] for z, k in zip(before.z_final, kept, strict=True)]),
        s,
        rest,
    )
    rigid = [is_rigid(n - 1, g[0]) for g in gone]
    rows += _rows("agent-lost", keys, after, before.cost_j, rigid, plan.loss_time)
    return rows


def crosscheck(plan: RigidPlan, n: int) -> list[dict[str, Any]]:
    """Instance 0 of ``n`` agents, intact, each ``k``: ``J`` by one FormationLaw per graph
    (``build_graph(..., rigidity="rigid")``, the ODE solver of ``shapeform simulate``)
    against the batch."""
    case = cases_for(plan, n)[0]
    inst = make_instance(plan.seed, n, 0)
    s = plan.settings
    out = []
    for k in plan.extras:
        edges = case.edges(k)
        graph = build_graph(n, edges.tolist(), rigidity="rigid")
        spec = LawSpec(
            normalize=s.normalize,  # type: ignore[arg-type]
            gain=s.gain,
            max_speed=s.max_speed,
        )
        law = FormationLaw(graph, shape_from_points(inst.points, graph.edges), spec, z0=inst.z0)
        traj = simulate_ode(law, inst.z0, duration=s.duration, sample_dt=1.0 / s.rate_hz)
        j_law = run_metrics(traj, law, shape_points=inst.points)["cost_J"]
        j_batch = float(_batch(n, [edges], inst.points, inst.z0, s, s.duration).cost_j[0])
        out.append(
            {
                "n": n,
                "extra": k,
                "J_law": j_law,
                "J_batch": j_batch,
                "rel_diff": abs(j_batch - j_law) / j_law,
            }
        )
    return out


def run_rigid(
    plan: RigidPlan, *, workers: int, progress: Any = None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """All sizes (in parallel) and the cross-checks: ``(rows, crosschecks)``."""
    per_n = parallel_map(
        run_rigid_n, [(n, plan) for n in plan.sizes], workers=workers, progress=progress
    )
    checks = [c for n in plan.sizes for c in crosscheck(plan, n)]
    return [row for rows in per_n for row in rows], checks
