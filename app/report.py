"""Human-readable summaries of the metrics JSON (shared by simulate, up, analyze, demo)."""

from __future__ import annotations

from typing import Any

__all__ = ["format_metrics"]

_ROWS = (
    ("scale mode", "scale_mode", "{}"),
    ("normalize", "normalize", "{}"),
    ("integrator", "integrator", "{}"),
    ("optimal constant scale s_c*", "optimal_constant_scale", "{:.6g}"),
    ("final scale", "final_scale", "{:.6g}"),
    ("shape error |r - sS|/|r|", "shape_error", "{:.3e}"),
    ("similarity error (Procrustes)", "similarity_error", "{:.3e}"),
    ("mirrored", "mirrored", "{}"),
    ("settled in a flip", "settled_in_flip", "{}"),
    ("cost J", "cost_J", "{:.6g}"),
    ("total route, m", "total_route", "{:.4f}"),
    ("converged", "converged", "{}"),
    ("time to converge, s", "time_to_converge", "{:.3f}"),
    ("speed saturation, fraction", "saturation_fraction", "{:.3f}"),
    ("closest pair, m", "min_separation_observed", "{:.4g}"),
    ("min_separation asked, m", "min_separation", "{:.4g}"),
    ("safety filter active, fraction", "safety_active_fraction", "{:.4f}"),
    ("  at, s", "min_separation_time", "{:.3f}"),
    ("coordination", "coordination", "{}"),
    ("consensus rounds per tick", "consensus_rounds", "{}"),
    ("consensus error in s*, max", "consensus_error_max", "{:.3e}"),
    ("consensus error in s*, final", "consensus_error_final", "{:.3e}"),
    ("ticks", "ticks", "{}"),
    ("simulated time, s", "sim_time", "{:.3f}"),
    ("target estimate", "target_estimate", "{}"),
    ("target error, m", "target_error", "{:.4g}"),
    ("det I (final)", "fim_det_final", "{:.4g}"),
)


def format_metrics(metrics: dict[str, Any], *, title: str) -> str:
    """A two-column table of the metrics that are present."""
    lines = [title, "-" * len(title)]
    for label, key, fmt in _ROWS:
        if key not in metrics:
            continue
        value = metrics[key]
        text = "n/a" if value is None else fmt.format(value)
        lines.append(f"{label:<32} {text}")
    if "route_lengths" in metrics:
        routes = ", ".join(f"{x:.3f}" for x in metrics["route_lengths"])
        lines.append(f"{'route per agent, m':<32} {routes}")
    mission = metrics.get("mission")
    if mission:
        times = ", ".join(f"{t:.1f}" for t in mission["waypoint_times"])
        lines.append(
            f"{'waypoints reached':<32} {mission['waypoints_reached']} of "
            f"{mission['waypoints']} (at {times or '-'} s)"
        )
        lines.append(f"{'centroid off its leg, max m':<32} {mission['cross_track_error_max']:.3g}")
        lines.append(
            f"{'centroid speed off v0, max m/s':<32} {mission['centroid_speed_error_max']:.3g}"
        )
    for v in metrics.get("vehicles", []):
        lines.append(f"{'vehicle of agent ' + str(v['agent']):<32} {_vehicle_line(v)}")
    return "\n".join(lines)


def _vehicle_line(v: dict[str, Any]) -> str:
    """ "sysid 2, flew; GUIDED, armed; lost at 31.2 s (...)" for one ``vehicles`` entry."""
    if not v.get("reported"):
        return str(v.get("reason"))
    parts = [
        f"sysid {v['sysid']}, {'flew' if v['flew'] else 'NEVER FLEW'}",
        f"{v.get('mode')}, {'armed' if v.get('armed') else 'disarmed'}",
    ]
    if v.get("lost_at") is not None or v.get("lost"):
        parts.append(f"LOST at {v.get('lost_at')} s")
    if v.get("reason"):
        parts.append(f"last not flying: {v['reason']}")
    changes = v.get("mode_changes") or []
    if len(changes) > 1:
        parts.append("modes " + " -> ".join(f"{c['mode']}@{c['t']}s" for c in changes))
    return "; ".join(parts)
