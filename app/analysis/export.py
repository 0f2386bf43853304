"""CSV export of a recorded run's time series (``analyze --csv DIR``).

Files (one header row each; times in s of simulated time, t = tick * dt; positions in
m, x north, y east):

* ``states.csv``: tick, t, agent, x, y, vx, vy, hold, carried_forward, log_time_ns;
* ``gains.csv``: tick, t, mode, scale, mismatch, hold, missing (the coordinator's Gains);
* ``metrics.csv``: tick, t, law_scale, loss_L, dos, cumulative_J, shape_error, saturated
  (per tick, from ``formation``);
* ``estimates.csv`` (when Estimates were recorded): tick, t, observable, x, y, fused_x,
  fused_y, det_fim, target_error;
* ``consensus.csv`` (consensus mode, issue 17): tick, t, agent, its estimate of the four
  sums s_n, s_d, sbar_r, r_sq (n x of its last round), s_star (= s_n / s_d) and
  s_star_error (relative, against s* of the recorded positions).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from shapeform.app.analysis.files import writable_dir, write_whole
from shapeform.app.analysis.metrics import Analysis
from shapeform.formation.metrics import dos_series, shape_error_series

__all__ = ["write_csv", "check_csv_dir"]


def _write(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(header)
            out.writerows(rows)

    return write_whole(path, write, what="CSV")


def _cell(value: Any) -> Any:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def _states(an: Analysis) -> Iterable[list[Any]]:
    rec = an.recording
    for k, t in enumerate(an.t):
        for i in range(an.z.shape[1]):
            s = rec.states.get((k, i + 1))
            velocity = (s.vx, s.vy, s.hold) if s is not None else ("", "", "")
            yield [k, float(t), i + 1, float(an.z[k, i, 0]), float(an.z[k, i, 1]), *velocity,
                   bool(an.filled[k, i]), rec.state_log_ns.get((k, i + 1), "")]  # fmt: skip


def _gains(an: Analysis) -> Iterable[list[Any]]:
    dt = an.recording.scenario.control.dt
    for k, g in sorted(an.recording.gains.items()):
        yield [k, k * dt, g.mode, g.scale, _cell(g.mismatch), g.hold, " ".join(map(str, g.missing))]


def _metrics(an: Analysis) -> Iterable[list[Any]]:
    traj = an.trajectory
    cumulative = np.concatenate([[0.0], np.cumsum(traj.loss[:-1] * np.diff(an.t))])
    err = shape_error_series(an.z, an.law.graph.edges, an.law.sbar)
    dos = dos_series(traj.loss)
    for k, t in enumerate(an.t):
        yield [k, float(t), float(traj.scale[k]), float(traj.loss[k]), _cell(float(dos[k])),
               float(cumulative[k]), float(err[k]), int(traj.saturated[k].sum())]  # fmt: skip


def _estimates(an: Analysis) -> Iterable[list[Any]]:
    rec = an.recording
    _, _, errors = an.estimate_series()
    ticks = sorted(k for k in rec.estimates if k < len(an.t))
    for k, err in zip(ticks, errors, strict=True):
        e = rec.estimates[k]
        yield [k, k * rec.scenario.control.dt, e.observable, _cell(e.x), _cell(e.y),
               _cell(e.fused_x), _cell(e.fused_y), _cell(e.det_fim), _cell(float(err))]  # fmt: skip


def _consensus(an: Analysis) -> Iterable[list[Any]]:
    rec = an.recording
    err = an.consensus_error()
    dt = rec.scenario.control.dt
    for (k, agent), msg in sorted(rec.consensus.items()):
        if k < len(an.t):
            n = rec.scenario.n
            s_star = msg.x[0] / msg.x[1] if msg.x[1] else math.nan
            yield [k, k * dt, agent, *(n * v for v in msg.x), _cell(s_star),
                   _cell(float(err[k, agent - 1]))]  # fmt: skip


def write_csv(an: Analysis, directory: str | Path) -> list[Path]:
    """Writes the CSV files of `an` into `directory` (created), each whole or not at all;
    returns their paths. AnalysisError names a directory that cannot be written."""
    out = writable_dir(Path(directory), what="CSV directory")
    written = [
        _write(out / "states.csv", ["tick", "t", "agent", "x", "y", "vx", "vy", "hold",
                                    "carried_forward", "log_time_ns"], _states(an)),
        _write(out / "gains.csv", ["tick", "t", "mode", "scale", "mismatch", "hold",
                                   "missing"], _gains(an)),
        _write(out / "metrics.csv", ["tick", "t", "law_scale", "loss_L", "dos", "cumulative_J",
                                     "shape_error", "saturated"], _metrics(an)),
    ]  # fmt: skip
    if an.recording.estimates:
        header = [
            "tick",
            "t",
            "observable",
            "x",
            "y",
            "fused_x",
            "fused_y",
            "det_fim",
            "target_error",
        ]
        written.append(_write(out / "estimates.csv", header, _estimates(an)))
    if an.recording.consensus:
        header = ["tick", "t", "agent", "s_n", "s_d", "sbar_r", "r_sq", "s_star", "s_star_error"]
        written.append(_write(out / "consensus.csv", header, _consensus(an)))
    return written


def check_csv_dir(directory: str | Path, *, what: str = "--csv") -> Path:
    """``directory`` if the CSV files can be written into it; else AnalysisError naming
    ``what`` (before any work is done)."""
    return writable_dir(Path(directory), what=what)
