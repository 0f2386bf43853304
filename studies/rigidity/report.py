"""From the studies' runs to their data files: statistics, counterexamples, cross-checks.

:func:`topology_report` turns :func:`studies.rigidity.topology.run_topology` results into the
rows of ``topology-runs.csv.gz`` and the ``topology.json`` object; the strongest counterexamples
of each ``n`` are re-run with the ODE solver of ``shapeform simulate``
(:func:`formation.simulate.simulate_ode`, one :class:`FormationLaw` per graph), so that
they do not rest on the batch's integrator. :func:`rigid_report` summarises the rigid-graph
study per ``(n, k)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from shapeform.formation import FormationLaw, LawSpec, build_graph
from shapeform.formation.shapes import shape_from_points
from shapeform.formation.simulate import simulate_ode

from studies.rigidity.common import make_instance
from studies.rigidity.data import (
    RIGID_COLUMNS,
    TOPOLOGY_COLUMNS,
    topology_rows,
    write_csv,
    write_json,
)
from studies.rigidity.laman import Graph
from studies.rigidity.stats import summarise_instance, summarise_n
from studies.rigidity.topology import TopologyPlan, witness_scenarios

__all__ = ["CHECKED_PER_N", "topology_report", "write_topology", "rigid_summary", "write_rigid"]

#: Counterexamples per ``n`` re-run with the ODE solver and written as scenario files.
CHECKED_PER_N = 2


def _run_summary(res: dict[str, Any], g: int) -> dict[str, Any]:
    t = res["time_to_converge"][g]
    return {
        "graph": g,
        "gprime": res["gprime"][g],
        "cost_J": res["cost_J"][g],
        "time_to_converge": None if t != t else t,
        "total_route": res["total_route"][g],
        "outcome": res["outcome"][g],
    }


def _witnesses(
    results: list[dict[str, Any]], summaries: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    out = []
    for res, s in zip(results, summaries, strict=True):
        if s["strongest"] is None:
            continue
        out.append(
            {
                "n": res["n"],
                "instance": res["instance"],
                "ratio": s["strongest"]["ratio"],
                "fewer": _run_summary(res, s["strongest"]["fewer"]),
                "more": _run_summary(res, s["strongest"]["more"]),
            }
        )
    return out


def _ode_cost(n: int, edges: Graph, witness: dict[str, Any], plan: TopologyPlan) -> float:
    inst = make_instance(plan.seed, n, witness["instance"])
    graph = build_graph(n, [list(e) for e in edges])
    s = plan.settings
    spec = LawSpec(
        normalize=s.normalize,  # type: ignore[arg-type]
        gain=s.gain,
        max_speed=s.max_speed,
    )
    law = FormationLaw(graph, shape_from_points(inst.points, graph.edges), spec, z0=inst.z0)
    return simulate_ode(law, inst.z0, duration=s.duration, sample_dt=1.0 / s.rate_hz).cost_j


def _checked(
    witnesses: list[dict[str, Any]], graphs: dict[int, list[Graph]], plan: TopologyPlan
) -> list[dict[str, Any]]:
    """The strongest :data:`CHECKED_PER_N` of each n, with ODE costs and scenario files."""
    out = []
    for n in sorted({w["n"] for w in witnesses}):
        top = sorted((w for w in witnesses if w["n"] == n), key=lambda w: -w["ratio"])[
            :CHECKED_PER_N
        ]
        for w in top:
            j_fewer = _ode_cost(n, graphs[n][w["fewer"]["graph"]], w, plan)
            j_more = _ode_cost(n, graphs[n][w["more"]["graph"]], w, plan)
            out.append(
                {
                    **w,
                    "ode": {"fewer": j_fewer, "more": j_more, "ratio": j_fewer / j_more},
                    "batch_vs_ode": max(
                        abs(w["fewer"]["cost_J"] / j_fewer - 1),
                        abs(w["more"]["cost_J"] / j_more - 1),
                    ),
                    "scenarios": witness_scenarios(w, graphs[n], plan),
                }
            )
    return out


def topology_report(
    plan: TopologyPlan,
    graphs: dict[int, list[Graph]],
    results: list[dict[str, Any]],
    *,
    environment: dict[str, Any],
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``(csv_rows, topology_json)`` of a finished topology study."""
    summaries = [summarise_instance(r) for r in results]
    per_n = {
        str(n): summarise_n([s for s in summaries if s["n"] == n], seed=plan.seed)
        for n in sorted(graphs)
    }
    witnesses = _witnesses(results, summaries)
    report = {
        "plan": plan.as_dict(),
        "environment": environment,
        "graphs": {
            str(n): (
                f"studies.rigidity.laman.laman_graphs({n}) order ({len(gs)} graphs)"
                if n <= 6
                else [" ".join(f"{a}-{b}" for a, b in g) for g in gs]
            )
            for n, gs in graphs.items()
        },
        "instances": [
            {
                "n": r["n"],
                "instance": r["instance"],
                "sigma": r["sigma"],
                "seconds": round(r["seconds"], 2),
                "max_saturation": r["saturation"],
            }
            for r in results
        ],
        "per_n": per_n,
        "per_instance": summaries,
        "witnesses": witnesses,
        "checked": _checked(witnesses, graphs, plan),
    }
    return topology_rows(results), report


