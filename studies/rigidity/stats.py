"""Statistics of the topology study: rank correlations, pair counts, counterexamples, CIs.

Within one instance (one shape, one start) the graphs are compared with each other:

* Spearman's ``rho`` between ``|G'|`` and ``J`` (and the time to converge, the route):
  positive means more complement edges go with a higher cost, the conjecture's direction.
* Pairs: every pair of graphs with ``|G1'| < |G2'|`` is *comparable*; it is *concordant*
  when ``J1 < J2`` and a *counterexample* when ``J1 > J2`` (a *robust* one when
  ``J1 > (1 + MARGIN) J2``, far beyond the integration error: ~1e-4 of J, measured in
  docs/RIGIDITY.md). Pairs count only when both runs ended in the shape (``"similar"``).

Across instances, a 95% interval of the mean ``rho`` and of the pooled counterexample share
comes from a seeded bootstrap over instances (the unit that is drawn at random).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import spearmanr

__all__ = [
    "MARGIN",
    "BOOTSTRAP_REPS",
    "spearman",
    "pair_counts",
    "strongest_counterexample",
    "bootstrap_ci",
    "summarise_instance",
    "summarise_n",
]

#: A counterexample is robust when the cheaper graph with more complement edges costs less
#: than ``1 / (1 + MARGIN)`` of the other.
MARGIN = 0.05
BOOTSTRAP_REPS = 10_000


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rho (ties at average ranks); None with fewer than 3 points or a constant."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = np.asarray(x)[ok], np.asarray(y)[ok]
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(spearmanr(x, y).statistic)


def pair_counts(g: np.ndarray, j: np.ndarray) -> dict[str, int]:
    """Comparable, concordant, counterexample and robust-counterexample pairs (see module)."""
    out = {"comparable": 0, "concordant": 0, "counterexamples": 0, "robust": 0}
    classes = np.unique(g)
    sorted_j = {c: np.sort(j[g == c]) for c in classes}
    for lo_i, lo in enumerate(classes):
        for hi in classes[lo_i + 1 :]:
            a, b = sorted_j[lo], sorted_j[hi]
            below = np.searchsorted(b, a, side="left")  # b_k < a_i: a counterexample
            above = b.size - np.searchsorted(b, a, side="right")  # b_k > a_i: concordant
            robust = np.searchsorted(b, a / (1.0 + MARGIN), side="left")
            out["comparable"] += a.size * b.size
            out["concordant"] += int(above.sum())
            out["counterexamples"] += int(below.sum())
            out["robust"] += int(robust.sum())
    return out


def strongest_counterexample(g: np.ndarray, j: np.ndarray) -> tuple[int, int, float] | None:
    """``(i_fewer, i_more, J_fewer / J_more)`` maximising the ratio over pairs with
    ``g[i_fewer] < g[i_more]``; None when no pair has a ratio above 1."""
    best = None
    for c in np.unique(g)[1:]:
        lower = np.flatnonzero(g < c)
        here = np.flatnonzero(g == c)
        i = lower[np.argmax(j[lower])]
        k = here[np.argmin(j[here])]
        ratio = float(j[i] / j[k])
        if ratio > 1.0 and (best is None or ratio > best[2]):
            best = (int(i), int(k), ratio)
    return best


def bootstrap_ci(
    values: np.ndarray, rng: np.random.Generator, *, weights: np.ndarray | None = None
) -> tuple[float, float] | None:
    """95% percentile interval of the mean of ``values`` (weighted: of sum(v)/sum(w)) over
    instances resampled with replacement; None with fewer than 2 values."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return None
    idx = rng.integers(0, values.size, size=(BOOTSTRAP_REPS, values.size))
    if weights is None:
        stats = values[idx].mean(axis=1)
    else:
        w = np.asarray(weights, dtype=float)
        stats = values[idx].sum(axis=1) / np.maximum(w[idx].sum(axis=1), 1e-300)
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return float(lo), float(hi)


