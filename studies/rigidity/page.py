"""docs/RIGIDITY.md, generated from the studies' data files (``python -m studies.rigidity page``).

Every number on the page comes from ``docs/rigidity/topology.json``, ``rigid.json`` and
the run tables next to them; the derivation is :mod:`formation.rigid`'s, in words.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from studies.rigidity.data import read_csv, read_json
from studies.rigidity.derivation import DERIVATION
from studies.rigidity.plots import plot_j_vs_gprime, plot_rho, plot_rigid

__all__ = ["write_page", "verdict"]


def _num(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _ci(stat: dict[str, Any]) -> str:
    if stat["mean"] is None:
        return "-"
    ci = stat["ci95"]
    band = "" if ci is None else f" [{ci[0]:+.3f}, {ci[1]:+.3f}]"
    return f"{stat['mean']:+.3f}{band} ({stat['positive']}/{stat['instances']} > 0)"


def verdict(per_n: dict[str, Any]) -> str:
    """The conjecture's verdict in one paragraph, from the per-n statistics."""
    comparable = sum(s["pairs"]["comparable"] for s in per_n.values())
    counter = sum(s["pairs"]["counterexamples"] for s in per_n.values())
    robust = sum(s["pairs"]["robust"] for s in per_n.values())
    inst = sum(s["instances"] for s in per_n.values())
    with_robust = sum(s["instances_with_robust_counterexample"] for s in per_n.values())
    rho = "; ".join(f"n = {n}: {_ci(s['rho_J'])}" for n, s in per_n.items())
    if counter == 0:
        return (
            f"**The conjecture held in every case tested:** {comparable:,} pairs of graphs "
            f"(fewer complement edges, lower J) over {inst} instances. Mean rank correlation of "
            f"|G'| with J per instance: {rho}."
        )
    return (
        f"**The topology conjecture fails.** Of {comparable:,} comparable pairs of graphs (same "
        f"shape, same start, both runs ending in the shape, one graph with fewer complement "
        f"edges), {counter:,} ({100 * counter / comparable:.1f}%) are counterexamples - the graph "
        f"with more complement edges costs less - {robust:,} ({100 * robust / comparable:.1f}%) by "
        f"more than 5%; {with_robust} of the {inst} instances have such a robust counterexample. "
        "The number of complement edges says next to nothing about J: "
        f"the mean per-instance Spearman rho of |G'| with J [95% interval] is {rho}. Nor does it "
        "order the time to converge or the route (section 2)."
    )


