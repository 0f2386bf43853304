"""Figures of docs/RIGIDITY.md (matplotlib, Agg), drawn from the studies' data files only.

* ``topology-j-vs-gprime.png``: J against |G'|, one panel per n, each run's J over its
  instance's median (runs that ended in the shape), boxes per |G'|.
* ``topology-rho.png``: each instance's Spearman rho between |G'| and J, the time to
  converge and the route, with the mean and its bootstrap 95% interval.
* ``rigid.png``: the share of runs that end in the shape intact and after losing an edge
  or an agent, and J against the minimal graph's, against the number of redundant edges k.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_j_vs_gprime", "plot_rho", "plot_rigid", "DPI"]

DPI = 110
_METRICS = (("rho_J", "J"), ("rho_time", "time to converge"), ("rho_route", "route"))


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def plot_j_vs_gprime(rows: list[dict[str, Any]], path: Path) -> Path:
    """J / (instance median J) against |G'| for every run that ended in the shape."""
    sizes = sorted({r["n"] for r in rows})
    fig, axes = plt.subplots(1, len(sizes), figsize=(3.6 * len(sizes), 3.8), squeeze=False)
    rng = np.random.default_rng(0)
    for ax, n in zip(axes[0], sizes, strict=True):
        ok = [r for r in rows if r["n"] == n and r["outcome"] == "similar"]
        med: dict[int, float] = {}
        for inst in {r["instance"] for r in ok}:
            med[inst] = float(np.median([r["cost_J"] for r in ok if r["instance"] == inst]))
        g = np.array([r["gprime"] for r in ok])
        y = np.array([r["cost_J"] / med[r["instance"]] for r in ok])
        classes = np.unique(g)
        ax.scatter(
            g + rng.uniform(-0.3, 0.3, g.size),
            y,
            s=2,
            alpha=0.15,
            color="tab:blue",
            rasterized=True,
        )
        ax.boxplot([y[g == c] for c in classes], positions=classes, widths=0.5, showfliers=False)
        ax.set_yscale("log")
        ax.set_xticks(classes, [str(c) for c in classes])
        ax.set_title(f"n = {n}: {len(ok)} runs, {len(med)} instances", fontsize=9)
        ax.set_xlabel("|G'| (triangular complement edges)")
    axes[0][0].set_ylabel("J / median J of the instance")
    return _save(fig, path)


def plot_rho(per_instance: list[dict[str, Any]], per_n: dict[str, Any], path: Path) -> Path:
    """Per-instance rank correlations of |G'| with J, time and route, per n."""
    sizes = sorted(int(n) for n in per_n)
    fig, axes = plt.subplots(1, len(_METRICS), figsize=(11, 3.6), sharey=True)
    rng = np.random.default_rng(1)
    for ax, (key, label) in zip(axes, _METRICS, strict=True):
        for x, n in enumerate(sizes):
            rho = [s[key] for s in per_instance if s["n"] == n and s[key] is not None]
            ax.scatter(
                x + rng.uniform(-0.15, 0.15, len(rho)), rho, s=12, alpha=0.6, color="tab:blue"
            )
            stat = per_n[str(n)][key]
            if stat["ci95"] is not None:
                lo, hi = stat["ci95"]
                ax.errorbar(
                    x + 0.3,
                    stat["mean"],
                    yerr=[[stat["mean"] - lo], [hi - stat["mean"]]],
                    fmt="o",
                    color="tab:red",
                    capsize=4,
                )
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set_xticks(range(len(sizes)), [f"n = {n}" for n in sizes])
        ax.set_title(f"Spearman rho(|G'|, {label})", fontsize=9)
    axes[0].set_ylabel("rho per instance (red: mean, 95% CI)")
    return _save(fig, path)


def plot_rigid(summary: list[dict[str, Any]], path: Path) -> Path:
    """Against k: intact runs that reach the shape, the shape kept after a loss, and J
    against the minimal graph's."""
    sizes = sorted({s["n"] for s in summary})
    panels = (
        ("intact", "intact runs that end in the shape"),
        ("edge-lost", "kept the shape after losing an edge"),
        ("agent-lost", "kept the shape after losing an agent"),
    )
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    for n in sizes:
        rows = [s for s in summary if s["n"] == n]
        k = [s["extra"] for s in rows]
        for ax, (kind, _) in zip(axes[:3], panels, strict=True):
            ax.plot(
                k,
                [s[kind]["kept_shape"] / s["instances"] for s in rows],
                marker="o",
                label=f"n = {n}",
            )
        axes[3].plot(k, [s["cost_J_ratio_median"] for s in rows], marker="o", label=f"n = {n}")
    titles = [t for _, t in panels] + ["median J_k / J_0 (same instance)"]
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xlabel("k (redundant edges)")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8)
    for ax in axes[:3]:
        ax.set_ylim(-0.03, 1.03)
    return _save(fig, path)
