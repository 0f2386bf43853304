"""The figure of a recorded run (matplotlib, Agg backend): one PNG.

Panels: the agents' trajectories with the initial and final formations (the graph's
edges drawn); the scale against time (the coordinator's Gains, and the law's Theta of
the recorded geometry); ``1/DOS = L`` on a log axis; the cumulative cost ``J``; and when
the scenario has a target, ``det I`` (log) and the target error from the Estimates; in
consensus mode each agent's relative error in ``s*`` (log; issue 17).
Kept out of ``formation/``, which stays free of plotting.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from shapeform.app.analysis.files import writable_file, write_whole  # noqa: E402
from shapeform.app.analysis.metrics import Analysis  # noqa: E402

__all__ = ["plot_run", "figure_of", "check_figure_path", "FIGURE_SUFFIXES", "DPI"]

DPI = 100
#: File name endings matplotlib writes without external programs (``.png``, ``.pdf``,
#: ``.svg``, ...); ``.pgf`` is left out: it needs a LaTeX installation.
FIGURE_SUFFIXES = frozenset(
    f".{ext}" for ext in FigureCanvasBase.get_supported_filetypes() if ext != "pgf"
)
_AGENT_COLORS = plt.get_cmap("tab10")


def _formation(
    ax: Axes, z: np.ndarray, edges: np.ndarray, *, style: str, color: str, label: str
) -> None:
    for k, (a, b) in enumerate(edges):
        ax.plot([z[a, 0], z[b, 0]], [z[a, 1], z[b, 1]], linestyle=style, color=color,
                linewidth=1.2, label=label if k == 0 else None)  # fmt: skip


def _trajectories(ax: Axes, an: Analysis) -> None:
    z, edges = an.z, an.law.graph.edges
    for i in range(z.shape[1]):
        color = _AGENT_COLORS(i % 10)
        ax.plot(z[:, i, 0], z[:, i, 1], color=color, linewidth=1.5, label=f"agent {i + 1}")
        ax.plot([z[0, i, 0]], [z[0, i, 1]], marker="o", color=color, markersize=5)
        ax.plot([z[-1, i, 0]], [z[-1, i, 1]], marker="s", color=color, markersize=5)
    _formation(ax, z[0], edges, style=":", color="grey", label="initial formation")
    _formation(ax, z[-1], edges, style="-", color="black", label="final formation")
    mission = an.recording.scenario.mission
    if mission is not None:  # the waypoints, and the centroid's path through them
        c = z.mean(axis=1)
        ax.plot(c[:, 0], c[:, 1], color="tab:purple", linewidth=1, linestyle="--",
                label="centroid")  # fmt: skip
        ax.plot([w.x for w in mission.waypoints], [w.y for w in mission.waypoints], marker="D",
                color="tab:purple", linestyle="none", markersize=6, label="waypoints")  # fmt: skip
    target = an.recording.scenario.target
    if target is not None:
        ax.plot([target.position[0]], [target.position[1]], marker="*", markersize=12,
                color="tab:red", linestyle="none", label="target")  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, m (north)")
    ax.set_ylabel("y, m (east)")
    ax.set_title("trajectories and formations")
    ax.legend(fontsize=7, loc="best")


def _scale(ax: Axes, an: Analysis) -> None:
    gains = an.gains_scale()
    if np.isfinite(gains).any():
        ax.plot(an.t, gains, color="tab:blue", label="Gains.scale (coordinator)")
    ax.plot(
        an.t, an.trajectory.scale, color="tab:orange", linestyle="--", label="law's Theta of z(k)"
    )
    ax.set_xlabel("time t, s")
    ax.set_ylabel("scale")
    ax.set_title("scale against time")
    ax.legend(fontsize=7)


def _log_series(ax: Axes, t: np.ndarray, y: np.ndarray, *, color: str, label: str) -> None:
    keep = np.isfinite(y) & (y > 0)
    if keep.any():
        ax.plot(t[keep], y[keep], color=color, label=label)
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no positive values", transform=ax.transAxes, ha="center")


def _cost(ax: Axes, an: Analysis) -> None:
    loss = an.trajectory.loss
    cumulative = np.concatenate([[0.0], np.cumsum(loss[:-1] * np.diff(an.t))])
    ax.plot(an.t, cumulative, color="tab:green")
    filtered = sorted({k for k, _ in an.recording.filtered})
    if filtered:  # a shaded band where some agent's safety filter changed its command
        dt = float(an.t[1] - an.t[0]) if len(an.t) > 1 else 0.0
        for k in filtered:
            if k < len(an.t):
                ax.axvspan(an.t[k], an.t[k] + dt, color="tab:red", alpha=0.15, linewidth=0)
        ax.plot([], [], color="tab:red", alpha=0.3, linewidth=6, label="safety filter active")
        ax.legend(fontsize=7)
    ax.set_xlabel("time t, s")
    ax.set_ylabel("J(t) = integral of L dt")
    ax.set_title(f"cumulative cost, J = {an.metrics['cost_J']:.4g}")


def _target(axes: tuple[Axes, Axes], an: Analysis) -> None:
    t, det, err = an.estimate_series()
    _log_series(axes[0], t, det, color="tab:purple", label="det I")
    axes[0].set_ylabel("det I, m^-4 rad^-4 (log)")
    axes[0].set_title("Fisher information det I")
    axes[1].plot(t, err, color="tab:red")
    axes[1].set_ylabel("|estimate - target|, m")
    axes[1].set_title("target error")
    for ax in axes:
        ax.set_xlabel("time t, s")
        if not t.size:
            ax.text(0.5, 0.5, "no Estimate recorded", transform=ax.transAxes, ha="center")


def _consensus(ax: Axes, an: Analysis) -> None:
    """Each agent's |relative error in s*| of its recorded estimate (log)."""
    err = np.abs(an.consensus_error())
    for i in range(err.shape[1]):
        ok = np.isfinite(err[:, i]) & (err[:, i] > 0)
        if ok.any():
            ax.semilogy(an.t[ok], err[ok, i], color=_AGENT_COLORS(i % 10), linewidth=1.0,
                        label=f"agent {i + 1}")  # fmt: skip
    ax.set_xlabel("time t, s")
    ax.set_ylabel("|s*_i / s* - 1| (log)")
    ax.set_title("consensus error in s*")
    if err.shape[1] <= 10:
        ax.legend(fontsize="small")


