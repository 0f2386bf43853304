"""The metrics of a recorded run: the same JSON object as ``simulate`` and ``up``.

The agents' States of tick ``k`` make ``z(k)`` (DESIGN.md §2, tick protocol). The run
is analysed up to the last tick with every agent's State (for a cut file: the cut); a
State missing before that is carried forward from the agent's previous one (before its
first, back from that first: ``formation.simulate.observed_samples``), as the launcher's
observer does, and counted in ``missing_states``.
``formation.simulate.trajectory_from_samples`` and ``formation.metrics.run_metrics`` then
compute everything (integrator ``"recorded"``). With Estimate messages (or a target) the
target keys are added from the last Estimate by ``localizer.metrics.target_metrics``, as
``up`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapeform.app.analysis.errors import AnalysisError
from shapeform.app.analysis.recording import Recording
from shapeform.app.flights import vehicle_problems
from shapeform.app.reference import consensus_metrics, guided_metrics, guided_series
from shapeform.formation import FormationLaw
from shapeform.formation.consensus import scale_estimate_error
from shapeform.formation.metrics import run_metrics
from shapeform.formation.simulate import Trajectory, observed_samples, trajectory_from_samples
from shapeform.localizer.metrics import target_metrics
from shapeform.scenario.law import law_for

__all__ = ["Analysis", "analyze_run", "last_complete_tick", "samples", "INTEGRATOR"]

INTEGRATOR = "recorded"


@dataclass(frozen=True)
class Analysis:
    """A recording with its samples, trajectory and metrics.

    t : (K+1,) s; z : (K+1, n, 2) m; filled : (K+1, n) True where a State was carried forward.
    """

    recording: Recording
    law: FormationLaw
    t: np.ndarray
    z: np.ndarray
    filled: np.ndarray
    trajectory: Trajectory
    metrics: dict[str, Any]

    @property
    def ticks(self) -> np.ndarray:
        return np.arange(len(self.t))

    def gains_scale(self) -> np.ndarray:
        """(K+1,) Gains.scale of each tick; NaN where no Gains was recorded."""
        g = self.recording.gains
        return np.array([g[k].scale if k in g else np.nan for k in range(len(self.t))])

    def consensus_error(self) -> np.ndarray:
        """(K+1, n) each agent's relative error in ``s*`` (its recorded estimate of the tick
        against ``s*`` of the recorded positions, issue 17); NaN where none was recorded."""
        return consensus_errors(self.recording, self.z)

    def estimate_series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, det I, target error)`` of the recorded Estimates up to the last tick (NaN
        where unobservable, or without a target)."""
        rec = self.recording
        target = rec.scenario.target
        ticks = sorted(k for k in rec.estimates if k < len(self.t))
        det = np.array([_finite(rec.estimates[k].det_fim) for k in ticks])
        pos = None if target is None else (target.position[0], target.position[1])
        err = np.array(
            [_finite(target_metrics(rec.estimates[k], pos)["target_error"]) for k in ticks]
        )
        return np.array(ticks, dtype=float) * rec.scenario.control.dt, det, err


def _finite(value: float | None) -> float:
    return float(value) if value is not None and math.isfinite(value) else math.nan


def last_complete_tick(rec: Recording) -> int:
    """Highest tick with every agent's State; AnalysisError if there is none."""
    n = rec.scenario.n
    per_tick: dict[int, int] = {}
    for tick, _agent in rec.states:
        per_tick[tick] = per_tick.get(tick, 0) + 1
    complete = [k for k, count in per_tick.items() if count == n]
    if not complete:
        seen = f"ticks {min(per_tick)}..{max(per_tick)}" if per_tick else "no State at all"
        raise AnalysisError(
            f"{rec.run.path}: no tick has the State of all {n} agents of scenario "
            f"{rec.scenario.name!r} (hash {rec.scenario.hash}); found {seen}; "
            f"dropped {dict(rec.dropped)}"
        )
    return max(complete)


