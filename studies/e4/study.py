"""The paper's experiment E4 (§7.3), examined: DOS and det I along constant- and varying-scale
runs.

Three agents from ``(0,0), (3,1.5), (4,0)`` to an equilateral triangle
(``scenarios/paper-e4.toml``).
For each *case* (gain normalisation ``"unit"`` or ``"paper"``, speed limit or none) the study
runs the optimal-constant law and the varying-scale law in-process (:func:`simulate_ode`) and
records along each run (DESIGN.md §1):

* ``dos_theta = 1 / |R^T (r - Theta Sbar)|^2`` at the law's own scale (``s_c*`` or ``s*(z)``):
  the paper's DOS (eq. distance), whose integral of the inverse is ``J`` (eq. myJ0);
* ``dos_star`` = :func:`formation.localization.dos_equilateral`, the DOS at the best scale
  ``s*(z)`` (shape only; it still grows as length^-6, so a smaller triangle scores higher);
* ``shape_err = |r - s Sbar| / |r|`` at the best-fit scale (size-free, dimensionless);
* ``det I`` (:func:`formation.localization.fisher_determinant`) for each target.

The two runs of a case are compared on two axes: *physical time* over ``[0, max(t_conv)]``
(time-weighted), and the *path fraction* ``route(t) / route(t_conv)`` in ``[0, 1]`` (a
reparametrisation-free axis: ``"paper"`` only rescales time, so without a speed limit it
gives the same path as ``"unit"``). ``t_conv`` is when the shape error stays below
:data:`CONVERGED_TOL`. Comparisons use the right end of every interval, so the shared
initial geometry does not count as a tie.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from shapeform.formation import FormationLaw
from shapeform.formation.localization import dos_equilateral, fisher_determinant
from shapeform.formation.metrics import CONVERGED_TOL, dos_series, shape_error_series
from shapeform.formation.simulate import simulate_ode
from shapeform.protocols.vocabulary import Normalization, ScaleMode
from shapeform.scenario import Scenario

from shapeform.errors import UsageError

__all__ = [
    "AXES",
    "MODES",
    "E4Case",
    "E4Run",
    "E4Comparison",
    "E4Study",
    "default_cases",
    "run_case",
    "compare",
    "run_study",
]

MODES: tuple[ScaleMode, ...] = ("varying", "optimal-constant")
AXES = ("time", "path")
#: A run counts as settled for the horizon search when its final shape error is below this.
SETTLED_TOL = 1e-6
_PATH_GRID = 1001


@dataclass(frozen=True)
class E4Case:
    """One set-up: ``normalize`` of the varying law, per-agent ``max_speed`` (inf: none)."""

    normalize: Normalization
    max_speed: float

    @property
    def label(self) -> str:
        limit = (
            "no speed limit" if math.isinf(self.max_speed) else f"max_speed {self.max_speed:g} m/s"
        )
        return f'normalize="{self.normalize}", {limit}'

    @property
    def slug(self) -> str:
        limit = "free" if math.isinf(self.max_speed) else f"sat{self.max_speed:g}"
        return f"{self.normalize}-{limit}"


@dataclass(frozen=True, eq=False)
class E4Run:
    """One law's run. Arrays are (K,) over samples ``t`` (s); ``det_i`` maps target name to (K,)."""

    mode: ScaleMode
    t: np.ndarray
    z: np.ndarray  # (K, 3, 2) m
    dos_theta: np.ndarray
    dos_star: np.ndarray
    shape_err: np.ndarray
    det_i: dict[str, np.ndarray]
    route: np.ndarray  # cumulative total route, m
    t_conv: float | None
    cost_j: float
    final_scale: float

    @property
    def window_end(self) -> float:
        """``t_conv``, or the last sample time when the run did not converge."""
        return float(self.t[-1]) if self.t_conv is None else self.t_conv

    def path_fraction(self) -> np.ndarray:
        """(K,) ``route(t) / route(window_end)`` (may exceed 1 after convergence)."""
        total = float(np.interp(self.window_end, self.t, self.route))
        return self.route / total if total > 0 else np.zeros_like(self.route)


