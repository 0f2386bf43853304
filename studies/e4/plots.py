"""Figures of the E4 study (matplotlib, Agg backend): DOS and det I against time and path fraction.

One PNG per case (``e4-<normalize>-<limit>.png``): the top row against physical time, the
bottom row against the path fraction; columns DOS (log), det I at each target (log).
``e4-paths.png`` shows the agents' routes under both laws. Kept out of ``formation/``,
which stays free of plotting.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from studies.e4.study import E4Case, E4Run, E4Study  # noqa: E402

__all__ = ["COLORS", "LOG_TIME_RATIO", "plot_case", "plot_paths", "write_figures"]

COLORS = {"varying": "tab:blue", "optimal-constant": "tab:orange"}
LABELS = {"varying": "varying scale s*(z)", "optimal-constant": "optimal constant s_c*"}
#: Use a log time axis when the two laws' convergence times differ by more than this.
LOG_TIME_RATIO = 100.0
#: Plot the time row up to this multiple of the later convergence time.
TIME_MARGIN = 1.25
#: DOS is drawn up to this many decades above its initial value (it tends to infinity).
DOS_DECADES = 6.0
DPI = 110


def _curve(run: E4Run, axis: str, y: np.ndarray, end: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples up to ``end``; on the time axis t = 0 is left out (log axes) and a run that
    stopped early (it had settled) is held at its last value up to ``end``."""
    x = run.t if axis == "time" else run.path_fraction()
    keep = (x <= end) & (x > 0) if axis == "time" else x <= end
    xs, ys = x[keep], y[keep]
    if axis == "time" and x[-1] < end:
        xs, ys = np.append(xs, end), np.append(ys, y[-1])
    return xs, ys


def _panel(ax: Axes, runs: dict[str, E4Run], axis: str, series: str, end: float) -> None:
    for mode, run in runs.items():
        if series == "dos":
            ax.plot(
                *_curve(run, axis, run.dos_theta, end),
                color=COLORS[mode],
                label=f"{LABELS[mode]}: DOS at its Theta",
            )
            if mode == "optimal-constant":
                ax.plot(
                    *_curve(run, axis, run.dos_star, end),
                    color=COLORS[mode],
                    linestyle="--",
                    label="constant run: DOS at s*(z)",
                )
        else:
            ax.plot(
                *_curve(run, axis, run.det_i[series], end), color=COLORS[mode], label=LABELS[mode]
            )
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)


def _dos_limits(ax: Axes, runs: dict[str, E4Run]) -> None:
    start = min(float(run.dos_theta[0]) for run in runs.values())
    ax.set_ylim(start / 2.0, start * 10.0**DOS_DECADES)


def plot_case(study: E4Study, case: E4Case, path: Path) -> Path:
    """Write the 2 x (1 + targets) figure of one case to ``path``."""
    runs = study.runs[case.slug]
    targets = list(study.targets)
    t_end = TIME_MARGIN * max(run.window_end for run in runs.values())
    conv = [run.window_end for run in runs.values()]
    log_time = max(conv) / max(min(conv), 1e-300) > LOG_TIME_RATIO
    fig, axes = plt.subplots(
        2, 1 + len(targets), figsize=(5.0 * (1 + len(targets)), 8.0), squeeze=False
    )
    for row, axis in enumerate(("time", "path")):
        end = t_end if axis == "time" else 1.0
        for col, series in enumerate(("dos", *targets)):
            ax = axes[row][col]
            _panel(ax, runs, axis, series, end)
            if series == "dos":
                _dos_limits(ax, runs)
                ax.set_ylabel("DOS = 1/L (log)")
                ax.set_title("DOS to the equilateral shape")
            else:
                x, y = study.targets[series]
                ax.set_ylabel("det I, m^-4 rad^-4 (log)")
                ax.set_title(f"det I, {series} target ({x:g}, {y:g})")
            if axis == "time":
                ax.set_xlabel("time t, s" + (" (log)" if log_time else ""))
                if log_time:
                    ax.set_xscale("log")
            else:
                ax.set_xlabel("path fraction route(t) / route(t_conv)")
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"E4, {case.label}: varying vs constant scale")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_paths(study: E4Study, case: E4Case, path: Path) -> Path:
    """Routes of the three agents under both laws, the targets and the final triangles."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for mode, run in study.runs[case.slug].items():
        for i in range(run.z.shape[1]):
            ax.plot(
                run.z[:, i, 0],
                run.z[:, i, 1],
                color=COLORS[mode],
                label=LABELS[mode] if i == 0 else None,
            )
        final = np.vstack([run.z[-1], run.z[-1][:1]])
        ax.plot(final[:, 0], final[:, 1], color=COLORS[mode], linestyle=":")
    first = next(iter(study.runs[case.slug].values()))
    start = np.vstack([first.z[0], first.z[0][:1]])
    ax.plot(start[:, 0], start[:, 1], color="grey", linestyle=":", label="initial triangle")
    near = {
        k: v
        for k, v in study.targets.items()
        if np.hypot(*np.subtract(v, first.z[0].mean(axis=0))) < 10.0
    }
    for name, (x, y) in near.items():
        ax.plot(
            [x],
            [y],
            marker="*",
            color="tab:red",
            markersize=12,
            linestyle="none",
            label=f"{name} target",
        )
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x, m (north)")
    ax.set_ylabel("y, m (east)")
    ax.set_title(f"E4 routes, {case.label}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(study: E4Study, out: Path) -> list[Path]:
    """Every figure of the study under ``out``; returns the paths written."""
    written = [plot_case(study, case, out / f"e4-{slug}.png") for slug, case in study.cases.items()]
    first = next(iter(study.cases.values()))
    written.append(plot_paths(study, first, out / "e4-paths.png"))
    return written
