"""The in-process reference run of a scenario (what `simulate` prints and `up` is compared
to), and the scan of constant scales (what `scan` prints); the CLI and `shapeform.api` call them."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from shapeform.formation import FormationLaw
from shapeform.formation.advice import first_second_saturation, saturation_warning
from shapeform.formation.consensus import ConsensusRun, simulate_law
from shapeform.formation.metrics import run_metrics
from shapeform.formation.mission import mission_metrics, simulate_guided
from shapeform.formation.simulate import (
    Trajectory,
    simulate_euler,
    simulate_ode,
    trajectory_from_samples,
)
from shapeform.localizer.metrics import reference_target_metrics
from shapeform.scenario import Scenario
from shapeform.scenario.law import consensus_law, law_for
from shapeform.scenario.limits import MAX_SCALE

from shapeform.errors import UsageError

__all__ = [
    "parse_range",
    "MAX_SCAN_VALUES",
    "INTEGRATORS",
    "reference_run",
    "startup_warning",
    "scan_scales",
    "guided_metrics",
    "guided_series",
    "consensus_run",
    "consensus_metrics",
]

INTEGRATORS = ("ode", "euler")


def reference_run(
    scenario: Scenario, *, integrator: str = "ode"
) -> tuple[FormationLaw, Trajectory, dict[str, Any]]:
    """Run the scenario in-process; returns the law, the trajectory and the metrics dict."""
    law = law_for(scenario)
    c = scenario.control
    if c.coordination == "consensus":
        return _consensus_run(scenario, law, integrator)
    if scenario.mission is not None or scenario.safety is not None:
        return _guided_run(scenario, law, integrator)
    if integrator == "ode":
        traj = simulate_ode(law, scenario.initial, duration=c.duration, sample_dt=c.dt)
    elif integrator == "euler":
        traj = simulate_euler(law, scenario.initial, duration=c.duration, dt=c.dt)
    else:
        raise UsageError(f"integrator must be one of {INTEGRATORS}, found {integrator!r}")
    metrics = run_metrics(traj, law, shape_points=scenario.shape_points)
    if scenario.target is not None:
        # Samples are at the control ticks, so the agents' seeded sensors see what they would live.
        metrics.update(reference_target_metrics(scenario, traj.z))
    metrics["scenario"] = scenario.name
    metrics["scenario_hash"] = scenario.hash
    return law, traj, metrics


def _guided_run(
    scenario: Scenario, law: FormationLaw, integrator: str
) -> tuple[FormationLaw, Trajectory, dict[str, Any]]:
    """A mission or the safety filter: the discrete guided law (``formation.mission``),
    Euler at ``rate_hz`` as the processes run it, whatever the integrator asked."""
    if integrator not in INTEGRATORS:
        raise UsageError(f"integrator must be one of {INTEGRATORS}, found {integrator!r}")
    c = scenario.control
    run = simulate_guided(
        law,
        scenario.initial,
        duration=c.duration,
        dt=c.dt,
        mission=scenario.mission,
        safety=scenario.safety,
    )
    traj = run.trajectory
    metrics = run_metrics(traj, law, shape_points=scenario.shape_points)
    if integrator == "ode":
        metrics["integrator_note"] = (
            "the guided law (mission / safety filter) is discrete: Euler at rate_hz"
        )
    metrics.update(guided_metrics(scenario, traj.t, traj.z, run.v0, run.leg, run.safety_active))
    if scenario.target is not None:
        metrics.update(reference_target_metrics(scenario, traj.z))
    metrics["scenario"] = scenario.name
    metrics["scenario_hash"] = scenario.hash
    return law, traj, metrics


def consensus_run(scenario: Scenario, law: FormationLaw | None = None) -> ConsensusRun:
    """``formation.consensus.simulate_consensus`` of the scenario: what a lockstep ``up``
    with ``coordination = "consensus"`` equals bit for bit."""
    c = scenario.control
    cl = consensus_law(scenario, law)
    return simulate_law(scenario.graph, cl, scenario.initial, dt=c.dt, ticks=scenario.ticks)


def consensus_metrics(scale_error: Any, rounds: int) -> dict[str, Any]:
    """The consensus figures of a run: each agent's relative error in ``s*`` (K, n)
    against the true ``s*`` of the positions, largest over the run and at the end."""
    err = np.abs(np.asarray(scale_error, dtype=float))
    return {
        "coordination": "consensus",
        "consensus_rounds": rounds,
        "consensus_error_max": float(np.max(err)) if err.size else None,
        "consensus_error_final": float(np.max(err[-1])) if err.size else None,
    }


def _consensus_run(
    scenario: Scenario, law: FormationLaw, integrator: str
) -> tuple[FormationLaw, Trajectory, dict[str, Any]]:
    """Consensus mode: the discrete coordinator-free law, Euler at ``rate_hz`` as the
    processes run it, whatever the integrator asked."""
    if integrator not in INTEGRATORS:
        raise UsageError(f"integrator must be one of {INTEGRATORS}, found {integrator!r}")
    run = consensus_run(scenario, law)
    traj = trajectory_from_samples(law, run.t, run.z, integrator="consensus")
    metrics = run_metrics(traj, law, shape_points=scenario.shape_points)
    if integrator == "ode":
        metrics["integrator_note"] = "the consensus law is discrete: Euler at rate_hz"
    metrics.update(consensus_metrics(run.scale_error, scenario.control.consensus_rounds))
    if scenario.target is not None:
        metrics.update(reference_target_metrics(scenario, traj.z))
    metrics["scenario"] = scenario.name
    metrics["scenario_hash"] = scenario.hash
    return law, traj, metrics


def guided_metrics(
    scenario: Scenario, t: Any, z: Any, v0: Any, leg: Any, active: Any
) -> dict[str, Any]:
    """``mission`` (formation.mission.mission_metrics) and ``safety_active_fraction``: what
    simulate, up and analyze report of a mission or a safety filter."""
    out: dict[str, Any] = {}
    if scenario.mission is not None:
        out["mission"] = mission_metrics(
            scenario.mission, t, z, v0, leg, edges=scenario.graph.edges, sbar=scenario.shape_sq
        )
    if scenario.min_separation is not None:
        out["min_separation"] = scenario.min_separation
        out["safety_active_fraction"] = None if active is None else float(active.mean())
    return out


def guided_series(by_tick: dict[int, tuple[Any, int]], ticks: int) -> tuple[Any, Any]:
    """``v0`` (K, 2) and ``leg`` (K,) per tick from the Gains seen (tick -> (v0, leg)),
    the last one carried over ticks without (up observed, or analyze recorded)."""
    v0, leg = np.zeros((ticks, 2)), np.zeros(ticks, dtype=int)
    last: tuple[Any, int] = ([0.0, 0.0], 0)
    for k in range(ticks):
        last = by_tick.get(k, last)
        v0[k], leg[k] = last
    return v0, leg


def startup_warning(law: FormationLaw, scenario: Scenario) -> str | None:
    """The gain advice when ``max_speed`` bites in most of the first second, else None
    (``formation.advice``; DESIGN.md §1, gain normalisation)."""
    c = scenario.control
    return saturation_warning(
        first_second_saturation(law, scenario.initial, dt=c.dt, horizon=min(1.0, c.duration))
    )


def scan_scales(
    scenario_at: Callable[[str | float], Scenario],
    scales: Sequence[float],
    *,
    integrator: str = "ode",
) -> dict[str, Any]:
    """The cost ``J_c`` of each constant scale next to ``J_v`` and ``s_c*`` (DESIGN.md §1,
    E1 claims): the object ``shapeform scan --json`` prints.

    ``scenario_at(scale)`` gives the scenario with ``scale`` ("varying", a number,
    "optimal-constant"); it is called in that order.
    """
    base = scenario_at("varying")
    _, _, varying = reference_run(base, integrator=integrator)
    rows: list[dict[str, Any]] = []
    for s in scales:
        _, _, m = reference_run(scenario_at(s), integrator=integrator)
        rows.append(
            {
                "scale": s,
                "cost_J": m["cost_J"],
                "total_route": m["total_route"],
                "final_scale": m["final_scale"],
            }
        )
    _, _, opt = reference_run(scenario_at("optimal-constant"), integrator=integrator)
    return {
        "scenario": base.name,
        "optimal_constant_scale": opt["optimal_constant_scale"],
        "J_c_optimal": opt["cost_J"],
        "route_c_optimal": opt["total_route"],
        "J_v": varying["cost_J"],
        "route_v": varying["total_route"],
        "final_scale_v": varying["final_scale"],
        "argmin_scan": min(rows, key=lambda r: r["cost_J"])["scale"],
        "constant": rows,
    }


#: Scales one ``scan`` may ask for: each is a full simulation.
MAX_SCAN_VALUES = 1000


def parse_range(text: str) -> list[float]:
    """``START:STOP:STEP`` → the values, STOP included (to within STEP/1000); at most
    :data:`MAX_SCAN_VALUES` of them. Raises UsageError naming ``--scales``."""
    try:
        start, stop, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"--scales: expected START:STOP:STEP, found {text!r}") from None
    if not all(math.isfinite(x) for x in (start, stop, step)):
        raise UsageError(f"--scales: START, STOP and STEP must be finite numbers, found {text!r}")
    if step <= 0 or start <= 0 or stop < start:
        raise UsageError(f"--scales: need 0 < START <= STOP and STEP > 0, found {text!r}")
    if stop > MAX_SCALE:
        raise UsageError(f"--scales: STOP must be at most {MAX_SCALE:g}, found {text!r}")
    span = (stop - start) / step + 1e-3  # inf when STEP underflows the ratio
    if not span < MAX_SCAN_VALUES:
        raise UsageError(
            f"--scales: {text!r} asks for {span + 1:.3g} scales (one simulation each), more "
            f"than the limit of {MAX_SCAN_VALUES}"
        )
    count = math.floor(span) + 1
    return [round(start + k * step, 12) for k in range(count)]