def _topology_table(per_n: dict[str, Any]) -> list[str]:
    lines = [
        (
            "| n | instances | runs (shape / flip / unsettled) | rho(G', J) [95% CI] "
            "| rho, all runs | rho(G', time) | rho(G', route) | counterexample pairs [95% CI] "
            "| instances with one (> 5%) | median J rising with G' |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, s in per_n.items():
        o = s["outcomes"]
        share = s["counterexample_share"]
        ci = s["counterexample_share_ci95"]
        lines.append(
            f"| {n} | {s['instances']} | {s['runs']:,} "
            f"({o.get('similar', 0):,} / {o.get('flipped', 0):,} / "
            f"{o.get('unsettled', 0) + o.get('diverged', 0):,}) | {_ci(s['rho_J'])} | "
            f"{_ci(s['rho_J_all'])} | "
            f"{_ci(s['rho_time'])} | "
            f"{_ci(s['rho_route'])} | {_num(100 * share if share is not None else None)}%"
            f"{'' if ci is None else f' [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]'} "
            f"of {s['pairs']['comparable']:,} | "
            f"{s['instances_with_counterexample']} ({s['instances_with_robust_counterexample']}) | "
            f"{s['monotone_instances']} of {s['instances']} |"
        )
    return lines


def _checked_table(checked: list[dict[str, Any]]) -> list[str]:
    lines = [
        (
            "| n | instance | fewer: graph, G', J | more: graph, G', J | J ratio | J ratio (ODE) "
            "| scenario files |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for w in checked:
        f, m = w["fewer"], w["more"]
        stem = f"rigidity/counterexamples/n{w['n']}-i{w['instance']}"
        lines.append(
            f"| {w['n']} | {w['instance']} | {f['graph']}, {f['gprime']}, {f['cost_J']:.4g} | "
            f"{m['graph']}, {m['gprime']}, {m['cost_J']:.4g} | {w['ratio']:.3f} | "
            f"{w['ode']['ratio']:.3f} | "
            f"[fewer]({stem}-fewer.toml), [more]({stem}-more.toml) |"
        )
    return lines


def _rigid_table(summary: list[dict[str, Any]]) -> list[str]:
    lines = [
        (
            "| n | k | intact: shape / flip / unsettled | J_k / J_0 median [IQR] | time ratio "
            "| route ratio | edge lost: rigid after, kept shape "
            "| agent lost: rigid after, kept shape |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        o = s["intact"]["outcomes"]
        other = s["instances"] - o.get("similar", 0) - o.get("flipped", 0)
        q = s["cost_J_ratio_quartiles"]
        iqr = "" if q is None else f" [{q[0]:.2f}, {q[1]:.2f}]"
        e, a = s["edge-lost"], s["agent-lost"]
        lines.append(
            f"| {s['n']} | {s['extra']} | "
            f"{o.get('similar', 0)} / {o.get('flipped', 0)} / {other} | "
            f"{_num(s['cost_J_ratio_median'])}{iqr} | {_num(s['time_to_converge_ratio_median'])} | "
            f"{_num(s['total_route_ratio_median'])} | "
            f"{e['rigid_after']}, {e['kept_shape']} of {s['instances']} | "
            f"{a['rigid_after']}, {a['kept_shape']} of {s['instances']} |"
        )
    return lines


def _law(s: dict[str, Any]) -> str:
    return (
        f'varying scale, `normalize = "{s["normalize"]}"`, gain {s["gain"]:g}, no speed limit, '
        f"{s['duration']:g} s integrated with adaptive steps (Heun with step control, steps up to "
        f"{s['max_step']:g} s; J agrees with `shapeform simulate`'s ODE solver to about 1e-4)"
    )


def _load(env: dict[str, Any]) -> str:
    before, after = env["load_before"]["loadavg"], env["load_after"]["loadavg"]
    return (
        f"{env['wall_seconds'] / 60:.1f} min wall on {env['workers']} worker processes "
        f"({env['load_before']['cpus']} CPUs; load average {before[0]} / {before[1]} / {before[2]} "
        f"before, {after[0]} / {after[1]} / {after[2]} after, {env['load_before']['at']})"
    )


def _share(entry: dict[str, Any], kind: str) -> str:
    return f"{100 * entry[kind]['kept_shape'] / entry['instances']:.0f}%"


def rigid_answer(summary: list[dict[str, Any]]) -> str:
    """The rigid-graph study in one paragraph, from its per-(n, k) summary."""
    sizes = sorted({s["n"] for s in summary})
    top = max(s["extra"] for s in summary)
    by = {(s["n"], s["extra"]): s for s in summary}

    def each(kind: str, k: int) -> str:
        return ", ".join(_share(by[n, k], kind) for n in sizes)

    def spread(key: str) -> str:
        values = [by[n, top][key] for n in sizes if by[n, top][key] is not None]
        return f"{min(values):.2f}-{max(values):.2f}" if values else "-"

    return (
        f"**Rigid graphs with redundant edges** (n = {', '.join(map(str, sizes))}; each share is "
        f"per n in that order). Intact runs end in the shape in {each('intact', 0)} of instances "
        f"over the minimal graph and {each('intact', top)} with {top} redundant edges: redundancy "
        "removes most flips. After an edge is lost at 2 s the rest keep the shape in "
        f"{each('edge-lost', 0)} (minimal: the graph is left flexible) against "
        f"{each('edge-lost', top)} (k = {top}); after an agent is lost, {each('agent-lost', 0)} "
        f"against {each('agent-lost', top)}. "
        f"J itself, which sums over the graph's own edges, grows with them (median J_k / J_0 "
        f"{spread('cost_J_ratio_median')} at k = {top}) while the time to converge shrinks "
        f"(median ratio {spread('time_to_converge_ratio_median')})."
    )


def _noise_table(per_instance: list[dict[str, Any]], rows: list[dict[str, Any]]) -> list[str]:
    """Outcomes by start noise; for unsettled runs, their median shape error and distance."""
    sigma_of = {(s["n"], s["instance"]): s["sigma"] for s in per_instance}
    lines = [
        (
            "| n | start noise (m) | instances | in the shape | flipped | unsettled "
            "| unsettled: median shape error, distance |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for n, sigma in sorted({(s["n"], s["sigma"]) for s in per_instance}):
        group = [r for r in rows if r["n"] == n and sigma_of[n, r["instance"]] == sigma]
        kinds = [r["outcome"] for r in group]
        share = {k: 100 * kinds.count(k) / len(group) for k in ("similar", "flipped")}
        rest = [r for r in group if r["outcome"] in ("unsettled", "diverged")]
        err = np.median([r["shape_error"] for r in rest]) if rest else float("nan")
        dist = np.median([r["similarity_error"] for r in rest]) if rest else float("nan")
        instances = sum(1 for key, sg in sigma_of.items() if key[0] == n and sg == sigma)
        lines.append(
            f"| {n} | {sigma:g} | {instances} | {share['similar']:.0f}% | "
            f"{share['flipped']:.0f}% | {100 * len(rest) / len(group):.0f}% | "
            f"{err:.1e}, {dist:.3f} |"
        )
    return lines


def _reproduce(topo: dict[str, Any] | None, rigid: dict[str, Any] | None) -> list[str]:
    lines = ["## Reproduce", "", "```"]
    if rigid is not None:
        lines.append(
            ".venv/bin/python -m studies.rigidity rigid       # docs/rigidity/rigid*.*, then this "
            "page"
        )
    if topo is not None:
        lines.append(
            ".venv/bin/python -m studies.rigidity topology    # docs/rigidity/topology*.*, "
            "counterexamples/"
        )
    lines += [
        ".venv/bin/python -m studies.rigidity page        # this page and the figures from the "
        "data alone",
        "```",
        "",
    ]
    for name, study in (("rigid", rigid), ("topology", topo)):
        if study is not None:
            lines.append(f"* `{name}`: {_load(study['environment'])}.")
    lines += [
        "",
        "The defaults are the runs on this page (seed 21); `--workers`, `--sizes`, `--instances`,",
        (
            "`--samples`, `--duration`, `--normalize`, `--gain` change them. The same seed gives "
            "the same"
        ),
        "data whatever the number of workers. Run from the repository root (`make",
        "study-rigidity` runs both studies, `make study-rigidity-page` the page). Code:",
        "`formation/rigid.py`, `studies/rigidity/laman.py`, `studies/rigidity/batch.py`",
        "(mathematics), `studies/rigidity/*.py` (runs, statistics, figures, this page); tests:",
        "`tests/formation/test_rigid.py`, `tests/studies/test_laman.py`, `test_batch.py`,",
        "`test_rigidity.py`.",
        "",
    ]
    return lines


def write_page(data: Path, page: Path) -> list[Path]:
    """Figures into ``data`` and the page at ``page`` from whichever studies have data."""
    topo_path, rigid_path = data / "topology.json", data / "rigid.json"
    topo = read_json(topo_path) if topo_path.exists() else None
    rigid = read_json(rigid_path) if rigid_path.exists() else None
    lines = ["# Rigid graphs beyond minimal ones, and the topology conjecture", ""]
    lines += [
        "The paper's conclusion leaves two questions open besides decentralisation (issue 21):",
        "lifting the restriction to minimally rigid graphs, and its conjecture that a topology",
        "with fewer triangular complement edges always costs less. This page answers both with",
        "the project's own law and simulator. It is generated by `python -m studies.rigidity",
        "page` (studies/rigidity/page.py) from the data files in `docs/rigidity/`, which",
        "`python -m studies.rigidity rigid` and `python -m studies.rigidity topology` write; do",
        "not edit it by hand.",
        "",
        "## Short answers",
        "",
    ]
    if rigid is not None:
        lines += [rigid_answer(rigid["summary"]), ""]
    if topo is not None:
        lines += [verdict(topo["per_n"]), ""]
    lines += _reproduce(topo, rigid)
    written: list[Path] = []
    if rigid is not None:
        written.append(plot_rigid(rigid["summary"], data / "rigid.png"))
        lines += _rigid_section(rigid)
    if topo is not None:
        rows = read_csv(data / "topology-runs.csv.gz")
        written.append(plot_j_vs_gprime(rows, data / "topology-j-vs-gprime.png"))
        written.append(plot_rho(topo["per_instance"], topo["per_n"], data / "topology-rho.png"))
        lines += _topology_section(topo, rows)
    page.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [*written, page]


def _rigid_section(rigid: dict[str, Any]) -> list[str]:
    plan = rigid["plan"]
    worst = max(c["rel_diff"] for c in rigid["crosscheck"])
    s = plan["settings"]
    return [
        "## 1. Beyond minimally rigid graphs",
        "",
        'A scenario opts in with `[formation] rigidity = "rigid"` (default `"minimal"`, the',
        'paper\'s); `formation.graph.build_graph(n, edges, rigidity="rigid")` accepts any graph',
        "with `m >= 2n - 3` edges and generic rank `2n - 3`, and refuses others (`NotRigidError`).",
        "",
        DERIVATION,
        "### Measured",
        "",
        f"`python -m studies.rigidity rigid` ({_load(rigid['environment'])}). For n = "
        f"{', '.join(map(str, plan['sizes']))}, {plan['seeds']} seeded instances each (a desired "
        "shape, RMS radius 1 m, and a start: the shape moved, turned, scaled by 0.8-1.25 and "
        "perturbed by 0.1, 0.25 or 0.5 m), a random Henneberg graph and the same graph plus k "
        f"random extra edges (nested, k = {', '.join(map(str, plan['extras']))}). Law: {_law(s)}. "
        "*Edge lost*: one edge of the minimal graph (the same link for every k) is cut at "
        f"t = {plan['loss_time']:g} s; "
        "*agent lost*: one agent (the same for every k) leaves at that time and the rest go on as "
        "an n - 1 formation. *Kept the shape*: the remaining agents end similar to the remaining "
        "desired points (Procrustes distance < 0.01); *flip*: every edge length right to 1% yet at "
        "least 0.05 from similar (another realisation of the lengths); *unsettled*: neither at the "
        "end. J, time and route ratios pair each graph with the minimal graph of the same instance "
        "(both runs ending in the shape); J counts the graph's own edges, so more edges mean more "
        "terms.",
        "",
        *_rigid_table(rigid["summary"]),
        "",
        "![shape kept after a loss; J against the minimal graph](rigidity/rigid.png)",
        "",
        "Cross-check: instance 0 of each n, every k, by one `FormationLaw` per graph "
        '(`rigidity="rigid"`) and the ODE solver of `shapeform simulate`: J agrees with the '
        f"batched runs to a relative {worst:.1e}.",
        "",
    ]


def _topology_section(topo: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    plan = topo["plan"]
    s = plan["settings"]
    sizes = ", ".join(f"n = {n}: {k}" for n, k in plan["instances"].items())
    samples = ", ".join(f"{k} for n = {n}" for n, k in plan["samples"].items())
    checked = topo["checked"]
    worst = max((w["batch_vs_ode"] for w in checked), default=0.0)
    return [
        '## 2. "Fewer triangular complement edges cost less"',
        "",
        f"`python -m studies.rigidity topology` ({_load(topo['environment'])}). Instances "
        f"({sizes}) as above; "
        "for each, every labelled minimally rigid graph on the agents (n <= 6: all of them, "
        "`studies.rigidity.laman.laman_graphs`; beyond, one seeded sample of distinct Henneberg "
        f"constructions, {samples}) is run with the same law: {_law(s)}. "
        "The counts, checked in `tests/studies/test_laman.py` against a brute-force rank test "
        "of every edge subset, Laman's counting condition and OEIS A227117 up to isomorphism: "
        "6 labelled graphs for n = 4 (all with |G'| = 1), 100 for n = 5 (all |G'| = 3), 3355 for "
        "n = 6 (540 with |G'| = 5, 2815 with 6). So n = 6 is the first size with a choice of "
        "|G'| - the paper's six-agent experiment.",
        "",
        "Within an instance, a pair of graphs with |G1'| < |G2'| whose runs both ended in the "
        "shape is *comparable*; it is a *counterexample* when J1 > J2. Rho is Spearman's, per "
        "instance, averaged over instances with a seeded bootstrap 95% interval over instances.",
        "",
        *_topology_table(topo["per_n"]),
        "",
        "Where the runs end, by the start's noise. A far start often ends in a flip, another "
        "realisation of the same edge lengths. Most *unsettled* runs have every edge length nearly "
        "right yet stand a few percent (Procrustes) from the shape: nearly flexible realisations "
        "that converge slowly. Only runs that end in the shape are compared above; the column "
        "*rho, all runs* compares every finite run and tells the same.",
        "",
        *_noise_table(topo["per_instance"], rows),
        "",
        "![J against |G'|](rigidity/topology-j-vs-gprime.png)",
        "",
        "![rank correlations per instance](rigidity/topology-rho.png)",
        "",
        "### Counterexamples",
        "",
        "Every counterexample is in the data: each run's J is a row of "
        "`docs/rigidity/topology-runs.csv.gz`, so every discordant pair can be listed from it, and "
        "`topology.json` holds each instance's strongest one (`witnesses`). The strongest of each "
        "n, re-run with the adaptive ODE solver (LSODA, rtol 1e-8) and written as scenario files "
        "(reproduce one with `shapeform simulate FILE --json`: its `cost_J` is the ODE column; the "
        f"batched runs' J differs from it by at most {100 * worst:.2g}% on these runs):",
        "",
        *_checked_table(checked),
        "",
    ]