def check_figure_path(path: str | Path, *, what: str = "--plot") -> Path:
    """``path`` if a figure can be written there in a format its suffix names; else
    AnalysisError naming ``what`` and the path (before any work is done)."""
    return writable_file(Path(path), what=what, suffixes=FIGURE_SUFFIXES)


def figure_of(an: Analysis) -> Figure:
    """The figure of `an` (the caller closes it: ``plt.close(fig)``). Panels, by title:
    "trajectories and formations", "scale against time", "mismatch to the shape",
    "cumulative cost, J = ...", with a target "Fisher information det I", "target error",
    and in consensus mode "consensus error in s*"."""
    has_target = an.recording.scenario.target is not None or bool(an.recording.estimates)
    has_consensus = bool(an.recording.consensus)
    cols = 2 + has_target + has_consensus
    fig, grid = plt.subplots(2, cols, figsize=(5.2 * cols, 9.0), squeeze=False)
    flat = [ax for row in grid for ax in row]
    if has_consensus:  # the last column: the consensus error above, nothing below
        last = [grid[0][-1], grid[1][-1]]
        _consensus(last[0], an)
        last[0].grid(True, which="both", alpha=0.3)
        last[1].set_axis_off()
        flat = [ax for row in grid for ax in row[:-1]]
    _trajectories(flat[0], an)
    _scale(flat[1], an)
    if has_target:
        cost_ax, loss_ax, target_axes = flat[3], flat[4], (flat[2], flat[5])
        _target(target_axes, an)
    else:
        cost_ax, loss_ax = flat[3], flat[2]
    _log_series(loss_ax, an.t, an.trajectory.loss, color="tab:brown", label="L")
    loss_ax.set_xlabel("time t, s")
    loss_ax.set_ylabel("1/DOS = L (log)")
    loss_ax.set_title("mismatch to the shape")
    _cost(cost_ax, an)
    for ax in flat[1:]:
        ax.grid(True, which="both", alpha=0.3)
    m = an.metrics
    cut = ", file cut" if m.get("truncated") else ""
    fig.suptitle(f"{m['scenario']} ({m['scale_mode']}, {m['normalize']}), {m['ticks']} ticks{cut}")
    fig.tight_layout()
    return fig


def plot_run(an: Analysis, path: str | Path) -> Path:
    """Writes the figure of `an` to `path` (PNG, or another format its suffix names, see
    :data:`FIGURE_SUFFIXES`), whole or not at all; returns the path."""
    out = check_figure_path(path, what="figure")
    fig = figure_of(an)
    fmt = out.suffix.lower().lstrip(".")
    try:
        write_whole(out, lambda tmp: fig.savefig(tmp, dpi=DPI, format=fmt), what="figure")
    finally:
        plt.close(fig)
    return out