def write_topology(out: Path, rows: list[dict[str, Any]], report: dict[str, Any]) -> list[Path]:
    """Write the CSV, the JSON and the checked counterexamples' scenario files."""
    paths = [out / "topology-runs.csv.gz", out / "topology.json"]
    write_csv(paths[0], TOPOLOGY_COLUMNS, rows)
    write_json(paths[1], report)
    folder = out / "counterexamples"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.toml"):
        old.unlink()
    for w in report["checked"]:
        for role, text in w["scenarios"].items():
            path = folder / f"n{w['n']}-i{w['instance']}-{role}.toml"
            path.write_text(text, encoding="utf-8")
            paths.append(path)
    return paths


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _quartiles(values: list[float]) -> list[float] | None:
    return [float(q) for q in np.percentile(values, [25, 75])] if values else None


def rigid_summary(rows: list[dict[str, Any]], extras: list[int]) -> list[dict[str, Any]]:
    """Per ``(n, k)``: outcomes, J / time / route against the minimal graph (same instance,
    both runs ending in the shape), and what an edge or agent loss left."""
    table = {(r["n"], r["instance"], r["extra"], r["kind"]): r for r in rows}
    out = []
    for n in sorted({r["n"] for r in rows}):
        seeds = sorted({r["instance"] for r in rows if r["n"] == n})
        for k in extras:
            entry: dict[str, Any] = {"n": n, "extra": k, "instances": len(seeds)}
            for kind in ("intact", "edge-lost", "agent-lost"):
                runs = [table[n, i, k, kind] for i in seeds]
                kinds = [r["outcome"] for r in runs]
                entry[kind] = {
                    "outcomes": {o: kinds.count(o) for o in sorted(set(kinds))},
                    "rigid_after": sum(r["rigid_after"] for r in runs),
                    "kept_shape": kinds.count("similar"),
                    "kept_shape_if_rigid": sum(
                        r["outcome"] == "similar" for r in runs if r["rigid_after"]
                    ),
                }
            pairs = [
                (table[n, i, k, "intact"], table[n, i, 0, "intact"])
                for i in seeds
                if table[n, i, k, "intact"]["outcome"]
                == table[n, i, 0, "intact"]["outcome"]
                == "similar"
            ]
            for key in ("cost_J", "time_to_converge", "total_route"):
                ratios = [a[key] / b[key] for a, b in pairs if a[key] and b[key]]
                entry[f"{key}_ratio_median"] = _median(ratios)
                entry[f"{key}_ratio_quartiles"] = _quartiles(ratios)
            entry["paired"] = len(pairs)
            out.append(entry)
    return out


def write_rigid(out: Path, rows: list[dict[str, Any]], report: dict[str, Any]) -> list[Path]:
    paths = [out / "rigid-runs.csv", out / "rigid.json"]
    write_csv(paths[0], RIGID_COLUMNS, rows)
    write_json(paths[1], report)
    return paths
