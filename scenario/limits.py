"""The largest (and smallest) sizes a scenario may ask for, each with the reason for it.

Every bound is checked when the scenario loads (the schema, ``schema.py``, and the run
size, :func:`check_run_size`) with the limit in the message ("[control] rate_hz * duration
= 4e+302 ticks, more than the limit of 1,000,000"), so that a typo never hangs a process,
exhausts its memory or overflows a float far from the file that caused it.
"""

from __future__ import annotations

from shapeform.scenario.errors import ScenarioError

__all__ = [
    "MAX_AGENTS",
    "MAX_TICKS",
    "MAX_AGENT_TICKS",
    "MAX_RATE_HZ",
    "MAX_SECONDS",
    "MAX_COORD_M",
    "SHAPE_SQ_RANGE",
    "MIN_EXTENT_M",
    "MAX_SPEED",
    "MAX_GAIN",
    "MAX_SCALE",
    "MAX_NOISE_DEG",
    "MAX_ALTITUDE_M",
    "MAX_CONSENSUS_ROUNDS",
    "MAX_WAYPOINTS",
    "MIN_SETPOINT_HZ",
    "at_most",
    "check_run_size",
]

#: Agents per formation: one OS process each under ``up``; the rigidity check is an SVD of
#: a (2n-3) x 2n matrix.
MAX_AGENTS = 1000
#: Control ticks per run (``rate_hz * duration``): 5.5 h at 50 Hz.
MAX_TICKS = 1_000_000
#: Agent-ticks per run (ticks x agents): the trajectory, 16 bytes per agent-tick, stays
#: under 160 MB in the simulator, the observer of ``up`` and the analysis.
MAX_AGENT_TICKS = 10_000_000
#: Any rate (control, bearings, setpoints, telemetry), Hz: a 1 ms tick.
MAX_RATE_HZ = 1000.0
#: Any timeout or period in seconds (11.6 days): beyond it ``threading.Event.wait`` and
#: deadlines overflow.
MAX_SECONDS = 1e6
#: Any coordinate (initial, shape_points, target), m: 10,000 km, so that squared lengths and
#: the varying-scale terms (length^6, squared under "paper") stay finite.
MAX_COORD_M = 1e7
#: Desired squared edge lengths, m^2: lengths from 1 um to 10,000 km.
SHAPE_SQ_RANGE = (1e-12, 1e14)
#: The smallest extent (largest distance between two agents) of a geometry, m: below it the
#: lengths underflow and the scale is undefined.
MIN_EXTENT_M = 1e-6
#: ``max_speed``, m/s.
MAX_SPEED = 1e6
#: ``gain``: larger saturates every agent at once under any normalisation, and overflows.
MAX_GAIN = 1e9
#: A fixed scale or the final scale lambda (the desired squared lengths times it must stay
#: finite).
MAX_SCALE = 1e12
#: ``bearing_noise_deg``.
MAX_NOISE_DEG = 180.0
#: ``[mavlink] altitude`` and ``|origin altitude|``, m.
MAX_ALTITUDE_M = 1e5
#: ``[control] consensus_rounds``: each round is one message per agent per tick.
MAX_CONSENSUS_ROUNDS = 100
#: ``[mission] waypoints``: the coordinator walks them one leg at a time.
MAX_WAYPOINTS = 10_000
#: ``[mavlink] setpoint_hz``, the smallest: PX4 and ArduPilot time out on slower streams.
MIN_SETPOINT_HZ = 10.0


def at_most(value: float, limit: float, *, where: str, unit: str = "") -> float:
    """``value`` if it is <= ``limit``; ScenarioError with the limit otherwise."""
    if value > limit:
        raise ScenarioError(f"{where}: must be at most {limit:g}{unit}, found {value:g}")
    return value


def check_run_size(*, rate_hz: float, duration: float, agents: int) -> int:
    """The run's tick count, checked against MAX_TICKS and MAX_AGENT_TICKS; at least 1."""
    ticks = rate_hz * duration
    if ticks > MAX_TICKS:
        raise ScenarioError(
            f"[control] rate_hz * duration = {rate_hz:g} * {duration:g} = {ticks:.3g} ticks, "
            f"more than the limit of {MAX_TICKS:,}"
        )
    if round(ticks) < 1:
        raise ScenarioError(
            f"[control] rate_hz * duration = {rate_hz:g} * {duration:g} = {ticks:.3g}: "
            "less than one tick"
        )
    if round(ticks) * agents > MAX_AGENT_TICKS:
        raise ScenarioError(
            f"[control] {agents} agents x {round(ticks):,} ticks = {round(ticks) * agents:,} "
            f"agent-ticks, more than the limit of {MAX_AGENT_TICKS:,} (the trajectory's memory)"
        )
    return int(round(ticks))