@dataclass(frozen=True)
class E4Comparison:
    """Fractions of an axis where the varying run beats the constant one (v > c)."""

    case: str
    axis: str
    dos_theta: float  # fraction with DOS_theta,v > DOS_theta,c
    dos_star: float  # fraction with DOS*_v > DOS*_c
    shape_err: float  # fraction with shape_err_v < shape_err_c
    det_i: dict[str, float]  # target name -> fraction with det I_v > det I_c
    dos_theta_lost_at: float | None  # first axis value where DOS_theta,v <= DOS_theta,c


@dataclass(frozen=True, eq=False)
class E4Study:
    """Everything the figures and docs/E4.md need."""

    targets: dict[str, tuple[float, float]]
    sigma_rad: float
    runs: dict[str, dict[str, E4Run]]  # case slug -> mode -> run
    cases: dict[str, E4Case]
    comparisons: list[E4Comparison]

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (no arrays)."""
        cases = {}
        for slug, case in self.cases.items():
            runs = self.runs[slug]
            cases[slug] = {
                "label": case.label,
                "normalize": case.normalize,
                "max_speed": None if math.isinf(case.max_speed) else case.max_speed,
                "runs": {mode: _run_summary(run) for mode, run in runs.items()},
            }
        return {
            "targets": {k: list(v) for k, v in self.targets.items()},
            "sigma_rad": self.sigma_rad,
            "converged_tol": CONVERGED_TOL,
            "cases": cases,
            "comparisons": [vars(c) for c in self.comparisons],
        }


def _run_summary(run: E4Run) -> dict[str, Any]:
    return {
        "cost_J": run.cost_j,
        "t_conv": run.t_conv,
        "final_scale": run.final_scale,
        "total_route": float(run.route[-1]),
        "det_I_final": {k: float(v[-1]) for k, v in run.det_i.items()},
    }


def default_cases(scenario: Scenario) -> list[E4Case]:
    """Both normalisations, without a speed limit (the paper's law) and with the scenario's."""
    limit = scenario.control.law.max_speed
    return [E4Case(norm, speed) for speed in (math.inf, limit) for norm in ("unit", "paper")]


def _t_conv(t: np.ndarray, err: np.ndarray) -> float | None:
    above = np.flatnonzero(err >= CONVERGED_TOL)
    if above.size == 0:
        return float(t[0])
    last = int(above[-1])
    return float(t[last + 1]) if last + 1 < len(t) else None


def _horizon_guess(law: FormationLaw, z0: np.ndarray, duration: float) -> float:
    """``duration`` scaled by how much faster this law starts than the constant law."""
    const = FormationLaw(law.graph, law.sbar, replace(law.spec, mode="optimal-constant"), z0=z0)
    speeds = []
    for candidate in (law, const):
        _, w = candidate.weights(z0)
        speeds.append(float(np.max(np.linalg.norm(candidate.velocity(z0, w)[0], axis=1))))
    return duration * min(1.0, speeds[1] / speeds[0])


def run_case(
    scenario: Scenario,
    case: E4Case,
    mode: ScaleMode,
    targets: dict[str, tuple[float, float]],
    *,
    sigma_rad: float,
    duration: float,
    samples: int,
    max_doublings: int,
) -> E4Run:
    """Simulate one law; the horizon starts at ``duration`` (scaled to the law's speed) and
    doubles, at most ``max_doublings`` times, until the shape error settles below SETTLED_TOL."""
    spec = replace(
        scenario.control.law,
        mode=mode,
        value=None,
        normalize=case.normalize,
        max_speed=case.max_speed,
    )
    law = FormationLaw(scenario.graph, scenario.shape_sq, spec, z0=scenario.initial)
    horizon = _horizon_guess(law, scenario.initial, duration)
    for attempt in range(max_doublings + 1):
        traj = simulate_ode(
            law, scenario.initial, duration=horizon, sample_dt=horizon / (samples - 1)
        )
        err = shape_error_series(traj.z, law.graph.edges, law.sbar)
        if err[-1] < SETTLED_TOL or attempt == max_doublings:
            break
        horizon *= 2.0
    steps = np.linalg.norm(np.diff(traj.z, axis=0), axis=2).sum(axis=1)
    det_i = {
        name: np.array(
            [fisher_determinant(z, np.asarray(p, dtype=float), sigma_rad) for z in traj.z]
        )
        for name, p in targets.items()
    }
    return E4Run(
        mode=mode,
        t=traj.t,
        z=traj.z,
        dos_theta=dos_series(traj.loss),
        dos_star=np.array([dos_equilateral(z) for z in traj.z]),
        shape_err=err,
        det_i=det_i,
        route=np.concatenate([[0.0], np.cumsum(steps)]),
        t_conv=_t_conv(traj.t, err),
        cost_j=traj.cost_j,
        final_scale=float(traj.scale[-1]),
    )


def _log_interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Interpolate positive ``fp`` in log space (inf clipped to the largest float); holds ends."""
    logs = np.log(np.clip(fp, np.finfo(float).tiny, np.finfo(float).max))
    return np.exp(np.interp(x, xp, logs))


def _series(run: E4Run, name: str) -> np.ndarray:
    return run.det_i[name] if name in run.det_i else getattr(run, name)


def _axis(axis: str, v: E4Run, c: E4Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(grid, abscissa of v, abscissa of c) on ``axis``."""
    if axis == "time":
        end = max(v.window_end, c.window_end)
        grid = np.union1d(v.t[v.t <= end], c.t[c.t <= end])
        return grid, v.t, c.t
    if axis == "path":
        pv, pc = np.maximum.accumulate(v.path_fraction()), np.maximum.accumulate(c.path_fraction())
        return np.linspace(0.0, 1.0, _PATH_GRID), pv, pc
    raise UsageError(f"axis must be one of {AXES}, found {axis!r}")


def _fraction(grid: np.ndarray, better: np.ndarray) -> float:
    """Length-weighted fraction of ``grid`` intervals whose right end has ``better``."""
    widths = np.diff(grid)
    return float(np.sum(widths * better[1:]) / np.sum(widths)) if widths.sum() > 0 else math.nan


def compare(case: E4Case, axis: str, v: E4Run, c: E4Run) -> E4Comparison:
    """Where on ``axis`` the varying run ``v`` beats the constant run ``c``."""
    grid, xv, xc = _axis(axis, v, c)

    def on_grid(run: E4Run, x: np.ndarray, name: str) -> np.ndarray:
        return _log_interp(grid, x, _series(run, name))

    wins = {
        name: on_grid(v, xv, name) > on_grid(c, xc, name)
        for name in ("dos_theta", "dos_star", *v.det_i)
    }
    wins["shape_err"] = on_grid(v, xv, "shape_err") < on_grid(c, xc, "shape_err")
    lost = np.flatnonzero(~wins["dos_theta"][1:])
    return E4Comparison(
        case=case.slug,
        axis=axis,
        dos_theta=_fraction(grid, wins["dos_theta"]),
        dos_star=_fraction(grid, wins["dos_star"]),
        shape_err=_fraction(grid, wins["shape_err"]),
        det_i={name: _fraction(grid, wins[name]) for name in v.det_i},
        dos_theta_lost_at=float(grid[lost[0] + 1]) if lost.size else None,
    )


def run_study(
    scenario: Scenario,
    targets: dict[str, tuple[float, float]],
    *,
    cases: list[E4Case] | None = None,
    duration: float = 3.0,
    samples: int = 2001,
    max_doublings: int = 6,
) -> E4Study:
    """Run every case and both laws; compare them on both axes. ``sigma`` from ``[target]``."""
    if scenario.n != 3:
        raise UsageError(f"E4 needs a 3-agent scenario, {scenario.source} has {scenario.n} agents")
    if samples < 3:
        raise UsageError(f"samples must be >= 3, found {samples}")
    sigma = math.radians(scenario.target.bearing_noise_deg if scenario.target else 1.0)
    chosen = cases if cases is not None else default_cases(scenario)
    runs: dict[str, dict[str, E4Run]] = {}
    comparisons: list[E4Comparison] = []
    for case in chosen:
        runs[case.slug] = {
            mode: run_case(
                scenario,
                case,
                mode,
                targets,
                sigma_rad=sigma,
                duration=duration,
                samples=samples,
                max_doublings=max_doublings,
            )
            for mode in MODES
        }
        v, c = runs[case.slug]["varying"], runs[case.slug]["optimal-constant"]
        comparisons.extend(compare(case, axis, v, c) for axis in AXES)
    return E4Study(
        targets=dict(targets),
        sigma_rad=sigma,
        runs=runs,
        cases={case.slug: case for case in chosen},
        comparisons=comparisons,
    )
