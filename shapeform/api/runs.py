"""In-process runs and recordings as objects: ``simulate``, ``scan`` and ``analyze``
(DESIGN.md §1, §3). Each ``metrics`` is the object the command prints with ``--json``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from shapeform.api.figures import run_figure, saved
from shapeform.api.scenarios import ScenarioLike, ScenarioSpec, load, warn
from shapeform.app.reference import reference_run, scan_scales, startup_warning
from shapeform.errors import UsageError
from shapeform.formation.simulate import Trajectory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from shapeform.app.analysis import Analysis
    from shapeform.formation import FormationLaw

__all__ = ["Integrator", "Simulation", "simulate", "Scan", "scan", "Recording"]

Integrator = Literal["ode", "euler"]


@dataclass(frozen=True)
class Simulation:
    """An in-process reference run, as ``shapeform simulate`` (DESIGN.md §1, §3).

    ``metrics`` is the ``--json`` object; t : (K+1,) s; z : (K+1, n, 2) m; scale : (K+1,)
    the law's Theta; loss : (K+1,) L = 1/DOS; ``warning``: the gain advice, if any.
    """

    spec: ScenarioSpec
    law: FormationLaw = field(repr=False)
    trajectory: Trajectory = field(repr=False)
    metrics: dict[str, Any] = field(repr=False)
    warning: str | None = None

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t

    @property
    def z(self) -> np.ndarray:
        return self.trajectory.z

    @property
    def scale(self) -> np.ndarray:
        return self.trajectory.scale

    @property
    def loss(self) -> np.ndarray:
        return self.trajectory.loss

    def to_json(self) -> str:
        """The line ``shapeform simulate --json`` prints."""
        return json.dumps(self.metrics)

    def plot(self, path: str | Path | None = None) -> Figure:
        """Trajectories and formations, scale, 1/DOS and J against time (saved to ``path``)."""
        title = f"{self.spec.name} ({self.metrics['scale_mode']}, {self.trajectory.integrator})"
        return run_figure(self, title=title, path=path)


def simulate(
    scenario: ScenarioLike, /, *, integrator: Integrator = "ode", **changes: Any
) -> Simulation:
    """``shapeform simulate``: the scenario (with ``changes``) run in-process, by the ODE
    solver or Euler at ``1/rate_hz`` (the law the lockstep runtime executes)."""
    spec = load(scenario, **changes)
    law, traj, metrics = reference_run(spec.scenario, integrator=integrator)
    warning = startup_warning(law, spec.scenario)
    warn(warning)
    return Simulation(spec, law, traj, metrics, warning)


@dataclass(frozen=True)
class Scan:
    """``shapeform scan``: the cost J_c per constant scale, next to J_v and s_c* (DESIGN.md §1,
    E1). ``metrics`` is the ``--json`` object; the arrays are its ``constant`` rows."""

    spec: ScenarioSpec
    metrics: dict[str, Any] = field(repr=False)

    def _column(self, key: str) -> np.ndarray:
        return np.array([row[key] for row in self.metrics["constant"]], dtype=float)

    @property
    def scales(self) -> np.ndarray:
        return self._column("scale")

    @property
    def cost_J(self) -> np.ndarray:  # the paper's J
        return self._column("cost_J")

    @property
    def total_route(self) -> np.ndarray:
        return self._column("total_route")

    def to_json(self) -> str:
        """The line ``shapeform scan --json`` prints."""
        return json.dumps(self.metrics)

    def plot(self, path: str | Path | None = None) -> Figure:
        """J_c against s_c, with J_v and s_c* marked (saved to ``path``)."""
        from matplotlib.figure import Figure

        m = self.metrics
        fig = Figure(figsize=(6.0, 4.0), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(self.scales, self.cost_J, marker="o", label="J_c (constant scale)")
        ax.axhline(m["J_v"], color="tab:orange", linestyle="--", label="J_v (varying scale)")
        ax.axvline(m["optimal_constant_scale"], color="grey", linestyle=":", label="s_c*")
        ax.set(xlabel="constant scale s_c", ylabel="cost J", title=f"scan {m['scenario']}")
        ax.legend()
        return saved(fig, path)


def scan(
    scenario: ScenarioLike,
    /,
    scales: str | Sequence[float] = "0.1:0.9:0.1",
    *,
    integrator: Integrator = "ode",
    **changes: Any,
) -> Scan:
    """``shapeform scan``: ``scales`` as ``"START:STOP:STEP"`` (STOP included) or numbers."""
    from shapeform.app.reference import parse_range

    spec = load(scenario, **changes)
    values = parse_range(scales) if isinstance(scales, str) else [float(s) for s in scales]
    if not values:
        raise UsageError("scales: expected at least one scale, found none")
    result = scan_scales(lambda s: spec.replace(scale=s).scenario, values, integrator=integrator)
    return Scan(spec, result)


class Recording:
    """A recorded run (MCAP) read back, as ``shapeform analyze`` (DESIGN.md §3 MCAP).

    ``metrics`` is the ``--json`` object; t : (K+1,) s and z : (K+1, n, 2) m the agents'
    States per tick up to the last complete one, ``filled`` (K+1, n) True where one was
    carried forward; ``spec`` the stored scenario (simulate it to compare); ``notice`` says
    where a file was cut, or is None. AnalysisError for a file that is no shapeform run.
    """

    def __init__(self, path: str | Path) -> None:
        from shapeform.app.analysis import AnalysisError, analyze_run, load_recording

        self.path = Path(path)
        if not self.path.is_file():
            raise AnalysisError(f"{self.path}: no such recording")
        recording = load_recording(self.path)
        self.notice: str | None = recording.run.cut_notice()
        self.analysis: Analysis = analyze_run(recording)
        self.spec = ScenarioSpec(recording.scenario)
        self.metrics: dict[str, Any] = self.analysis.metrics
        self.t: np.ndarray = self.analysis.t
        self.z: np.ndarray = self.analysis.z
        self.filled: np.ndarray = self.analysis.filled
        self.trajectory: Trajectory = self.analysis.trajectory

    def to_json(self) -> str:
        """The line ``shapeform analyze --json`` prints."""
        return json.dumps(self.metrics)

    def plot(self, path: str | Path | None = None) -> Figure:
        """As :meth:`Simulation.plot`, with the coordinator's Gains.scale, and det I and the
        target error of the Estimates when there are any."""
        an = self.analysis
        estimates = an.estimate_series() if an.recording.estimates else None
        title = f"{self.spec.name} ({self.metrics['scale_mode']}, recorded)"
        return run_figure(self, title=title, path=path, gains=an.gains_scale(), estimates=estimates)

    def __repr__(self) -> str:
        return f"<Recording {str(self.path)!r}: {self.spec.name}, {self.metrics['ticks']} ticks>"