def samples(rec: Recording, last: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, z, filled)`` of ticks 0..last (see the module docstring)."""
    positions = {key: (state.x, state.y) for key, state in rec.states.items() if key[0] <= last}
    z, filled = observed_samples(positions, ticks=last, initial=rec.scenario.initial)
    return np.arange(last + 1) * rec.scenario.control.dt, z, filled


def _target_metrics(rec: Recording, last: int) -> dict[str, Any]:
    """The target keys from the last Estimate up to `last` (``localizer.metrics``, as ``up``)."""
    target = rec.scenario.target
    ticks = sorted(k for k in rec.estimates if k <= last)
    if not ticks and target is None:
        return {}
    final = rec.estimates[ticks[-1]] if ticks else None
    out = target_metrics(
        final, None if target is None else (target.position[0], target.position[1])
    )
    out["estimates"] = len(ticks)
    return out


def _bus_figures(rec: Recording, filled: np.ndarray, last: int) -> dict[str, Any]:
    close_gaps = rec.run.gaps
    return {
        "recorded_ticks": int(np.sum(~filled.any(axis=1))),
        "missing_states": int(np.sum(filled)),
        "gaps": {
            "missing": rec.gaps.missing_total,
            "gap_events": rec.gaps.gap_events_total,
            "restarts": rec.gaps.restarts,
            "missing_at_close": None if close_gaps is None else close_gaps.missing_total,
        },
        "truncated": rec.run.truncated,
        "messages": dict(sorted(rec.by_type.items())),
        "dropped": dict(sorted(rec.dropped.items())),
        "states_after_last_tick": sum(1 for k, _ in rec.states if k > last),
    }


def _vehicle_figures(rec: Recording) -> dict[str, Any]:
    """``vehicles``, ``vehicles_lost`` and ``vehicle_problems`` as ``up`` reports them
    (``shapeform.app.flights``); empty for a run without MAVLink vehicles."""
    if rec.scenario.vehicle.model != "mavlink" and not rec.flights.heard:
        return {}
    vehicles = rec.flights.vehicles(t0_ns=rec.tick0_ns)
    died = None
    if rec.bridge_state is not None and rec.bridge_state != "stopping" and not rec.run.truncated:
        died = f"its last Status was {rec.bridge_state!r}, never 'stopping': it died during the run"
    return {
        "vehicles": vehicles,
        "vehicles_lost": [
            v["agent"] for v in vehicles if v.get("lost_at") is not None or v.get("lost")
        ],
        "vehicle_problems": vehicle_problems(vehicles, bridge_died=died),
    }


def _guided_figures(rec: Recording, t: np.ndarray, z: np.ndarray, last: int) -> dict[str, Any]:
    """Mission metrics and safety_active_fraction from the recorded Gains (v0, leg) and
    Commands (safety), as ``up`` reports them (``shapeform.app.reference.guided_metrics``)."""
    sc = rec.scenario
    if sc.mission is None and sc.min_separation is None:
        return {}
    guide = {
        k: (g.v0, g.leg)
        for k, g in rec.gains.items()
        if g.v0 is not None and g.leg is not None and not g.hold
    }
    ticks = len(t) - 1
    v0, leg = guided_series(guide, ticks)
    active = np.zeros((ticks, sc.n), dtype=bool)
    for k, a in rec.filtered:
        if 0 <= k < ticks:
            active[k, a - 1] = True
    return guided_metrics(sc, t, z, v0, leg, active)


def consensus_errors(rec: Recording, z: np.ndarray) -> np.ndarray:
    """(K+1, n) relative errors in ``s*`` of the recorded Consensus estimates (NaN: none)."""
    sc = rec.scenario
    err = np.full(z.shape[:2], np.nan)
    for (k, agent), msg in rec.consensus.items():
        if k < len(z):
            with np.errstate(all="ignore"):
                err[k, agent - 1] = scale_estimate_error(
                    np.asarray(msg.x, dtype=float), z[k], sc.graph, sc.shape_sq
                )
    return err


def _consensus_figures(rec: Recording, z: np.ndarray) -> dict[str, Any]:
    """Consensus mode: the largest and the final relative error in ``s*`` of any agent."""
    if rec.scenario.control.coordination != "consensus":
        return {}
    err = consensus_errors(rec, z)
    rows = [row for row in err if np.isfinite(row).any()]
    out = consensus_metrics(np.zeros((0, z.shape[1])), rec.scenario.control.consensus_rounds)
    if rows:
        out["consensus_error_max"] = float(np.nanmax(np.abs(err)))
        out["consensus_error_final"] = float(np.nanmax(np.abs(rows[-1])))
    out["consensus_estimates"] = len(rec.consensus)
    return out


def analyze_run(rec: Recording) -> Analysis:
    """Samples, trajectory and the metrics JSON object of a recording."""
    scenario = rec.scenario
    last = last_complete_tick(rec)
    t, z, filled = samples(rec, last)
    law = law_for(scenario)
    traj = trajectory_from_samples(law, t, z, integrator=INTEGRATOR)
    metrics = run_metrics(traj, law, shape_points=scenario.shape_points)
    metrics.update(_target_metrics(rec, last))
    metrics.update(_bus_figures(rec, filled, last))
    metrics.update(_vehicle_figures(rec))
    metrics.update(_guided_figures(rec, t, z, last))
    metrics.update(_consensus_figures(rec, z))
    metrics.update(scenario=scenario.name, scenario_hash=scenario.hash, fleet=rec.fleet,
                   recording=str(rec.run.path))  # fmt: skip
    return Analysis(rec, law, t, z, filled, traj, metrics)
