"""The topology conjecture, tested: does a graph with fewer triangular-complement edges cost less?

The paper (§7.2 and its conclusion) infers from four six-agent graphs that "the underlying
topology with a smaller number of triangular complement edges may always cost less during
convergence". Here, for each seeded instance (one desired shape and one initial geometry,
:mod:`studies.rigidity.common`), every minimally rigid graph on the agents (all of
them for n <= 6, :func:`studies.rigidity.laman.laman_graphs`; a seeded sample of Henneberg
constructions beyond) is run with the same varying-scale law, normalisation and gain
(:func:`studies.rigidity.batch.simulate_batch`, adaptive steps: the continuous law as
``shapeform simulate`` integrates it), and ``J``, the time to converge and the route are related to
``|G'|`` by :mod:`studies.rigidity.stats`. The conjecture as stated ("always") is a
claim about every pair of graphs: a *counterexample* is a pair with ``|G1'| < |G2'|`` and
``J1 > J2`` for the same instance; each instance's strongest one (both runs ending in the
shape) is kept with the scenario files that reproduce it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from studies.rigidity.batch import PairFrame
from studies.rigidity.common import (
    SIMILAR_TOL,
    Instance,
    Settings,
    make_instance,
    parallel_map,
    scenario_toml,
)
from studies.rigidity.laman import Graph, complement_size, henneberg_sample, laman_graphs

__all__ = [
    "ENUMERATE_UP_TO",
    "TopologyPlan",
    "DEFAULT_PLAN",
    "graphs_for",
    "run_instance",
    "run_topology",
    "outcome",
    "witness_scenarios",
]

#: Every graph is run up to this many agents (n = 7 would be 213,222 a run).
ENUMERATE_UP_TO = 6
#: A run that ends with every edge length right to this (relative shape error) and at
#: least ``FLIP_DISTANCE`` (Procrustes) from similar ended in another realisation: a flip.
FLIP_TOL = 1e-2
FLIP_DISTANCE = 0.05


@dataclass(frozen=True)
class TopologyPlan:
    """What to run: ``instances[n]`` instances of ``n`` agents; beyond
    :data:`ENUMERATE_UP_TO`, ``samples[n]`` distinct sampled graphs (the same for every
    instance of that ``n``)."""

    seed: int = 21
    settings: Settings = field(default_factory=Settings)
    instances: dict[int, int] = field(default_factory=lambda: {6: 16, 7: 12, 8: 12, 10: 6})
    samples: dict[int, int] = field(default_factory=lambda: {7: 1000, 8: 1000, 10: 600})

    def as_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "settings": self.settings.as_dict(),
            "instances": {str(n): k for n, k in self.instances.items()},
            "samples": {str(n): k for n, k in self.samples.items()},
        }


DEFAULT_PLAN = TopologyPlan()


def graphs_for(n: int, plan: TopologyPlan) -> list[Graph]:
    """Every labelled minimally rigid graph (n <= 6) or the plan's seeded sample."""
    if n <= ENUMERATE_UP_TO:
        return laman_graphs(n)
    rng = np.random.default_rng([plan.seed, n, 1_000_003])
    return henneberg_sample(n, plan.samples.get(n, 500), rng)


def outcome(shape_error: float, similarity: float) -> str:
    """How a run ended: ``"similar"`` (the agents similar to the desired points, Procrustes
    distance below ``SIMILAR_TOL``), ``"flipped"`` (every edge length right to ``FLIP_TOL``
    yet at least ``FLIP_DISTANCE`` from similar: another realisation of the lengths),
    ``"unsettled"`` (neither, at the end of the run) or ``"diverged"`` (not finite)."""
    if not (np.isfinite(shape_error) and np.isfinite(similarity)):
        return "diverged"
    if similarity < SIMILAR_TOL:
        return "similar"
    return "flipped" if shape_error < FLIP_TOL and similarity >= FLIP_DISTANCE else "unsettled"


def run_instance(task: tuple[int, int, int, Settings, list[Graph]]) -> dict[str, Any]:
    """One instance, every graph: the per-run columns (lists) and the instance itself."""
    n, index, seed, settings, graphs = task
    inst = make_instance(seed, n, index)
    started = time.perf_counter()
    res = settings.run(PairFrame.build(n, graphs, inst.points), inst.z0, inst.points)
    return {
        "n": n,
        "instance": index,
        "sigma": inst.sigma,
        "points": inst.points.tolist(),
        "z0": inst.z0.tolist(),
        "gprime": [complement_size(n, g) for g in graphs],
        "cost_J": res.cost_j.tolist(),
        "time_to_converge": res.time_to_converge.tolist(),
        "total_route": np.sum(res.route_lengths, axis=1).tolist(),
        "max_route": np.max(res.route_lengths, axis=1).tolist(),
        "shape_error": res.shape_error.tolist(),
        "similarity_error": res.similarity_error.tolist(),
        "final_scale": res.final_scale.tolist(),
        "saturation": float(np.max(res.saturation_fraction)),
        "outcome": [
            outcome(e, s) for e, s in zip(res.shape_error, res.similarity_error, strict=True)
        ],
        "seconds": time.perf_counter() - started,
    }


def run_topology(
    plan: TopologyPlan, *, workers: int, progress: Any = None
) -> tuple[dict[int, list[Graph]], list[dict[str, Any]]]:
    """Every instance of the plan, largest first (the pool stays busy): graphs and results."""
    graphs = {n: graphs_for(n, plan) for n in sorted(plan.instances)}
    tasks = [
        (n, i, plan.seed, plan.settings, graphs[n])
        for n in sorted(plan.instances, reverse=True)
        for i in range(plan.instances[n])
    ]
    results = parallel_map(run_instance, tasks, workers=workers, progress=progress)
    results.sort(key=lambda r: (r["n"], r["instance"]))
    return graphs, results


def witness_scenarios(
    witness: dict[str, Any], graphs: list[Graph], plan: TopologyPlan
) -> dict[str, str]:
    """The two scenario files (TOML text) of a counterexample: the graph with fewer
    complement edges (``"fewer"``, higher J) and the one with more (``"more"``, lower J)."""
    inst = make_instance(plan.seed, witness["n"], witness["instance"])
    out = {}
    for role in ("fewer", "more"):
        g = witness[role]
        name = f"topology-n{witness['n']}-i{witness['instance']}-g{g['graph']}"
        comment = (
            f"python -m studies.rigidity topology: n = {witness['n']}, "
            f"instance {witness['instance']}, "
            f"graph {g['graph']} (|G'| = {g['gprime']}, J = {g['cost_J']:.6g}); reproduce with "
            "`shapeform simulate FILE --json` (cost_J; its time_to_converge is at 1e-3)"
        )
        out[role] = scenario_toml(name, comment, graphs[g["graph"]], inst, plan.settings)
    return out


def instance_of(result: dict[str, Any], plan: TopologyPlan) -> Instance:
    """The instance a result came from (regenerated from the seed)."""
    return make_instance(plan.seed, result["n"], result["instance"])