def _classes(
    g: np.ndarray, j: np.ndarray, t: np.ndarray, route: np.ndarray
) -> list[dict[str, Any]]:
    return [
        {
            "gprime": int(c),
            "runs": int(np.sum(g == c)),
            "median_J": float(np.median(j[g == c])),
            "median_time": float(np.nanmedian(t[g == c]))
            if np.any(np.isfinite(t[g == c]))
            else None,
            "median_route": float(np.median(route[g == c])),
        }
        for c in np.unique(g)
    ]


def summarise_instance(result: dict[str, Any]) -> dict[str, Any]:
    """The statistics of one instance's runs (its ``run_instance`` result)."""
    g = np.array(result["gprime"])
    j = np.array(result["cost_J"], dtype=float)
    t = np.array(result["time_to_converge"], dtype=float)
    route = np.array(result["total_route"], dtype=float)
    kinds = np.array(result["outcome"])
    ok = kinds == "similar"
    classes = _classes(g[ok], j[ok], t[ok], route[ok]) if ok.any() else []
    medians = [c["median_J"] for c in classes]
    strongest = strongest_counterexample(g[ok], j[ok]) if ok.sum() > 1 else None
    idx = np.flatnonzero(ok)
    return {
        "n": result["n"],
        "instance": result["instance"],
        "sigma": result["sigma"],
        "outcomes": {k: int(np.sum(kinds == k)) for k in np.unique(kinds)},
        "rho_J_all": spearman(g, j),
        "rho_J": spearman(g[ok], j[ok]),
        "rho_time": spearman(g[ok], t[ok]),
        "rho_route": spearman(g[ok], route[ok]),
        "pairs": pair_counts(g[ok], j[ok]),
        "classes": classes,
        "monotone": len(medians) > 1 and bool(np.all(np.diff(medians) > 0)),
        "strongest": None
        if strongest is None
        else {
            "fewer": int(idx[strongest[0]]),
            "more": int(idx[strongest[1]]),
            "ratio": strongest[2],
        },
    }


def _mean_ci(values: list[float | None], rng: np.random.Generator) -> dict[str, Any]:
    v = np.array([x for x in values if x is not None], dtype=float)
    ci = bootstrap_ci(v, rng)
    return {
        "mean": float(v.mean()) if v.size else None,
        "ci95": None if ci is None else list(ci),
        "instances": int(v.size),
        "positive": int(np.sum(v > 0)),
    }


def summarise_n(summaries: list[dict[str, Any]], *, seed: int) -> dict[str, Any]:
    """Per ``n``: mean rho with bootstrap intervals, pooled pair counts, the verdict's numbers."""
    rng = np.random.default_rng([seed, 424242])
    pairs = {k: sum(s["pairs"][k] for s in summaries) for k in summaries[0]["pairs"]}
    comparable = np.array([s["pairs"]["comparable"] for s in summaries], dtype=float)
    counter = np.array([s["pairs"]["counterexamples"] for s in summaries], dtype=float)
    outcomes: dict[str, int] = {}
    for s in summaries:
        for k, v in s["outcomes"].items():
            outcomes[k] = outcomes.get(k, 0) + v
    share = pairs["counterexamples"] / pairs["comparable"] if pairs["comparable"] else None
    ci = bootstrap_ci(counter, rng, weights=comparable) if pairs["comparable"] else None
    return {
        "instances": len(summaries),
        "runs": sum(outcomes.values()),
        "outcomes": outcomes,
        "rho_J": _mean_ci([s["rho_J"] for s in summaries], rng),
        "rho_J_all": _mean_ci([s["rho_J_all"] for s in summaries], rng),
        "rho_time": _mean_ci([s["rho_time"] for s in summaries], rng),
        "rho_route": _mean_ci([s["rho_route"] for s in summaries], rng),
        "pairs": pairs,
        "counterexample_share": share,
        "counterexample_share_ci95": None if ci is None else list(ci),
        "instances_with_counterexample": sum(s["pairs"]["counterexamples"] > 0 for s in summaries),
        "instances_with_robust_counterexample": sum(s["pairs"]["robust"] > 0 for s in summaries),
        "monotone_instances": sum(bool(s["monotone"]) for s in summaries),
    }
